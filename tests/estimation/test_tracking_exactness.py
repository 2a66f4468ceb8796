"""Issue acceptance: the SLAM-tracking channel filter is exact (paper eq. 5, steps 3-8).

One robot, its SLAM engine and its tracking module exchange through the CF over a
run with moving targets and many detections; the robot-local estimates (targets
from tracking, poses from SLAM) must equal the single graph that holds the SLAM and
the tracking factors in one joint (estimation/testbed/single_graph.py), to 1e-9.
Without the CF the same exchange double counts.
"""

from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from estimation.centralized import CentralizedEstimator
from estimation.gaussian import InfoGaussian
from estimation.models import TARGET_POSITION, linear_measurement_factor
from estimation.slam.base import SlamEngine, SlamError
from estimation.slam.linear import GpsLagFilter, LandmarkSmoother
from estimation.testbed.pipeline import run_inner_loop
from estimation.testbed.single_graph import reference_pose_name, single_graph
from estimation.testbed.world import LinearWorld, RobotSpec, TargetSpec, WorldConfig
from estimation.tracking import TrackingModule
from estimation.types import TargetDetection

TOL = 1e-9
WORLD = LinearWorld(
    WorldConfig(seed=21, duration=12.0, detection_period=0.7),
    [RobotSpec("r1", radius=6.0, angular_speed=0.15)],
    [
        TargetSpec("T1", (4.0, 0.3, 1.0, 0.1), (0.2, 0.1), 0.5),
        TargetSpec("T2", (-3.0, -0.2, 2.0, 0.3), (0.0, 0.3), 0.2),
    ],
)
PRIORS = {
    "T1": (np.array([4.0, 0.0, 1.0, 0.0]), 25.0 * np.eye(4)),
    "T2": (np.array([-3.0, 0.0, 2.0, 0.0]), 25.0 * np.eye(4)),
}


def tracker(slam: SlamEngine, **kw: Any) -> TrackingModule:
    t = TrackingModule("r1", slam, model=WORLD.model, **kw)
    for tid, (mean, cov) in PRIORS.items():
        t.add_target(tid, mean, cov)
    return t


def reference(fed: Sequence[Any], end: float, **kw: Any) -> CentralizedEstimator:
    return single_graph(
        "r1", WORLD.prior("r1"), fed, PRIORS, end_stamp=end, model=WORLD.model, **kw
    )


def max_differences(
    tracking: TrackingModule, slam: SlamEngine, ref: CentralizedEstimator, stamps: Sequence[float]
) -> tuple[float, float]:
    """Largest |Δ mean|, |Δ covariance| of targets (tracking) and poses (SLAM) vs ``ref``."""
    targets = ["T1", "T2"]
    mt, Pt = tracking.target_marginal(targets).to_moments()
    mr, Pr = ref.moments(targets)
    pf = slam.pose_marginal(stamps)
    mp, Pp = np.linalg.solve(pf.information, pf.information_vector), np.linalg.inv(pf.information)
    mq, Pq = ref.moments([reference_pose_name("r1", s) for s in stamps])
    assert all(
        np.allclose(slam.pose(s).position[:2], mq[2 * i : 2 * i + 2], atol=TOL)
        for i, s in enumerate(stamps)
    )
    return (
        float(max(np.abs(mt - mr).max(), np.abs(mp - mq).max())),
        float(max(np.abs(Pt - Pr).max(), np.abs(Pp - Pq).max())),
    )


def test_landmark_smoother_and_tracking_equal_the_single_graph() -> None:
    slam = LandmarkSmoother(WORLD.prior("r1"))
    tracking = tracker(slam)
    stream = WORLD.stream("r1")
    half = len(stream) // 2
    fed = run_inner_loop(stream[:half], slam, tracking)
    # checkpoint mid-run (targets at the last detection's time)
    tracking.exchange()
    stamps = [*tracking.pose_stamps[-3:], 3.0]
    dm, dc = max_differences(tracking, slam, reference(fed, tracking.time), stamps)
    assert dm < TOL and dc < TOL
    fed += run_inner_loop(stream[half:], slam, tracking)
    detections = [m for m in fed if isinstance(m, TargetDetection)]
    assert len(detections) >= 20 and {d.target_id for d in detections} == {"T1", "T2"}
    tracking.advance_to(12.0)
    tracking.exchange()
    ref = reference(fed, 12.0)
    stamps = [*tracking.pose_stamps, 0.0, 5.0, 12.0]
    dm, dc = max_differences(tracking, slam, ref, stamps)
    assert dm < TOL and dc < TOL
    assert slam.health()["pose_factors"] == len(detections) + 2


def test_fusion_information_over_targets_reaches_slam_exactly() -> None:
    """Step 6 then 7: information a neighbour gave about T1 flows on into the poses."""
    slam = LandmarkSmoother(WORLD.prior("r1"))
    tracking = tracker(slam)
    stream = WORLD.stream("r1")
    fed = run_inner_loop(stream[: len(stream) // 2], slam, tracking)
    fused = linear_measurement_factor([("T1", TARGET_POSITION)], [5.0, 2.0], 0.2 * np.eye(2))
    fusion_stamp = tracking.time
    tracking.add_target_information(fused)
    tracking.send_pose_information()
    fed += run_inner_loop(stream[len(stream) // 2 :], slam, tracking)
    tracking.advance_to(12.0)
    tracking.exchange()
    ref = reference(fed, 12.0, target_factors=[(fusion_stamp, fused)])
    dm, dc = max_differences(tracking, slam, ref, [*tracking.pose_stamps, 6.0])
    assert dm < TOL and dc < TOL
    without = reference(fed, 12.0)  # the fused factor really mattered for the poses
    name = reference_pose_name("r1", tracking.pose_stamps[0])
    assert np.abs(ref.moments([name])[0] - without.moments([name])[0]).max() > 1e-4


def test_gps_lag_filter_and_tracking_equal_the_single_graph_within_the_lag() -> None:
    slam = GpsLagFilter(WORLD.prior("r1"), lag=5.0)
    tracking = tracker(slam)
    fed = run_inner_loop(
        WORLD.stream("r1"),
        slam,
        tracking,
        keep=lambda m: not isinstance(m, TargetDetection) or m.stamp >= 7.5,
    )
    assert slam.health()["marginalized"] > 0
    tracking.advance_to(12.0)
    tracking.exchange()
    ref = reference(fed, 12.0, use_landmarks=False, use_gps=True)
    dm, dc = max_differences(tracking, slam, ref, [*tracking.pose_stamps, 8.0, 12.0])
    assert dm < TOL and dc < TOL


def test_lag_filter_refuses_poses_tracking_still_holds_once_they_leave_the_lag() -> None:
    slam = GpsLagFilter(WORLD.prior("r1"), lag=2.0)
    tracking = tracker(slam)
    with pytest.raises(SlamError, match="older than the lag"):
        run_inner_loop(WORLD.stream("r1"), slam, tracking)
    belief, cf, poses = tracking.belief, tracking.channel_filter, tracking.pose_stamps
    with pytest.raises(SlamError, match="older than the lag"):
        tracking.refresh_poses()
    assert tracking.belief is belief and tracking.channel_filter is cf
    assert tracking.pose_stamps == poses


def test_without_the_channel_filter_the_exchange_double_counts() -> None:
    """Hazard: sending full marginals both ways makes both modules overconfident."""
    results = {}
    for use_cf in (True, False):
        slam = LandmarkSmoother(WORLD.prior("r1"))
        tracking = tracker(slam, use_channel_filter=use_cf)
        fed = run_inner_loop(WORLD.stream("r1"), slam, tracking)
        tracking.advance_to(12.0)
        tracking.exchange()
        stamps = list(tracking.pose_stamps)
        pf = slam.pose_marginal(stamps)
        results[use_cf] = (tracking.target_marginal(["T1", "T2"]).covariance(), pf.information)
    ref = reference(fed, 12.0)
    P_ref = ref.moments(["T1", "T2"])[1]
    L_ref = ref.marginal([reference_pose_name("r1", s) for s in stamps]).information
    P_cf, L_cf = results[True]
    P_naive, L_naive = results[False]
    assert np.abs(P_cf - P_ref).max() < TOL and np.abs(L_cf - L_ref).max() < 1e-6
    # overconfident: claims less target covariance and more pose information than it has
    assert np.trace(P_naive) < np.trace(P_ref) - 0.05
    assert np.linalg.eigvalsh(L_naive - L_ref).max() > 10.0
    assert np.linalg.eigvalsh(L_naive - L_ref).min() > -1e-6
    assert np.trace(L_naive) > 1.5 * np.trace(L_ref)


def test_channel_filter_holds_the_shared_pose_marginal_after_an_exchange() -> None:
    slam = LandmarkSmoother(WORLD.prior("r1"))
    tracking = tracker(slam)
    run_inner_loop(WORLD.stream("r1")[:60], slam, tracking)
    tracking.exchange()
    stamps = list(tracking.pose_stamps)
    pf = slam.pose_marginal(stamps)
    names = [tracking.pose_variable(s) for s in stamps]
    shared = InfoGaussian([(n, 2) for n in names], pf.information, pf.information_vector)
    assert tracking.channel_filter.max_abs_difference(shared) < 1e-6
    assert tracking.belief.marginal(names).max_abs_difference(shared) < 1e-6
    # nothing new on either side: the next exchange sends a zero factor
    sent = tracking.exchange()
    assert sent is not None and np.abs(sent.information).max() < 1e-8


def test_bounded_pose_window_is_only_an_approximation() -> None:
    """``max_poses`` marginalizes old poses: close to, but not equal to, the single graph."""
    slam = LandmarkSmoother(WORLD.prior("r1"))
    tracking = tracker(slam, max_poses=3)
    fed = run_inner_loop(WORLD.stream("r1"), slam, tracking)
    tracking.advance_to(12.0)
    tracking.exchange()
    assert len(tracking.pose_stamps) == 3
    mt, Pt = tracking.target_marginal(["T1", "T2"]).to_moments()
    mr, Pr = reference(fed, 12.0).moments(["T1", "T2"])
    assert 1e-6 < np.abs(mt - mr).max() < 0.05
    assert np.abs(Pt - Pr).max() < 0.01


def test_whole_inner_loop_is_reproducible_from_the_seed() -> None:
    def run(seed: int) -> InfoGaussian:
        world = LinearWorld(
            WorldConfig(seed=seed, duration=6.0), [RobotSpec("r1")], list(WORLD.targets.values())
        )
        slam = LandmarkSmoother(world.prior("r1"))
        tracking = TrackingModule("r1", slam, model=world.model, default_prior=PRIORS["T1"])
        run_inner_loop(world.stream("r1"), slam, tracking)
        return tracking.belief

    a, b, c = run(3), run(3), run(4)
    assert a.names == b.names and a.max_abs_difference(b) == 0.0
    assert a.names != c.names or a.max_abs_difference(c) > 1e-6
