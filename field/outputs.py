"""Where a robot node's results go: the run log, and estimates published on Zenoh.

Everything the node reports passes through here, so the node itself holds no
formatting and the recorder stays the single writer of the run log.
Published keys (DESIGN.md section 6): ``fleet/<robot>/estimate/targets`` and
``fleet/<robot>/estimate/pose`` (versioned JSON) at every round close, for dashboards
and the bridges; ``fleet/<robot>/estimate/targets_fast`` right after each batch of
detections was processed (the detected targets only, plus the detections included;
recorded on ``/<robot>/targets_fast`` with mode ``after_detection``). The fast output
only reads the tracking belief, never SLAM, so ``field replay`` (which does not
produce it) stays exact.
Extra ``EstimateSink`` objects (the ROS bridges, ``field.bridges``) get the same
estimates and a health summary at every fusion round close; a sink that raises is
counted (``sink_errors``, in the final health record) and never stops the node.
"""

from __future__ import annotations

import json
import threading
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from drivers.raw import RawSink
from estimation.fusion.accounting import homogeneous_bytes
from estimation.fusion.messages import FusionMessage
from estimation.fusion.wire import Ack, encode
from estimation.slam.base import SlamError
from estimation.types import TargetDetection
from field.journal import JournalEntry
from field.log_types import typestore
from field.recorder import RAW_FRAME, RunRecorder, to_ros_time

if TYPE_CHECKING:
    from estimation.fusion.agent import FusionAgent
    from field.estimator import RobotEstimator, TargetEstimate
    from field.node import RobotNode
    from field.reference_feed import ReferenceFeed

ESTIMATE_VERSION = 1

#: ``mode`` of the estimates published right after detections (``after_detection``)
FAST_MODE = "after_detection"


class EstimateSink(Protocol):
    """An extra consumer of the node's results, called on the estimator thread."""

    def estimates(self, stamp: float, est: RobotEstimator) -> None:
        """A fusion round closed at ``stamp``: read (never change) ``est``'s estimates."""

    def health(self, stamp: float, components: Mapping[str, Mapping[str, object]]) -> None:
        """Per-component health (``level`` 0-3 and ``message`` keys optional)."""

    def close(self) -> None:
        """Release the sink's resources (called once, by ``Outputs.close``)."""


class Outputs:
    """The run log (optional) and the Zenoh estimate publishers (optional) of one robot."""

    def __init__(
        self,
        robot: str,
        recorder: RunRecorder | None = None,
        session: Any = None,
        *,
        record_raw: bool = True,
        sinks: Sequence[EstimateSink] = (),
        reference: ReferenceFeed | None = None,
    ) -> None:
        self.robot = robot
        self.reference = reference
        self.sinks = list(sinks)
        self.sink_errors: Counter[str] = Counter()
        self.recorder = recorder
        self.record_raw = record_raw and recorder is not None
        self._lock = threading.Lock()
        self.device_health: dict[str, Any] = {}
        self.bytes_out = 0
        self.bytes_homogeneous_out = 0
        self._pub_targets = self._pub_pose = self._pub_fast = None
        if session is not None:
            self._pub_targets = session.declare_publisher(f"fleet/{robot}/estimate/targets")
            self._pub_pose = session.declare_publisher(f"fleet/{robot}/estimate/pose")
            self._pub_fast = session.declare_publisher(f"fleet/{robot}/estimate/targets_fast")

    # ------------------------------------------------------------------ inputs
    def consumed(self, value: object) -> None:
        """A measurement the estimator took, in its order (for the reference's input)."""
        if self.reference is not None:
            self.reference.feed(value)

    def raw_sink(self, device: str) -> RawSink | None:
        """The raw tap for ``device``: frames go to ``/<robot>/raw/<device>/<channel>``."""
        if not self.record_raw:
            return None
        recorder = self.recorder
        assert recorder is not None

        def sink(channel: str, stamp: float, data: bytes) -> None:
            recorder.raw(self.robot, f"{device}/{channel}", stamp, data)

        return sink

    def raw_cdr_sink(self, device: str) -> RawSink | None:
        """``raw_sink`` for frames serialized already (``recorder.raw_frame_cdr``, in the
        device process): ``(channel, stamp, cdr)`` to the same topics."""
        if not self.record_raw:
            return None
        recorder = self.recorder
        assert recorder is not None

        def sink(channel: str, stamp: float, cdr: bytes) -> None:
            recorder.write_cdr(f"/{self.robot}/raw/{device}/{channel}", RAW_FRAME, stamp, cdr)

        return sink

    def record_journal(self, entry: JournalEntry) -> None:
        if self.recorder is None:
            return
        msg = typestore().types["fieldstack_msgs/msg/JournalEntry"](
            stamp=to_ros_time(entry.stamp),
            kind=entry.kind,
            source=entry.source,
            index=entry.index,
            data=_u8(entry.data),
        )
        self.recorder.write(
            f"/{self.robot}/journal", "fieldstack_msgs/msg/JournalEntry", entry.stamp, msg
        )

    def device_status(self, device: str, value: Any) -> None:
        """A non-measurement value a driver delivered (health, position packets)."""
        with self._lock:
            self.device_health[device] = value

    # ------------------------------------------------------------------ links
    def link_frame(
        self, stamp: float, frame: FusionMessage | Ack, direction: str, est: RobotEstimator
    ) -> None:
        data = encode(frame)
        homogeneous = 0
        kind, status = "ack", "ok"
        if isinstance(frame, FusionMessage):
            kind = frame.kind.value
            homogeneous = homogeneous_bytes(est.tracking.belief.blocks)
        peer = frame.recipient if direction == "out" else frame.sender
        if direction == "out":
            with self._lock:
                self.bytes_out += len(data)
                self.bytes_homogeneous_out += homogeneous
        if self.recorder is not None:
            self.recorder.link(
                self.robot,
                stamp,
                peer=peer,
                direction=direction,
                kind=kind,
                seq=frame.seq,
                epoch=frame.epoch,
                bytes=len(data),
                bytes_homogeneous=homogeneous,
                status=status,
                data=data,
            )

    def peer_state(self, stamp: float, peer: str, state: str) -> None:
        if self.recorder is not None:
            self.recorder.health(
                self.robot, stamp, {f"link/{peer}": {"ok": state != "peer_lost", "reason": state}}
            )

    # ------------------------------------------------------------------ estimates
    def estimates(self, stamp: float, est: RobotEstimator) -> None:
        targets = est.target_estimates()
        for t in targets:
            if self.recorder is not None:
                self.recorder.target(
                    self.robot,
                    t.target_id,
                    t.stamp,
                    t.mean,
                    t.covariance,
                    est.spec.prediction,
                )
        try:
            pose = est.slam.pose(est.tracking.time)
        except SlamError:  # no pose yet (before the first measurements): targets only
            pose = None
        if pose is not None and self.recorder is not None:
            self.recorder.odometry(self.robot, pose.stamp, pose.position, pose.orientation_xyzw)
        if self._pub_targets is not None:
            self._pub_targets.put(
                json.dumps(
                    {
                        "version": ESTIMATE_VERSION,
                        "robot": self.robot,
                        "stamp": stamp,
                        "targets": [_target_json(t) for t in targets],
                    }
                ).encode()
            )
        if pose is not None and self._pub_pose is not None:
            self._pub_pose.put(
                json.dumps(
                    {
                        "version": ESTIMATE_VERSION,
                        "robot": self.robot,
                        "stamp": pose.stamp,
                        "position": pose.position.tolist(),
                        "orientation_xyzw": pose.orientation_xyzw.tolist(),
                    }
                ).encode()
            )
        if self.sinks:
            self._to_sinks("estimates", stamp, est)
            self._to_sinks("health", stamp, self._round_health(est))

    def after_detections(
        self, stamp: float, est: RobotEstimator, detections: Sequence[TargetDetection]
    ) -> None:
        """Estimates of the targets just detected, with everything fused so far.

        Reads only the tracking belief (immutable): no SLAM call, no estimator change.
        """
        if not detections or (self.recorder is None and self._pub_fast is None):
            return
        targets = est.target_estimates(list(dict.fromkeys(d.target_id for d in detections)))
        if self._pub_fast is not None:
            payload = {
                "version": ESTIMATE_VERSION,
                "robot": self.robot,
                "stamp": stamp,
                "mode": FAST_MODE,
                "detections": [{"id": d.target_id, "stamp": d.stamp} for d in detections],
                "targets": [_target_json(t) for t in targets],
            }
            self._pub_fast.put(json.dumps(payload).encode())
        if self.recorder is not None:  # message stamp: the state's time; log time: now
            msgtype = "fieldstack_msgs/msg/TargetEstimate"
            for t in targets:
                msg = typestore().types[msgtype](
                    stamp=to_ros_time(t.stamp),
                    robot=self.robot,
                    target_id=t.target_id,
                    state=np.asarray(t.mean, dtype=np.float64).reshape(4),
                    covariance=np.asarray(t.covariance, dtype=np.float64).reshape(16),
                    mode=FAST_MODE,
                )
                self.recorder.write(f"/{self.robot}/targets_fast", msgtype, stamp, msg)

    def _round_health(self, est: RobotEstimator) -> dict[str, dict[str, object]]:
        """Health for the sinks at a round close: SLAM, tracking, links, devices."""
        health: dict[str, Any] = est.health()
        components: dict[str, dict[str, object]] = {
            "slam": dict(health["slam"]),
            "tracking": {
                "tracking_time": health["tracking_time"],
                "held_detections": health["held_detections"],
                **health["counts"],
            },
        }
        for peer, link in health["links"].items():
            components[f"link/{peer}"] = {
                **link, "level": 0 if link["ok"] else 1, "message": link["degraded"] or "ok",
            }  # fmt: skip
        with self._lock:
            devices = dict(self.device_health)
        for device, value in devices.items():
            components[f"device/{device}"] = {"status": repr(value)}
        if self.sink_errors:
            components["sinks"] = {"level": 1, "message": "sink errors", **self.sink_errors}
        return components

    def _to_sinks(self, method: str, *args: Any) -> None:
        for sink in self.sinks:
            try:
                getattr(sink, method)(*args)
            except Exception as exc:  # counted and reported: a bridge never stops the node
                self.sink_errors[f"{type(sink).__name__}.{method}: {type(exc).__name__}"] += 1

    def flush(self, stamp: float, node: RobotNode) -> None:
        """Final health record (called once when the node stops), also to the sinks."""
        if self.recorder is None and not self.sinks:
            return
        health = node.health()
        components: dict[str, dict[str, Any]] = {
            "node": {
                "ok": not health["error"],
                "reason": health["error"] or "ok",
                **{k: v for k, v in health["counts"].items()},
            },
        }
        components.update(link_components(node.estimator.agent))
        self._to_sinks("health", stamp, components)
        if self.sink_errors:
            components["sinks"] = {"ok": False, "reason": "sink errors", **self.sink_errors}
        if self.recorder is not None:
            self.recorder.health(self.robot, stamp, components)

    def close(self) -> None:
        sinks, self.sinks = self.sinks, []
        for sink in sinks:
            sink.close()
        for pub in (self._pub_targets, self._pub_pose, self._pub_fast):
            if pub is not None:
                pub.undeclare()
        self._pub_targets = self._pub_pose = self._pub_fast = None


def link_components(agent: FusionAgent) -> dict[str, dict[str, Any]]:
    """Health components ``link/<peer>``: the rule in force and, if degraded, why."""
    return {
        f"link/{peer}": {
            "ok": link.degraded is None,
            "reason": link.degraded or link.rule.value,
            "rule": link.rule.value,
        }
        for peer, link in agent.links.items()
    }


def _target_json(t: TargetEstimate) -> dict[str, Any]:
    return {
        "id": t.target_id,
        "stamp": t.stamp,
        "mean": t.mean.tolist(),
        "covariance": t.covariance.tolist(),
    }


def _u8(data: bytes) -> Any:
    return np.frombuffer(data, dtype=np.uint8)
