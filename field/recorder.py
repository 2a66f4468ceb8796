"""The run log: one MCAP file per run (DESIGN.md section 7).

Topics (``<robot>`` is the robot id):

- ``/<robot>/raw/<device>``: raw device bytes exactly as received
  (``fieldstack_msgs/msg/RawFrame``), enough to re-run the drivers (``field replay``);
- ``/<robot>/slam/odometry``: the SLAM pose (``nav_msgs/msg/Odometry``);
- ``/<robot>/targets``: target estimates (``fieldstack_msgs/msg/TargetEstimate``);
- ``/<robot>/links``: fusion frames in and out (``fieldstack_msgs/msg/LinkFrame``);
- ``/<robot>/diagnostics``: health (``diagnostic_msgs/msg/DiagnosticArray``);
- ``/truth/<robot>/odometry`` and ``/truth/targets`` (robot ``truth``): ground truth,
  when the run is emulated (same types as the estimates).

Log time is the message's stamp (system or sim time, in ns); writes are serialized
by a lock so that driver threads and the estimator may record concurrently.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer

from field.log_types import typestore


def to_ros_time(stamp: float) -> Any:
    store = typestore()
    ns = round(stamp * 1e9)
    return store.types["builtin_interfaces/msg/Time"](
        sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000
    )


def from_ros_time(t: Any) -> float:
    return float(t.sec) + float(t.nanosec) * 1e-9


#: every message type the stack records; their serializers and schemas are made when a
#: recorder opens (rosbags generates them on first use: 20 ms uncontended per nested
#: type, over 100 ms on a loaded machine, which used to stall the estimator at start-up)
LOGGED_TYPES = (
    "fieldstack_msgs/msg/RawFrame",
    "fieldstack_msgs/msg/JournalEntry",
    "fieldstack_msgs/msg/TargetEstimate",
    "fieldstack_msgs/msg/LinkFrame",
    "nav_msgs/msg/Odometry",
    "diagnostic_msgs/msg/DiagnosticArray",
)


RAW_FRAME = "fieldstack_msgs/msg/RawFrame"


def raw_frame_cdr(device: str, stamp: float, data: bytes) -> bytes:
    """A raw frame of ``device`` (``<kind>/<channel>``) as its logged CDR bytes."""
    msg = typestore().types[RAW_FRAME](
        stamp=to_ros_time(stamp),
        stamp_s=float(stamp),
        device=device,
        data=np.frombuffer(data, dtype=np.uint8),
    )
    return bytes(typestore().serialize_cdr(msg, RAW_FRAME))


class RunRecorder:
    """Writes typed messages into one MCAP file; a context manager that always finishes it."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = self.path.open("wb")
        self._writer = Writer(self._file)
        self._writer.start(profile="ros2", library="fieldstack")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._lock = threading.Lock()
        self._closed = False
        self.counts: dict[str, int] = {}
        for msgtype in LOGGED_TYPES:
            typestore().get_msgdef(msgtype)  # generates the nested types' code too
            self._schema(msgtype)

    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _schema(self, msgtype: str) -> int:
        if msgtype not in self._schemas:
            text, _ = typestore().generate_msgdef(msgtype)
            self._schemas[msgtype] = self._writer.register_schema(msgtype, "ros2msg", text.encode())
        return self._schemas[msgtype]

    def _channel(self, topic: str, msgtype: str) -> int:
        if topic not in self._channels:
            self._channels[topic] = self._writer.register_channel(
                topic, "cdr", self._schema(msgtype)
            )
        return self._channels[topic]

    def write(self, topic: str, msgtype: str, stamp: float, message: Any) -> None:
        """Serialize ``message`` (a rosbags dataclass of ``msgtype``) at log time ``stamp``."""
        self.write_cdr(topic, msgtype, stamp, typestore().serialize_cdr(message, msgtype))

    def write_cdr(self, topic: str, msgtype: str, stamp: float, data: bytes) -> None:
        """Write a message already serialized as CDR (e.g. ``raw_frame_cdr`` in the
        device process, field/device_host.py) at log time ``stamp``."""
        ns = round(stamp * 1e9)
        with self._lock:
            if self._closed:
                raise RuntimeError(f"recorder {self.path} is closed")
            channel = self._channel(topic, msgtype)
            self._writer.add_message(channel, log_time=ns, data=bytes(data), publish_time=ns)
            self.counts[topic] = self.counts.get(topic, 0) + 1

    def metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """An MCAP metadata record (e.g. ``run``: robot, start stamp, epoch)."""
        with self._lock:
            self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    # ------------------------------------------------------------------ typed helpers
    def raw(self, robot: str, device: str, stamp: float, data: bytes) -> None:
        cdr = raw_frame_cdr(device, stamp, data)
        self.write_cdr(f"/{robot}/raw/{device}", RAW_FRAME, stamp, cdr)

    def target(
        self,
        robot: str,
        target_id: str,
        stamp: float,
        state: Any,
        covariance: Any,
        mode: str,
        topic: str | None = None,
    ) -> None:
        msg = typestore().types["fieldstack_msgs/msg/TargetEstimate"](
            stamp=to_ros_time(stamp),
            robot=robot,
            target_id=target_id,
            state=np.asarray(state, dtype=np.float64).reshape(4),
            covariance=np.asarray(covariance, dtype=np.float64).reshape(16),
            mode=mode,
        )
        self.write(topic or f"/{robot}/targets", "fieldstack_msgs/msg/TargetEstimate", stamp, msg)

    def truth_target(self, target_id: str, stamp: float, state: Any) -> None:
        """True target state (zero covariance) on ``/truth/targets``."""
        self.target("truth", target_id, stamp, state, np.zeros(16), "truth", "/truth/targets")

    def link(self, robot: str, stamp: float, **fields: Any) -> None:
        data = np.frombuffer(fields.pop("data", b""), dtype=np.uint8)
        msg = typestore().types["fieldstack_msgs/msg/LinkFrame"](
            stamp=to_ros_time(stamp), robot=robot, data=data, **fields
        )
        self.write(f"/{robot}/links", "fieldstack_msgs/msg/LinkFrame", stamp, msg)

    def odometry(
        self,
        robot: str,
        stamp: float,
        position: Any,
        orientation_xyzw: Any,
        covariance: Any = None,
        topic: str | None = None,
    ) -> None:
        types = typestore().types
        pose_cov = np.zeros(36) if covariance is None else np.asarray(covariance).reshape(36)
        p = np.asarray(position, dtype=np.float64).reshape(3)
        q = np.asarray(orientation_xyzw, dtype=np.float64).reshape(4)
        msg = types["nav_msgs/msg/Odometry"](
            header=types["std_msgs/msg/Header"](stamp=to_ros_time(stamp), frame_id="map"),
            child_frame_id=f"{robot}/base_link",
            pose=types["geometry_msgs/msg/PoseWithCovariance"](
                pose=types["geometry_msgs/msg/Pose"](
                    position=types["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                    orientation=types["geometry_msgs/msg/Quaternion"](
                        x=q[0], y=q[1], z=q[2], w=q[3]
                    ),
                ),
                covariance=pose_cov.astype(np.float64),
            ),
            twist=types["geometry_msgs/msg/TwistWithCovariance"](
                twist=types["geometry_msgs/msg/Twist"](
                    linear=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                    angular=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                ),
                covariance=np.zeros(36),
            ),
        )
        self.write(topic or f"/{robot}/slam/odometry", "nav_msgs/msg/Odometry", stamp, msg)

    def truth_pose(self, robot: str, stamp: float, position: Any, orientation_xyzw: Any) -> None:
        """True robot pose on ``/truth/<robot>/odometry``."""
        self.odometry(robot, stamp, position, orientation_xyzw, topic=f"/truth/{robot}/odometry")

    def health(self, robot: str, stamp: float, components: Mapping[str, Mapping[str, Any]]) -> None:
        """One DiagnosticStatus per component; level WARN when the component says ``ok: False``."""
        types = typestore().types
        statuses = []
        for name, values in components.items():
            ok = bool(values.get("ok", True))
            statuses.append(
                types["diagnostic_msgs/msg/DiagnosticStatus"](
                    level=0 if ok else 1,
                    name=f"{robot}/{name}",
                    message="ok" if ok else str(values.get("reason", "degraded")),
                    hardware_id=robot,
                    values=[
                        types["diagnostic_msgs/msg/KeyValue"](key=str(k), value=str(v))
                        for k, v in values.items()
                    ],
                )
            )
        msg = types["diagnostic_msgs/msg/DiagnosticArray"](
            header=types["std_msgs/msg/Header"](stamp=to_ros_time(stamp), frame_id=""),
            status=statuses,
        )
        self.write(f"/{robot}/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", stamp, msg)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.finish()
            self._file.close()


@dataclass(frozen=True)
class LoggedMessage:
    topic: str
    msgtype: str
    log_time: float
    message: Any


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """Every metadata record of a run log, by name."""
    with Path(path).open("rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


def read_topics(path: str | Path) -> set[str]:
    """The topics of a run log (from its summary; empty when it has none)."""
    with Path(path).open("rb") as f:
        summary = make_reader(f).get_summary()
    return {c.topic for c in summary.channels.values()} if summary else set()


def read_log(
    path: str | Path, topics: set[str] | None = None, *, file_order: bool = False
) -> Iterator[LoggedMessage]:
    """Every message of a run log, deserialized: in log-time order, or with
    ``file_order`` in the order it was written (the journal's order)."""
    store = typestore()
    with Path(path).open("rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(
            topics=sorted(topics) if topics else None, log_time_order=not file_order
        ):
            if schema is None:
                continue
            yield LoggedMessage(
                channel.topic,
                schema.name,
                message.log_time * 1e-9,
                store.deserialize_cdr(message.data, schema.name),
            )
