"""The lidar-inertial engine's sliding window (``LioConfig.window_s``).

On the synthetic room, a run with a short window must keep a bounded graph (nodes,
factors, IMU samples), refuse stamps before its oldest node like stamps before the
start, keep the ledger of iSAM2 factors in step with iSAM2 itself, and answer pose
marginals inside the window close to the full smoother's on the same data.
"""

from __future__ import annotations

import pytest
from lio_runs import run
from marginals import assert_marginals_agree

from estimation.slam.base import SlamError
from estimation.slam.lidar_registration import RegistrationConfig

DURATION, SEED = 12.0, 2
WINDOW = {"window_s": 3.0, "window_step_s": 1.5}
#: a local map of 2 keyframes: a job lists the last 4 (the window keeps those)
MAP = RegistrationConfig(local_map_keyframes=2)


@pytest.fixture(scope="module")
def engines():
    full = run(DURATION, SEED, window_s=None, registration=MAP)
    return full, run(DURATION, SEED, registration=MAP, **WINDOW)


def test_the_window_bounds_the_graph(engines) -> None:
    full, windowed = engines
    h_full, h_win = full.health(), windowed.health()
    assert h_full["nodes_forgotten"] == 0 and full.earliest() == full.states.chain.nodes[0].stamp
    assert h_win["nodes_forgotten"] > 0
    nodes = windowed.states.chain.nodes
    span = nodes[-1].stamp - nodes[0].stamp
    assert span <= WINDOW["window_s"] + WINDOW["window_step_s"] + 1.5  # + keyframe spacing
    assert len(nodes) < len(full.states.chain.nodes)
    assert windowed.graph.graph_factor_count() == windowed.graph.active_factors
    assert windowed.graph.isam.size() < full.graph.isam.size()
    imu = windowed.states.imu
    assert imu.stamps[0] < nodes[0].stamp <= imu.stamps[1]  # the first edge still starts
    assert len(imu) < len(full.states.imu)
    assert h_win["keyframes"] == h_full["keyframes"]
    assert h_win["registration_failures"] == 0 == h_full["registration_failures"]


def test_stamps_before_the_window_are_refused(engines) -> None:
    _, windowed = engines
    earliest = windowed.earliest()
    assert earliest > 1.0
    with pytest.raises(SlamError, match="before the first pose"):
        windowed.pose_marginal([earliest - 0.5])
    windowed.pose_marginal([earliest + 0.01])  # inside: answered


def test_the_window_answers_like_the_full_smoother(engines) -> None:
    """Marginalization freezes the linearization of the states at the window's edge,
    which may move the answers a little from the full smoother's (ad hoc, a 150 s
    emulated fleet run with a 40 s window: target means by <= 7.6 mm). Here the edge
    states had converged: measured on seed 2, means and covariances agree to 7e-12 and
    2e-12 of the largest covariance entry (sigmas 12-120 mm); asserted at 1e-6."""
    full, windowed = engines
    stamps = [DURATION - 2.0, DURATION - 1.0, windowed.horizon()]
    assert_marginals_agree(full, windowed, stamps, cov_rel=1e-6, mean_atol=1e-6)
