"""Tracking module behaviour: naming, validation with unchanged state, options."""

from typing import Any

import numpy as np
import pytest

from estimation.gaussian import InfoGaussian
from estimation.models import TARGET_POSITION, linear_measurement_factor
from estimation.slam.base import SlamError
from estimation.slam.linear import LandmarkSmoother
from estimation.testbed.pipeline import run_inner_loop
from estimation.testbed.world import LinearWorld, RobotSpec, TargetSpec, WorldConfig
from estimation.tracking import (
    InvalidDetectionError,
    OutOfOrderError,
    TrackingError,
    TrackingModule,
    UnknownTargetError,
)
from estimation.types import TargetDetection

WORLD = LinearWorld(
    WorldConfig(seed=5, duration=6.0),
    [RobotSpec("r1", radius=5.0)],
    [TargetSpec("T1", (3.0, 0.2, 1.0, 0.0), (0.1, 0.0), 0.4)],
)
PRIOR = (np.array([3.0, 0.0, 1.0, 0.0]), 25.0 * np.eye(4))


@pytest.fixture
def module() -> TrackingModule:
    slam = LandmarkSmoother(WORLD.prior("r1"))
    t = TrackingModule("r1", slam, model=WORLD.model)
    t.add_target("T1", *PRIOR)
    run_inner_loop(WORLD.stream("r1")[:25], slam, t)
    assert t.pose_stamps  # some detections processed
    return t


def state(t: TrackingModule) -> tuple[Any, ...]:
    return (t.belief, t.channel_filter, t.pose_stamps, t.targets, t.time, t.slam.health())


def det(stamp: float, z: Any = (1.0, 0.5), R: Any = None, target: str = "T1") -> TargetDetection:
    return TargetDetection(stamp, target, np.asarray(z, float), np.eye(2) if R is None else R)


def test_pose_variables_are_robot_unique_integer_nanosecond_names(module: TrackingModule) -> None:
    assert module.pose_variable(1.5) == "r1/x@1500000000"
    assert module.pose_variable(0.7000000001) == "r1/x@700000000"
    for stamp in module.pose_stamps:
        assert module.pose_variable(stamp) in module.belief
    assert set(module.belief.names) == {"T1"} | {
        module.pose_variable(s) for s in module.pose_stamps
    }


@pytest.mark.parametrize(
    ("bad", "error"),
    [
        (lambda t: det(t + 0.1, z=(np.nan, 0.0)), InvalidDetectionError),
        (lambda t: det(t + 0.1, z=(1.0, 0.0, 0.0)), InvalidDetectionError),
        (lambda t: det(t + 0.1, R=np.diag([1.0, -1.0])), InvalidDetectionError),
        (lambda t: det(t + 0.1, R=np.array([[1.0, 0.3], [0.0, 1.0]])), InvalidDetectionError),
        (lambda t: det(t + 0.1, R=np.full((2, 2), np.inf)), InvalidDetectionError),
        (lambda t: det(np.nan), InvalidDetectionError),
        (lambda t: "not a detection", InvalidDetectionError),
        (lambda t: det(t + 0.1, target="T9"), UnknownTargetError),
        (lambda t: det(t - 0.1), OutOfOrderError),
        (lambda t: det(t + 0.05), OutOfOrderError),
        (lambda t: det(t + 20.0), SlamError),  # SLAM has no odometry that far yet
    ],
)
def test_rejected_detections_leave_the_state_unchanged(
    module: TrackingModule, bad: Any, error: type[Exception]
) -> None:
    before = state(module)
    with pytest.raises(error):
        module.on_detection(bad(module.time))
    after = state(module)
    assert after[:5] == before[:5] and after[5] == before[5]
    assert all(a is b for a, b in zip(after[:2], before[:2], strict=True))


def test_detection_errors_are_value_errors_for_callers() -> None:
    assert issubclass(InvalidDetectionError, TrackingError)
    assert issubclass(TrackingError, ValueError)


def test_pose_factor_sent_only_when_slam_accepts_it(
    module: TrackingModule, monkeypatch: pytest.MonkeyPatch
) -> None:
    first = module.send_pose_information()
    added = module.slam.health()["pose_factors"]
    assert first is not None and first.metadata["factor_id"] == f"r1/tracking/{added - 1}"
    cf = module.channel_filter

    def refuse(factor: object) -> None:
        raise SlamError("engine down")

    monkeypatch.setattr(module.slam, "add_pose_factor", refuse)
    with pytest.raises(SlamError, match="engine down"):
        module.send_pose_information()
    assert module.channel_filter is cf


def test_default_prior_starts_unknown_targets() -> None:
    slam = LandmarkSmoother(WORLD.prior("r1"))
    t = TrackingModule("r1", slam, model=WORLD.model, default_prior=PRIOR)
    run_inner_loop(WORLD.stream("r1"), slam, t)
    assert t.targets == ("T1",)
    mean, cov = t.target_estimate("T1")
    truth = WORLD.target_state("T1", t.time)
    assert np.linalg.norm(mean[[0, 2]] - truth[[0, 2]]) < 3.0 * np.sqrt(
        np.trace(cov[np.ix_([0, 2], [0, 2])])
    )


def test_max_poses_bounds_the_state() -> None:
    slam = LandmarkSmoother(WORLD.prior("r1"))
    t = TrackingModule("r1", slam, model=WORLD.model, max_poses=3)
    t.add_target("T1", *PRIOR)
    run_inner_loop(WORLD.stream("r1"), slam, t)
    assert len(t.pose_stamps) == 3
    assert t.belief.dim == 4 + 3 * 2 and t.channel_filter.dim == 3 * 2
    t.exchange()


def test_fusion_updates_are_validated(module: TrackingModule) -> None:
    with pytest.raises(UnknownTargetError):
        module.add_target_information(InfoGaussian.zeros([("T2", 4)]))
    with pytest.raises(TrackingError):
        module.apply_fused_belief(module.target_marginal())  # poses missing
    fused = module.belief.add(
        linear_measurement_factor([("T1", TARGET_POSITION)], [3.0, 1.0], np.eye(2))
    )
    module.apply_fused_belief(fused.reorder(list(reversed(fused.names))))
    assert module.belief.names == fused.names
    assert module.belief.max_abs_difference(fused) == 0.0
    with pytest.raises(TrackingError):
        module.add_target("T1", *PRIOR)


def test_poses_before_slams_earliest_stamp_are_let_go(module: TrackingModule) -> None:
    """A SLAM engine with a sliding window forgets old states (``earliest()``): the
    tracking module marginalizes the held poses before it out of its belief and its CF
    and never asks SLAM for them again; the targets keep what those poses told them."""
    held = list(module.pose_stamps)
    assert len(held) >= 2
    cutoff = 0.5 * (held[0] + held[1])  # the oldest is before it
    gone = [module.pose_variable(held[0])]
    expected = module.belief.marginalize(gone).marginal(["T1"])
    asked: list[list[float]] = []
    answer = module.slam.pose_marginal
    module.slam.earliest = lambda: cutoff  # type: ignore[method-assign]
    module.slam.pose_marginal = lambda stamps: asked.append(list(stamps)) or answer(stamps)  # type: ignore[method-assign]
    module._let_go_of_forgotten_poses()
    assert list(module.pose_stamps) == held[1:]
    assert not set(gone) & (set(module.belief.names) | set(module.channel_filter.names))
    np.testing.assert_allclose(module.belief.marginal(["T1"]).information, expected.information)
    module.refresh_poses()
    assert asked == [held[1:]]
