"""Target detections over Zenoh: the wire codec and a python-can shaped driver.

Wire format, version 1 (emitted by ``sim_hw.detector`` and by perception nodes on
``fleet/<robot>/detections``, DESIGN.md section 6): a UTF-8 JSON object

    {"version": 1, "robot": "husky1", "target_id": "t1", "stamp": 12.5,
     "relative_position": [dx, dy], "covariance": [[r11, r12], [r21, r22]]}

``relative_position`` is robot minus target in the world-aligned frame (paper eq. 9),
in metres; ``covariance`` is R in m^2 and must be symmetric positive definite.
``decode`` validates everything and raises ``DetectionDecodeError`` with a short
``reason`` (a counter name) otherwise, so a malformed message is counted, never
delivered.

``DetectionBus`` is shaped like a python-can bus (style-anchors.md, habit 3):
``recv(timeout) -> TargetDetection | None``, ``close()``, context manager, and
``health()`` counters. It is configured by a URL such as
``zenoh:fleet/husky1/detections?connect=tcp/127.0.0.1:7447`` (repeat ``connect=``
or add ``listen=`` as needed). Its emulated twin is ``sim_hw.detector``; the twin
does not model perception failures such as false positives or wrong associations.

Arrivals are taken by the bus's own thread, ``zrx-detections`` (drivers/zenoh_receiver.py:
Zenoh's receive thread only hands them over, and the robot node gives that thread
Zenoh's priority). Announcing arrivals: a consumer that sets ``on_arrival`` (a callable
taking nothing) has it called on that thread right after each payload is queued, so it
can wake a thread of its own and drain the bus with ``recv(0)`` instead of keeping a
thread blocked in ``recv`` (the robot node does: ``field.inputs``). It must not block and must
not call Zenoh; an exception it raises is counted and kept in ``health()``
(``arrival_callback_errors``, ``last_arrival_error``); the payload is queued already.

Raw tap and replay (``drivers.raw``): each payload is stamped with ``clock`` when it
arrives and handed to ``raw_sink("detections", stamp, payload)`` on the caller's thread
in ``recv``, just before it is decoded (never on the receiving thread). Payloads
dropped by queue overflow are never decoded, so they are counted but not recorded.
``DetectionBus.from_recording(frames)`` decodes the recorded payloads with no Zenoh
session and gives the same detections and rejection counters.
"""

from __future__ import annotations

import json
import math
import queue
import threading
from collections import Counter
from collections.abc import Callable, Iterable
from types import TracebackType
from typing import Any, NamedTuple
from urllib.parse import parse_qs

import numpy as np

from drivers.raw import DETECTIONS_CHANNEL, RawSink, Recording
from drivers.zenoh_config import published_at, zenoh_config
from drivers.zenoh_receiver import SubscriberThread
from estimation.types import TargetDetection

WIRE_VERSION = 1
MAX_MESSAGE_BYTES = 4096
_KEYS = {"version", "robot", "target_id", "stamp", "relative_position", "covariance"}


class Arrival(NamedTuple):
    """A message as the receiving thread took it: ``wall``, the bus's ``wall`` clock
    then, and ``published``, its publisher's timestamp (real time, ``published_at``;
    NaN if none)."""

    wall: float
    published: float


class DetectionDecodeError(ValueError):
    """A message that is not a valid version-1 detection; ``reason`` names the counter."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


def encode(robot_id: str, detection: TargetDetection) -> bytes:
    """Version-1 bytes of ``detection`` as seen by robot ``robot_id``."""
    z, R = detection.relative_position, detection.covariance
    return json.dumps(
        {
            "version": WIRE_VERSION,
            "robot": robot_id,
            "target_id": detection.target_id,
            "stamp": detection.stamp,
            "relative_position": [float(z[0]), float(z[1])],
            "covariance": [[float(R[0, 0]), float(R[0, 1])], [float(R[1, 0]), float(R[1, 1])]],
        },
        separators=(",", ":"),
    ).encode()


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        kind = type(value).__name__
        raise DetectionDecodeError("bad_type", f"{what} must be a number, got {kind}")
    if not math.isfinite(value):
        raise DetectionDecodeError("not_finite", f"{what} is {value}")
    return float(value)


def decode(payload: bytes) -> tuple[str, TargetDetection]:
    """``(robot_id, detection)`` from version-1 bytes, or ``DetectionDecodeError``."""
    if len(payload) > MAX_MESSAGE_BYTES:
        raise DetectionDecodeError("too_large", f"{len(payload)} bytes > {MAX_MESSAGE_BYTES}")
    try:
        message = json.loads(payload.decode("utf-8"))  # NaN/Infinity parse, rejected below
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DetectionDecodeError("malformed", str(err)) from None
    if not isinstance(message, dict):
        raise DetectionDecodeError("malformed", "top level is not an object")
    version = message.get("version")
    if version != WIRE_VERSION:
        detail = f"version {version!r}, expected {WIRE_VERSION}"
        raise DetectionDecodeError("unknown_version", detail)
    if set(message) != _KEYS:
        missing, extra = sorted(_KEYS - set(message)), sorted(set(message) - _KEYS)
        raise DetectionDecodeError("bad_fields", f"missing {missing}, unexpected {extra}")
    robot, target = message["robot"], message["target_id"]
    if not (isinstance(robot, str) and robot and isinstance(target, str) and target):
        raise DetectionDecodeError("bad_type", "robot and target_id must be non-empty strings")
    stamp = _number(message["stamp"], "stamp")
    z, R = message["relative_position"], message["covariance"]
    if not (isinstance(z, list) and len(z) == 2):
        raise DetectionDecodeError("bad_shape", "relative_position must be a list of 2 numbers")
    rows_ok = isinstance(R, list) and all(isinstance(r, list) and len(r) == 2 for r in R)
    if not (rows_ok and len(R) == 2):
        raise DetectionDecodeError("bad_shape", "covariance must be a 2x2 list of lists")
    zv = [_number(v, "relative_position") for v in z]
    Rv = np.array([[_number(v, "covariance") for v in row] for row in R])
    if not np.allclose(Rv, Rv.T, rtol=0.0, atol=1e-12) or np.linalg.eigvalsh(Rv).min() <= 0.0:
        raise DetectionDecodeError("not_positive_definite", f"covariance {Rv.tolist()}")
    return robot, TargetDetection.create(stamp, target, zv, Rv)


def parse_url(url: str) -> tuple[str, list[str], list[str]]:
    """``zenoh:KEY?connect=EP&listen=EP`` -> (key, listen endpoints, connect endpoints)."""
    scheme, sep, rest = url.partition(":")
    if scheme != "zenoh" or not sep:
        raise ValueError(f"detections URL must start with 'zenoh:', got {url!r}")
    key, _, query = rest.partition("?")
    if not key or key.startswith("/") or key.endswith("/") or "//" in key:
        raise ValueError(f"bad Zenoh key {key!r} in {url!r}")
    params = parse_qs(query, keep_blank_values=False)
    unknown = set(params) - {"connect", "listen"}
    if unknown:
        raise ValueError(f"unknown URL parameters {sorted(unknown)} in {url!r}")
    listen, connect = params.get("listen", []), params.get("connect", [])
    if not (listen or connect):
        raise ValueError(f"{url!r} names no endpoint; add '?connect=tcp/HOST:PORT'")
    return key, listen, connect


class DetectionBus:
    """Subscriber driver for detections; decodes on the caller's thread in ``recv``.

    The receiving thread only copies bytes into a bounded queue (no Zenoh calls and no
    blocking there, ros-zenoh-integration.md section 6); when the queue is full the
    oldest message is dropped and counted. ``clock`` stamps each arrival;
    ``last_delivery`` is the arrival stamp of the last delivered detection (for
    watchdogs); with a ``wall`` clock (the field's, for latency probes),
    ``last_arrival`` is its ``Arrival`` (``None`` without one, and in a replay);
    detections keep the stamp they were sent with. ``recv(timeout)`` waits
    on the queue (an OS-level wait), so it returns even if ``clock`` stopped.
    """

    _session: Any

    def __init__(
        self,
        url: str,
        *,
        clock: Callable[[], float] | None = None,
        queue_size: int = 1024,
        robot_id: str | None = None,
        raw_sink: RawSink | None = None,
        wall: Callable[[], float] | None = None,
    ) -> None:
        import zenoh

        if raw_sink is not None and clock is None:
            raise ValueError("a raw_sink needs an injected clock to stamp arrivals")
        self.key, listen, connect = parse_url(url)
        self._setup(url, clock, queue_size, robot_id, raw_sink, None)
        self._wall = wall
        self._session = zenoh.open(zenoh_config(listen, connect))
        try:
            self._receiver = SubscriberThread(
                self._session, self.key, self._on_sample, name="detections"
            )
        except Exception:
            self._session.close()
            raise

    @classmethod
    def from_recording(
        cls, frames: Iterable[tuple[str, float, bytes]], *, robot_id: str | None = None,
        raw_sink: RawSink | None = None,
    ) -> DetectionBus:
        """Replay ``(channel, stamp, payload)`` frames a ``raw_sink`` recorded."""
        recording = Recording(frames, [DETECTIONS_CHANNEL])
        bus = cls.__new__(cls)
        bus.key = "replay"
        bus._setup("replay:", recording.clock, 1, robot_id, raw_sink, recording)
        bus._wall = None
        return bus

    def _setup(
        self, url: str, clock: Callable[[], float] | None, queue_size: int,
        robot_id: str | None, raw_sink: RawSink | None, recording: Recording | None,
    ) -> None:
        self.url = url
        self._recording = recording
        self._clock = clock
        self._robot_id = robot_id
        self._raw_sink = raw_sink
        self._queue: queue.Queue[tuple[float, bytes, Arrival | None]] = queue.Queue(queue_size)
        self._lock = threading.Lock()
        self.counts: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.last_delivery: float | None = None
        self.last_arrival: Arrival | None = None
        self._closed = False
        self.at_end = False
        #: called after each payload is queued, on Zenoh's thread (module docstring)
        self.on_arrival: Callable[[], None] | None = None
        self.last_arrival_error = ""
        self._session = None  # a replay has no Zenoh session

    def _on_sample(self, sample: Any) -> None:
        wall = self._wall
        arrival = None if wall is None else Arrival(wall(), published_at(sample))
        data = sample.payload.to_bytes()
        stamp = math.nan if self._clock is None else self._clock()
        with self._lock:
            self.counts["received"] += 1
            while True:
                try:
                    self._queue.put_nowait((stamp, data, arrival))
                    break
                except queue.Full:
                    try:
                        self._queue.get_nowait()
                        self.counts["dropped_overflow"] += 1
                    except queue.Empty:
                        pass
        announce = self.on_arrival
        if announce is not None:
            try:
                announce()
            except Exception as exc:  # kept in health, the payload is queued already
                with self._lock:
                    self.counts["arrival_callback_errors"] += 1
                    self.last_arrival_error = repr(exc)

    def recv(self, timeout: float | None = None) -> TargetDetection | None:
        """Next valid detection, or ``None`` when ``timeout`` (s) passes without a message.

        A rejected message is counted and the wait starts over (the driver reads no
        clock of its own), so a stream of bad messages can stretch one call to a few
        timeouts but never delivers a bad detection.
        """
        if self._closed:
            raise RuntimeError("DetectionBus is closed")
        while True:
            item = self._next(timeout)
            if item is None:
                return None
            stamp, data, arrival = item
            if self._raw_sink is not None:
                self._raw_sink(DETECTIONS_CHANNEL, stamp, data)
            try:
                robot, detection = decode(data)
                if self._robot_id is not None and robot != self._robot_id:
                    raise DetectionDecodeError("wrong_robot", f"{robot} != {self._robot_id}")
            except DetectionDecodeError as err:
                with self._lock:
                    self.rejected[err.reason] += 1
                continue
            with self._lock:
                self.counts["delivered"] += 1
            self.last_delivery = None if math.isnan(stamp) else stamp
            self.last_arrival = arrival
            return detection

    def _next(self, timeout: float | None) -> tuple[float, bytes, Arrival | None] | None:
        """The next (arrival stamp, payload, arrival timing): from the recording (no
        timing), or the queue."""
        if self._recording is not None:
            frame = self._recording.take()
            if frame is None:
                self.at_end = True
                return None
            with self._lock:
                self.counts["received"] += 1
            return frame.stamp, frame.data, None
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def health(self) -> dict[str, Any]:
        """Counters for the health log: received, delivered, dropped, rejected by reason."""
        with self._lock:
            counts, rejected = dict(self.counts), dict(self.rejected)
        return {
            "url": self.url,
            **{k: counts.get(k, 0) for k in ("received", "delivered", "dropped_overflow")},
            **self._arrival_errors(counts),
            **(self._receiver.health() if self._session is not None else {}),
            "rejected": dict(rejected),
            "queued": self._queue.qsize(),
            "last_delivery": self.last_delivery,
        }

    def _arrival_errors(self, counts: dict[str, int]) -> dict[str, Any]:
        n = counts.get("arrival_callback_errors", 0)
        if not n:
            return {}
        return {"arrival_callback_errors": n, "last_arrival_error": self.last_arrival_error}

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._session is None:  # a replay
            return
        try:
            self._receiver.close()
        finally:
            self._session.close()

    def __enter__(self) -> DetectionBus:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
