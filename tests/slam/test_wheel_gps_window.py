"""The wheel-GPS engine's sliding window (``WheelGpsConfig.window_s``), on a robot of
the emulated world (tests/slam/wheel_world.py): a bounded graph and motion log, stamps
before the window refused, the factor ledger in step with iSAM2, and pose marginals
inside the window close to the full smoother's."""

from __future__ import annotations

import pytest
from marginals import assert_marginals_agree
from wheel_world import START, steps, world

from estimation.geodesy import LocalTangentPlane
from estimation.slam.base import SlamError
from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine

DURATION = 20.0
WINDOW = {"window_s": 4.0, "window_step_s": 2.0}


@pytest.fixture(scope="module")
def engines() -> tuple[WheelGpsEngine, WheelGpsEngine]:
    w = world()
    ltp = LocalTangentPlane.from_datum(w.datum)
    full = WheelGpsEngine(WheelGpsConfig(datum=ltp, initial_pose=START, window_s=None))
    windowed = WheelGpsEngine(WheelGpsConfig(datum=ltp, initial_pose=START, **WINDOW))
    for _, measurements, _ in steps(w, DURATION):
        for m in measurements:
            full.ingest(m)
            windowed.ingest(m)
    return full, windowed


def test_the_window_bounds_the_graph(engines) -> None:
    full, windowed = engines
    h_full, h_win = full.health(), windowed.health()
    assert h_full["nodes_forgotten"] == 0 < h_win["nodes_forgotten"]
    assert h_win["errors"] == 0 == h_full["errors"]
    stamps = windowed.chain.registry.stamps
    assert stamps[-1] - stamps[0] <= WINDOW["window_s"] + WINDOW["window_step_s"] + 0.5
    assert h_win["nodes"] + h_win["nodes_forgotten"] == h_full["nodes"]
    assert windowed.graph.graph_factor_count() == windowed.graph.active_factors
    assert windowed.graph.isam.size() < full.graph.isam.size()
    assert windowed.motion.start <= stamps[0] and full.motion.start < stamps[0] - 10.0


def test_stamps_before_the_window_are_refused(engines) -> None:
    _, windowed = engines
    earliest = windowed.earliest()
    assert earliest > DURATION - 7.0
    with pytest.raises(SlamError, match="before the first pose"):
        windowed.pose_marginal([earliest - 0.3])
    windowed.pose_marginal([earliest + 0.01])


def test_the_window_answers_like_the_full_smoother(engines) -> None:
    """The frozen linearization at the window's edge costs little. Measured: means
    within 1.2e-4 m, covariances within 9e-4 of their largest entry (position sigmas
    46-72 mm); asserted at 1e-3 m and 1e-2."""
    full, windowed = engines
    stamps = [DURATION - 2.0, DURATION - 1.0, windowed.horizon()]
    assert_marginals_agree(full, windowed, stamps, cov_rel=1e-2, mean_atol=1e-3)
