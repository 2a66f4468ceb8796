"""A wheel-GPS robot restarted away from its configured start must not die in iSAM2.

``data/wheel_gps_restart.json`` holds the engine's inputs (IMU, wheel odometry, GPS and
the tracking module's ``pose_marginal`` calls, in order) of a restarted husky2 in the
restart end-to-end test (tests/field/test_restart_e2e.py), recorded from its run log by
replaying it: the start came from a GPS fix 4.1 m off the configured pose (yaw sigma
pi), and 95 ms later a detection asked for a node 10 ms after a GPS node (a motion edge
of sigma 1e-4). With Cholesky factorization that update threw
IndeterminantLinearSystem near x1 and the node stopped; with QR (the engines'
default, gtsam_support.default_isam2_params) it goes on.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from estimation.geodesy import LocalTangentPlane
from estimation.slam import gtsam_support as gs
from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine
from estimation.types import GpsFix, ImuSample, WheelOdometry

CALLS = json.loads((Path(__file__).parent / "data" / "wheel_gps_restart.json").read_text())
#: husky2 of the default fleet (launch_configs/sim_default.yaml, sim_hw's default scenario)
DATUM = LocalTangentPlane(40.0076, -105.2659, 1624.0)
START = (5.0, 0.0, 3.14159)


def _feed(engine: WheelGpsEngine) -> None:
    for call in CALLS:
        (kind, args), = call.items()
        if kind == "marginal":
            engine.pose_marginal(args)
            continue
        engine.ingest(_measurement(kind, args))


def _measurement(kind: str, a: list[Any]) -> Any:
    if kind == "imu":
        quat = None if a[3] is None else np.array(a[3])
        return ImuSample(a[0], np.array(a[1]), np.array(a[2]), quat)
    if kind == "odo":
        return WheelOdometry(*a)
    return GpsFix(a[0], a[1], a[2], a[3], np.array(a[4]), a[5], a[6])


def test_a_restart_from_a_gps_fix_keeps_the_engine_running() -> None:
    engine = WheelGpsEngine(WheelGpsConfig(datum=DATUM, initial_pose=START))
    _feed(engine)
    health = engine.health()
    assert str(health["start"]).startswith("gps") and health["state"] == "ok"
    assert health["errors"] == 0 and health["nodes"] >= 3
    assert engine.graph.graph_factor_count() == engine.graph.active_factors


def test_the_same_inputs_break_cholesky() -> None:
    """The recorded inputs do reproduce the failure: the test above can fail."""
    engine = WheelGpsEngine(WheelGpsConfig(datum=DATUM, initial_pose=START))
    params = gs.default_isam2_params()
    params.setFactorization("CHOLESKY")
    engine.graph = engine.chain.graph = gs.IsamGraph(params)
    with pytest.raises(RuntimeError, match="Indeterminate linear system"):
        _feed(engine)
