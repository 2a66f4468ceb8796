"""When the estimator processes a detection (issue 5): as soon as SLAM can answer for
its stamp (the engine's horizon), not before (SLAM would refuse it) and not later
(latency); the node's hook runs before the pose information goes back to SLAM; a
SLAM engine whose horizon stops moving does not stall tracking and fusion."""

from __future__ import annotations

import numpy as np

from estimation.slam.base import SlamError
from estimation.slam.linear import LandmarkSmoother
from estimation.testbed.world import LinearWorld, RobotSpec, TargetSpec, WorldConfig
from estimation.types import PoseFactor, TargetDetection
from field.estimator import EstimatorSpec, RobotEstimator
from field.journal import belief_digest

TARGETS = [
    TargetSpec("T1", (2.0, 0.3, 1.0, 0.1), (0.2, 0.1), 0.5),
    TargetSpec("T2", (-3.0, -0.2, 2.0, 0.3), (0.0, 0.3), 0.2),
]


def _world(seed: int = 3) -> LinearWorld:
    return LinearWorld(WorldConfig(seed=seed, duration=6.0), [RobotSpec("r1", radius=6.0)], TARGETS)


def _estimator(world: LinearWorld, slam: LandmarkSmoother | None = None) -> RobotEstimator:
    spec = EstimatorSpec(
        "r1", ("T1", "T2"), dt=0.1, process_noise=world.model.q, prior_variance=25.0,
        prediction="filter", fusion_period=1.0, max_poses=4,
    )  # fmt: skip
    return RobotEstimator(spec, slam or LandmarkSmoother(world.prior("r1")))


def _feed(est: RobotEstimator, stream: list[object]) -> None:
    for m in stream:
        est.ingest(m)
        while est.round_due():
            est.open_round()
            est.close_round()


def _detections_first(stream: list[object]) -> list[object]:
    """Each detection moved just before the first SLAM measurement that reaches its
    stamp (a zero-latency detector: SLAM cannot answer for it yet on arrival)."""
    dets = sorted((m for m in stream if isinstance(m, TargetDetection)), key=lambda d: d.stamp)
    out: list[object] = []
    for m in (m for m in stream if not isinstance(m, TargetDetection)):
        while dets and dets[0].stamp <= getattr(m, "stamp", -np.inf) + 1e-9:
            out.append(dets.pop(0))
        out.append(m)
    return out + dets


def test_detections_ahead_of_slam_data_wait_for_the_horizon_and_are_all_used() -> None:
    world = _world()
    est = _estimator(world)
    stream = _detections_first(world.stream("r1"))
    seen_held = 0
    for m in stream:
        est.ingest(m)
        seen_held = max(seen_held, int(est.health()["held_detections"]))  # type: ignore[call-overload]
        while est.round_due():
            est.open_round()
            est.close_round()
    n = len(world.detections("r1"))
    assert n >= 10 and seen_held >= 2  # they did arrive before SLAM could answer
    assert est.counts["detections_used"] == n
    assert not any(k.startswith(("detection_rejected", "detections_late")) for k in est.counts)


class _Spy(LandmarkSmoother):
    """Records the order of pose-factor arrivals relative to the node hook."""

    def __init__(self, *args: object, log: list[str]) -> None:
        super().__init__(*args)  # type: ignore[arg-type]
        self.log = log

    def add_pose_factor(self, factor: PoseFactor) -> None:
        self.log.append("pose_factor")
        super().add_pose_factor(factor)

    def ingest(self, measurement: object) -> bool:
        self.log.append("slam")
        return super().ingest(measurement)


def test_hook_runs_once_per_stamp_before_the_pose_information_goes_back() -> None:
    """The hook comes first; the pose information follows before SLAM's next
    measurement, one factor for all detections since the last one."""
    world = _world()
    log: list[str] = []
    est = _estimator(world, _Spy(world.prior("r1"), log=log))
    twin = _estimator(world)  # as replay: no hook

    def hook() -> None:
        released = est.take_released()
        assert released and len({d.stamp for d in released}) == 1  # one stamp per call
        log.append("hook")
        ids = list(dict.fromkeys(d.target_id for d in released))
        assert [t.target_id for t in est.target_estimates(ids)] == ids  # readable here

    est.on_released = hook
    _feed(est, world.stream("r1"))
    _feed(twin, world.stream("r1"))
    stamps = {d.stamp for d in world.detections("r1")}
    assert log.count("hook") == len(stamps)
    order = "".join({"hook": "h", "pose_factor": "p", "slam": "s"}[e] for e in log)
    # a batch's hook (h) comes first; its factor (p) just before SLAM's next measurement
    # (s): "h…hps", never a measurement between hook and factor, never a factor alone
    assert order.count("p") >= 1 and not order.startswith("p")
    for bad in ("hs", "sp", "pp"):
        assert bad not in order, (bad, order)
    assert belief_digest(est.tracking.belief) == belief_digest(twin.tracking.belief)


class _FrozenHorizon(LandmarkSmoother):
    """An engine whose horizon stops at ``freeze`` (e.g. its motion source died)."""

    freeze = 2.0

    def horizon(self) -> float:
        return min(super().horizon(), self.freeze)

    def pose_marginal(self, stamps: list[float]) -> PoseFactor:  # type: ignore[override]
        if max(stamps) > self.freeze + 1e-9:
            raise SlamError("no motion data up to stamp")
        return super().pose_marginal(stamps)


def test_a_frozen_horizon_does_not_stall_rounds_and_refusals_are_counted() -> None:
    world = _world()
    est = _estimator(world, _FrozenHorizon(world.prior("r1")))
    _feed(est, world.stream("r1"))
    last = max(getattr(m, "stamp", 0.0) for m in world.stream("r1"))
    # rounds (every 1 s) go on up to the watermark minus slam_wait, past the freeze at 2 s
    assert est.tracking.time >= last - est.spec.slam_wait - 1.0 - 1e-9
    assert est.counts["detection_rejected:SlamError"] > 0
    assert est.counts["detections_used"] > 0
    assert est.health()["slam_horizon"] == _FrozenHorizon.freeze
