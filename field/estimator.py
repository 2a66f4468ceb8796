"""One robot's estimation pipeline as a deterministic event processor (paper steps 2-8).

It composes, without math of its own: the robot's ``SlamEngine``, the
``TrackingModule`` (with the SLAM-tracking channel filter) and the ``FusionAgent``
(the links' rules and channel filters). It reads no clock, opens no socket and
starts no thread: the robot node feeds it events in order, and the same events in
the same order give bit-identical estimates, which is what ``field replay`` relies on.

Events and the order they must come in:

- ``ingest(measurement)``: SLAM measurements go to the engine (step 2). Detections
  are snapped to the tracking grid (k·dt, paper eq. 8 is discrete) and held until
  SLAM can answer for their stamp (``ready_until``: the engine's ``horizon()``), so
  the pose marginal is asked of an engine that has the motion data up to the stamp
  (steps 3-5). The detections of one stamp are processed together; then
  ``on_released`` (if set) runs — the belief already includes them, so the node
  publishes right there. The tracking module's pose information goes back to SLAM
  (steps 7-8; an iSAM2 update, the slow part, which does not change the belief) just
  before SLAM's next measurement or the next round opens, whichever comes first: so
  the other detections of a burst (one message per target) do not wait for it, and
  one factor carries all of them.
- ``finish_job(outcome)``: a SLAM job's outcome (``SlamEngine.take_jobs``: the
  lidar-inertial engine's keyframe registration, run by the node in a worker process);
  it goes to SLAM like a measurement.
- ``open_round()``: once SLAM is ready up to the next fusion stamp, the tracking
  state is advanced to it and one message per link is returned (step 6).
- ``receive(frame)``: neighbours' messages for the open round are fused
  (messages for later rounds wait, for earlier ones are late and rejected);
  acknowledgements update our CF copies.
- ``close_round()``: neighbours that sent nothing for the round are marked missed
  (their HS-CF link degrades to HS-CI, ddf-math §8) and held detections resume.

After any of these (and inside ``on_released``), ``take_released()`` names the
detections processed since the last call: the tracking belief already includes them
(and everything fused so far), so the node can publish target estimates right away
instead of at the round close. Neither the hook nor ``take_released`` changes an
estimate, so a replay that sets no hook computes the same numbers.

A SLAM engine that stops moving its horizon (a dead wheel odometry) must not stall
tracking and fusion: ``ready_until`` is at least the newest SLAM measurement stamp
(the *watermark*) minus ``EstimatorSpec.slam_wait``; detections released that way
are refused by SLAM and counted.
"""

from __future__ import annotations

import heapq
import math
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from estimation.fusion.agent import FusionAgent, PredictionMode
from estimation.fusion.messages import FusionError, FusionMessage, MessageKind
from estimation.fusion.wire import Ack
from estimation.gaussian import FloatArray, GaussianError, InfoGaussian
from estimation.models import TARGET_DIM, ConstantVelocityModel
from estimation.slam.base import SlamEngine, SlamError
from estimation.tracking import TrackingError, TrackingModule
from estimation.types import TargetDetection

#: Stamps this close are the same round (s).
STAMP_EPS = 1e-9

#: Processed detections kept for ``take_released()`` (older ones are forgotten).
MAX_RELEASED = 256


@dataclass(frozen=True)
class LinkSpec:
    peer: str
    rule: MessageKind
    common: tuple[str, ...]


@dataclass(frozen=True)
class EstimatorSpec:
    """What the estimator needs from a launch config (``field.config.RobotConfig``)."""

    robot: str
    targets: tuple[str, ...]
    links: tuple[LinkSpec, ...] = ()
    dt: float = 0.5
    process_noise: float = 0.08
    prior_mean: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    prior_variance: float = 100.0
    prediction: PredictionMode = "conservative"
    fusion_period: float = 0.5
    max_poses: int | None = 8
    start: float = 0.0
    epoch: int = 0
    #: measurement time (s) to wait for SLAM's horizon before processing anyway
    slam_wait: float = 0.5


@dataclass
class TargetEstimate:
    target_id: str
    stamp: float
    mean: FloatArray
    covariance: FloatArray


@dataclass
class _Round:
    stamp: float
    peers: set[str] = field(default_factory=set)


class RobotEstimator:
    """SLAM + tracking + fusion of one robot, driven by ordered events."""

    def __init__(self, spec: EstimatorSpec, slam: SlamEngine) -> None:
        self.spec = spec
        self.slam = slam
        self.model = ConstantVelocityModel(dt=spec.dt, q=spec.process_noise)
        self.agent = FusionAgent(
            spec.robot, self.model, self._prior, prediction=spec.prediction, epoch=spec.epoch
        )
        for link in spec.links:
            self.agent.add_link(link.peer, link.rule, link.common)
        self.tracking = TrackingModule(
            spec.robot,
            slam,
            model=self.model,
            start_stamp=self._grid(spec.start),
            max_poses=spec.max_poses,
            predictor=self.agent.predict,
        )
        cov = spec.prior_variance * np.eye(TARGET_DIM)
        for target in spec.targets:
            self.tracking.add_target(target, spec.prior_mean, cov)
        self.watermark = -math.inf
        self.counts: Counter[str] = Counter()
        self._held: list[tuple[float, int, TargetDetection]] = []
        self._held_seq = 0
        self._rounds = 0  # rounds closed; round r is at start + (r + 1) · fusion_period
        self._round: _Round | None = None
        self._early: list[FusionMessage] = []
        #: detections processed, not yet taken (bounded: a caller that never takes,
        #: like ``field replay``, keeps only the newest)
        self._released: deque[TargetDetection] = deque(maxlen=MAX_RELEASED)
        #: called after each batch of detections, before their pose information goes
        #: back to SLAM (the node publishes there); must not change the estimator
        self.on_released: Callable[[], None] | None = None
        self._pose_information_due = False

    # ------------------------------------------------------------------ helpers
    def _prior(self, names: Sequence[str]) -> InfoGaussian:
        g = InfoGaussian.zeros([])
        cov = self.spec.prior_variance * np.eye(TARGET_DIM)
        for n in names:
            g = g.add(InfoGaussian.from_moments([(n, TARGET_DIM)], self.spec.prior_mean, cov))
        return g

    def _grid(self, stamp: float) -> float:
        return round(stamp / self.spec.dt) * self.spec.dt

    @property
    def round_open(self) -> bool:
        return self._round is not None

    def ready_until(self) -> float:
        """Newest stamp detections and rounds may be processed up to (module docstring)."""
        return max(self.slam.horizon(), self.watermark - self.spec.slam_wait)

    @property
    def next_round_stamp(self) -> float:
        return self._grid(self.spec.start) + (self._rounds + 1) * self.spec.fusion_period

    # ------------------------------------------------------------------ steps 2-5, 7-8
    def ingest(self, measurement: object, *, release: bool = True) -> None:
        """One measurement in arrival order (detections are held, see module docstring).

        ``release=False`` (detections only) just holds it: the node ingests a burst of
        detections that way, then calls ``release()`` once, so the burst is one batch.
        """
        if isinstance(measurement, TargetDetection):
            self._hold(measurement)
            if not release:
                return
        else:
            self._send_pose_information()
            try:
                used = self.slam.ingest(measurement)
            except SlamError:
                self.counts["slam_rejected"] += 1
                return
            self.counts["slam_used" if used else "slam_ignored"] += 1
            stamp = float(getattr(measurement, "stamp", -math.inf))
            self.watermark = max(self.watermark, stamp)
        self._release()

    def prepare(self) -> None:
        """Work ahead while the node is idle: the next prediction step of the targets and
        the link CFs (``FusionAgent.prepare_prediction``), so the next detection or round
        does not compute it. Changes no estimate (replay, which never calls it, is exact).
        Only between rounds: an open round's messages still change the belief."""
        if self._round is None and self.tracking.targets:
            self.agent.prepare_prediction(self.tracking.belief, list(self.tracking.targets))

    def take_jobs(self) -> list[Any]:
        """SLAM's deferred jobs made since the last call (``SlamEngine.take_jobs``)."""
        return self.slam.take_jobs()

    def finish_job(self, outcome: Any) -> None:
        """A deferred SLAM job's outcome, in the order the node consumed it (journalled).
        Like a measurement, it goes to SLAM after the pending pose information."""
        self._send_pose_information()
        try:
            self.slam.finish_job(outcome)
        except SlamError:
            self.counts["slam_job_rejected"] += 1
            return
        self.counts["slam_jobs"] += 1
        self._release()

    def _hold(self, det: TargetDetection) -> None:
        snapped = self._grid(det.stamp)
        if abs(snapped - det.stamp) > STAMP_EPS:
            self.counts["detections_snapped"] += 1
        if snapped < self.tracking.time - STAMP_EPS:
            self.counts["detections_late"] += 1
            return
        det = TargetDetection(snapped, det.target_id, det.relative_position, det.covariance)
        heapq.heappush(self._held, (snapped, self._held_seq, det))
        self._held_seq += 1

    def release(self) -> None:
        """Process the held detections SLAM can answer for (after ``release=False``)."""
        self._release()

    def _release(self) -> None:
        """Process held detections SLAM can answer for, oldest stamp first.

        None passes an open round (its messages are fused at the round stamp, before
        tracking may move on), nor the next round's stamp (the round comes first).
        """
        limit = self._round.stamp if self._round else min(self.ready_until(), self.next_round_stamp)
        while self._held and self._held[0][0] <= limit:
            stamp = self._held[0][0]
            batch: list[TargetDetection] = []
            while self._held and self._held[0][0] <= stamp + STAMP_EPS:
                _, _, det = heapq.heappop(self._held)
                try:
                    batch.append(self.tracking.check_detection(det))
                except TrackingError as exc:
                    self.counts[f"detection_rejected:{type(exc).__name__}"] += 1
            if not batch:
                continue
            try:  # one SLAM marginal for the stamp's detections (steps 3-5)
                self.tracking.on_detections(batch)
            except (TrackingError, SlamError, GaussianError) as exc:
                self.counts[f"detection_rejected:{type(exc).__name__}"] += len(batch)
                continue
            self.counts["detections_used"] += len(batch)
            self._released.extend(batch)
            if self.on_released is not None:
                self.on_released()
            self._pose_information_due = True

    def _send_pose_information(self) -> None:
        """Steps 7-8 for every detection processed since the last call (one factor)."""
        if not self._pose_information_due:
            return
        self._pose_information_due = False
        try:
            self.tracking.send_pose_information()
        except (SlamError, GaussianError) as exc:
            self.counts[f"pose_factor_rejected:{type(exc).__name__}"] += 1
            self.tracking.forget_old_poses()

    # ------------------------------------------------------------------ step 6
    def round_due(self) -> bool:
        """True when SLAM is ready up to the next fusion stamp and no round is open."""
        return self._round is None and self.ready_until() >= self.next_round_stamp

    def open_round(self) -> list[FusionMessage | Ack]:
        """Advance tracking to the round stamp; the frames to send: one message per link,
        plus acks for neighbours' messages that had arrived early for this round."""
        if not self.round_due():
            raise RuntimeError("no fusion round is due")
        stamp = self.next_round_stamp
        self._release()
        self._send_pose_information()
        self.tracking.advance_to(stamp)
        self._round = _Round(stamp)
        frames: list[FusionMessage | Ack] = []
        for link in self.spec.links:
            try:
                frames.append(self.agent.prepare(self.tracking.belief, link.peer, stamp))
            except GaussianError as exc:  # numerically unusable belief: skip, count, go on
                self.counts[f"message_failed:{type(exc).__name__}"] += 1
        early, self._early = self._early, []
        for msg in early:
            ack = self.receive(msg)
            if ack is not None:
                frames.append(ack)
        return frames

    def receive(self, frame: FusionMessage | Ack) -> Ack | None:
        """A neighbour's frame; returns the ack to send, if any. Rejections are counted."""
        if isinstance(frame, Ack):
            self.counts["acks" if self.agent.acknowledged(frame) else "acks_ignored"] += 1
            return None
        current = self._round.stamp if self._round else None
        if current is None or abs(frame.stamp - current) > STAMP_EPS:
            horizon = (
                current + STAMP_EPS if current is not None else self.next_round_stamp - STAMP_EPS
            )
            if frame.stamp > horizon:
                self._early.append(frame)  # the neighbour is ahead: fuse it at its round
            else:
                self.counts["messages_late"] += 1
            return None
        assert self._round is not None
        try:
            belief, ack = self.agent.receive(self.tracking.belief, frame)
            self.tracking.apply_fused_belief(belief)
        except (FusionError, GaussianError, TrackingError) as exc:
            self.counts[f"messages_rejected:{type(exc).__name__}"] += 1
            return None
        self._round.peers.add(frame.sender)
        self.counts["messages_fused"] += 1
        return ack

    def round_awaiting(self) -> dict[str, MessageKind]:
        """The neighbours the open round waits for, with their link's rule: their message
        is not fused yet or, on an HS-CF link, ours is not acknowledged yet (the next
        message is the marginal minus our CF copy, which must absorb ours first)."""
        if self._round is None:
            return {}
        links, fused = self.agent.links, self._round.peers
        peers = [link.peer for link in self.spec.links]
        return {p: links[p].rule for p in peers if p not in fused or links[p].pending}

    def round_complete(self) -> bool:
        return self._round is not None and not self.round_awaiting()

    def close_round(self) -> None:
        if self._round is None:
            return
        for link in self.spec.links:
            if link.peer not in self._round.peers:
                self.agent.missed(link.peer, self._round.stamp)
                self.counts["rounds_missed"] += 1
        self._round = None
        self._rounds += 1
        self._release()

    def peer_restarted(self, peer: str, epoch: int) -> None:
        self.agent.peer_restarted(peer, epoch)

    # ------------------------------------------------------------------ outputs
    def take_released(self) -> list[TargetDetection]:
        """The detections processed since the last call (grid-snapped), oldest first.

        Reading them changes no estimate: replay, which never calls this, stays exact.
        """
        out = list(self._released)
        self._released.clear()
        return out

    def target_estimates(self, targets: Sequence[str] | None = None) -> list[TargetEstimate]:
        """Mean and covariance of ``targets`` (default: all) at the tracking time.

        Pure: the belief is an immutable ``InfoGaussian``; nothing here touches SLAM.
        """
        out = []
        for target in self.tracking.targets if targets is None else targets:
            mean, cov = self.tracking.target_estimate(target)
            out.append(TargetEstimate(target, self.tracking.time, mean, cov))
        return out

    def health(self) -> dict[str, object]:
        links = {
            peer: {
                "rule": link.rule.value,
                "degraded": link.degraded or "",
                "sent": link.sent,
                "received": link.received,
                "rejected": link.rejected,
                "ok": link.degraded is None,
            }
            for peer, link in self.agent.links.items()
        }
        return {
            "tracking_time": self.tracking.time,
            "watermark": self.watermark,
            "slam_horizon": self.slam.horizon(),
            "held_detections": len(self._held),
            "counts": dict(self.counts),
            "links": links,
            "slam": self.slam.health(),
        }
