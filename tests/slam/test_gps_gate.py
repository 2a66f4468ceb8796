"""The GPS gate with re-acquisition (estimation/slam/gps_gate.py), alone and in the
lidar-inertial engine: a confident but wrong graph takes GPS back instead of gating
every fix out for good (a field run drifted to 1.7 m with 18 of 53 fixes gated)."""

from __future__ import annotations

import numpy as np
import pytest
from test_start_position import _feed, _gps_counts, _lidar

from estimation.slam.gps_gate import GateOutcome, GpsGate
from estimation.types import GpsFix

P, R = 0.01 * np.eye(2), 0.25 * np.eye(2)


def test_inside_the_gate_is_accepted_and_resets_the_count() -> None:
    gate = GpsGate(13.82, reacquire_after=3)
    assert gate.check(np.array([5.0, 0.0]), P, R)[0] is GateOutcome.REJECTED
    outcome, used = gate.check(np.array([0.3, 0.0]), P, R)
    assert outcome is GateOutcome.ACCEPTED and used is R and gate.rejections_in_row == 0


def test_after_n_rejections_in_a_row_the_next_fix_is_taken_at_the_gate() -> None:
    gate = GpsGate(13.82, reacquire_after=3)
    r = np.array([5.0, 0.0])
    assert [gate.check(r, P, R)[0] for _ in range(2)] == [GateOutcome.REJECTED] * 2
    outcome, used = gate.check(r, P, R)
    assert outcome is GateOutcome.REACQUIRED and gate.rejections_in_row == 0
    d2 = float(r @ np.linalg.solve(P + used, r))
    assert 13.82 < d2 < 13.82 * 1.05  # scaled R puts the fix just outside the gate


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError):
        GpsGate(0.0, 3)
    with pytest.raises(ValueError):
        GpsGate(13.82, 0)


def test_lidar_engine_started_wrong_without_a_fix_re_acquires_but_barely_moves() -> None:
    """3 m off at the start with no fix to correct it (start wait 0, early fixes dropped):
    the gate refuses the fixes and re-acquires after 30 in a row. Measured: the pull of
    a fix at the gate on this confident graph (start sigma 0.01 m, lidar odometry) is
    small, 2.99 -> 2.97 m in 8 s; what it gives is the count, a divergence signal."""
    lidar = _lidar(np.array([3.0, 0.0]), start_gps_wait=0.0)
    errors = _feed(lidar, "husky1", lambda m: not (isinstance(m, GpsFix) and m.stamp < 0.5))
    _, gated = _gps_counts(lidar)
    assert gated >= 30 and int(lidar.health()["gps_reacquired"]) >= 1
    assert errors[-1] < errors[0]  # towards GPS, never away
