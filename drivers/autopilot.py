"""GPS/IMU autopilot driver over MAVLink 2, shaped like a python-can bus.

``Autopilot(device, clock)`` opens a link with ``pymavlink.mavutil`` (hardware-protocols.md
5.5): ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, a
serial device (``/dev/...`` or ``serial:/dev/...`` with ``baud``) or a ``.tlog`` file for
replay. ``recv(timeout)`` yields ``GpsFix`` and ``ImuSample`` values; attitude is carried
in ``ImuSample.orientation_xyzw`` (latest ATTITUDE[_QUATERNION] no older than
``attitude_max_age``). Everything else is state (heartbeat, time sync, acks) or counted.

Policies (hardware-protocols.md 5.2-5.6):

* rates: ``request_message_rates`` sends MAV_CMD_SET_MESSAGE_INTERVAL (COMMAND_LONG) and
  waits for COMMAND_ACK; a refusal or no ack falls back to REQUEST_DATA_STREAM groups;
* BAD_DATA (CRC, garbage, signature, incompat flags), unknown message ids, foreign systems
  and sequence gaps are counted in ``health()``, never delivered;
* stamps: ``mavlink_decode.TimeMapper`` (TIMESYNC, else SYSTEM_TIME, else receipt time).
  The link is read in chunks (a UDP datagram, a TCP/serial read); the injected clock is
  read once per chunk, quantized to 1 µs (a .tlog's resolution; ``tlog_path`` captures
  replay to identical values), and is the receipt time of every message the chunk ends;
* raw tap (``drivers.raw``): each chunk goes to ``raw_sink`` on channel ``mavlink`` before
  parsing; ``from_recording(frames)`` (device ``replay:``) parses the same chunks at the
  same stamps (identical values and counters) and sends nothing. The heartbeat watchdog
  also runs at each chunk stamp, so ``heartbeat_losses`` agree (but for a loss after the
  last chunk, which only a live link's idle polls see);
* ``recv`` timeouts and the heartbeat watchdog run on the injected clock, never wall time;
  ``recv(timeout)`` also ends after ``timeout`` of idle link waits (``drivers.raw``);
* signing (``SigningConfig``): pymavlink's MAVLink 2 signing, whose outgoing timestamp is
  seeded from wall time, as the protocol requires.
"""

from __future__ import annotations

import struct
from collections import Counter, deque
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, BinaryIO

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from drivers import mavlink_decode as dec
from drivers.autopilot_link import connect
from drivers.autopilot_types import (
    STREAM_OF_MESSAGE,
    AutopilotClosedError,
    AutopilotConfigError,
    AutopilotConnectionError,
    AutopilotError,
    AutopilotHealth,
    AutopilotReadOnlyError,
    AutopilotTimeoutError,
    RateResult,
    SigningConfig,
    classify_bad_data,
)
from drivers.raw import MAVLINK_CHANNEL, RawSink, Recording, RecvBudget
from estimation.types import GpsFix, ImuSample

__all__ = ["Autopilot", "AutopilotClosedError", "AutopilotConfigError", "AutopilotConnectionError",
           "AutopilotError", "AutopilotHealth", "AutopilotReadOnlyError", "AutopilotTimeoutError",
           "AutopilotValue", "RateResult", "SigningConfig"]  # fmt: skip

AutopilotValue = GpsFix | ImuSample
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_RESULT_ACCEPTED = 0
REPLAY_DEVICE = "replay:"
_CHUNK_BYTES = 65536


class Autopilot:
    """Blocking ``recv(timeout)`` of typed measurements from a MAVLink autopilot.

    ``target_system=None`` locks onto the first vehicle heartbeat (as mavutil does).
    ``heartbeat_timeout`` defaults to mavros' ``conn_timeout`` (10 s).
    """

    def __init__(
        self,
        device: str,
        clock: Callable[[], float] | None,
        *,
        baud: int = 115200,
        source_system: int = 255,
        source_component: int = 190,
        target_system: int | None = 1,
        heartbeat_timeout: float = 10.0,
        signing: SigningConfig | None = None,
        imu_covariances: dec.ImuCovariances | None = None,
        gps_uere: float = 1.0,
        attitude_max_age: float = 0.5,
        timesync_period: float = 1.0,
        gcs_heartbeat_period: float = 1.0,
        tlog_path: str | Path | None = None,
        raw_sink: RawSink | None = None,
        recording: Iterable[tuple[str, float, bytes]] | None = None,
    ) -> None:
        self._tlog_replay = device.lower().endswith(".tlog")
        if (device == REPLAY_DEVICE) != (recording is not None):
            raise AutopilotConfigError(f"device {REPLAY_DEVICE!r} goes with recording=frames")
        self._recording = None if recording is None else Recording(recording, [MAVLINK_CHANNEL])
        self._replay = self._tlog_replay or self._recording is not None
        clock = clock if self._recording is None else self._recording.clock
        if clock is None and not self._replay:
            raise AutopilotConfigError("a live link needs an injected clock")
        self._conn: Any = connect(device, self._recording, baud, source_system, source_component)
        self._clock = clock
        self._raw_sink = raw_sink
        self._parsed: deque[Any] = deque()
        self._chunk_stamp = 0.0
        if signing is not None:
            allow = None if signing.require_signed else (lambda _mav, _msgid: True)
            self._conn.setup_signing(
                signing.secret_key, sign_outgoing=True,
                allow_unsigned_callback=allow, link_id=signing.link_id,
            )  # fmt: skip
        self._target = target_system
        self._hb_timeout = heartbeat_timeout
        self._cov = imu_covariances or dec.ImuCovariances()
        self._gps_uere = gps_uere
        self._att_max_age = attitude_max_age
        self._timesync_period = timesync_period
        self._gcs_hb_period = gcs_heartbeat_period
        self._tlog: BinaryIO | None = open(tlog_path, "wb") if tlog_path else None  # noqa: SIM115
        self._mapper = dec.TimeMapper()
        self._pending: deque[AutopilotValue] = deque()
        self._acks: dict[int, int] = {}
        self._seq: dict[tuple[int, int], int] = {}
        self._imu_rank = 0
        self._att_rank = 0
        self._attitude: tuple[Any, float] | None = None
        self._last_hb: float | None = None
        self._hb_ok = False
        self._replay_now = 0.0
        self._last_sent = {"heartbeat": float("-inf"), "timesync": float("-inf")}
        self._counts = {"heartbeats": 0, "heartbeat_losses": 0, "bad_data": 0,
                        "seq_gaps": 0, "lost_messages": 0}  # fmt: skip
        self._received: Counter[str] = Counter()
        self._decoded: Counter[str] = Counter()
        self._rejected: Counter[str] = Counter()
        self._stamp_sources: Counter[str] = Counter()
        self._closed = False
        self.at_end = False

    @classmethod
    def from_recording(
        cls, frames: Iterable[tuple[str, float, bytes]], **options: Any
    ) -> Autopilot:
        """Replay ``(channel, stamp, bytes)`` chunks a ``raw_sink`` recorded (same options)."""
        return cls(REPLAY_DEVICE, None, recording=frames, **options)

    # -- python-can-like surface -------------------------------------------------
    def __enter__(self) -> Autopilot:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the link and the capture being written; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._conn.close()
        if self._tlog is not None:
            self._tlog.close()

    @property
    def local_address(self) -> tuple[str, int] | None:
        """Bound address of a UDP/TCP link (to learn an ephemeral port)."""
        port: Any = getattr(self._conn, "port", None)
        return port.getsockname() if hasattr(port, "getsockname") else None

    def recv(self, timeout: float | None = None) -> AutopilotValue | None:
        """Next measurement, or ``None`` after ``timeout`` s (injected clock) or at the
        end of a replayed capture (then ``at_end`` is set)."""
        self._check_open()
        budget = None if self._replay else RecvBudget(self._now, timeout, slice_s=0.1)
        while not self._pending:
            self._service()
            msg = self._read()
            if msg is not None:
                self._handle(msg)
                continue
            if budget is None:
                self.at_end = True
                return None
            if not self._wait(budget):
                return None
        return self._pending.popleft()

    def _wait(self, budget: RecvBudget) -> bool:
        """One bounded wait for link bytes; False once the budget is spent."""
        if budget.expired():
            return False
        wait = budget.wait()
        if not self._conn.select(wait):
            budget.idle(wait)
        return True

    def health(self) -> AutopilotHealth:
        now = self._now()
        self._watch_heartbeat(now)
        return AutopilotHealth(
            heartbeat_ok=self._hb_ok,
            last_heartbeat_age=None if self._last_hb is None else now - self._last_hb,
            **self._counts,
            received=dict(self._received),
            decoded=dict(self._decoded),
            rejected=dict(self._rejected),
            stamp_sources=dict(self._stamp_sources),
        )

    # -- commands -------------------------------------------------------------------
    def wait_heartbeat(self, timeout: float) -> None:
        """Block until a heartbeat of the target system arrives (measurements are kept)."""
        self._check_live()
        if not self._pump_until(lambda: self._last_hb is not None, timeout):
            raise AutopilotTimeoutError(f"no autopilot heartbeat within {timeout} s")

    def request_message_rates(
        self, rates_hz: Mapping[str, float], ack_timeout: float = 1.0
    ) -> dict[str, RateResult]:
        """Ask for each message at ``hz`` (<= 0 disables) with SET_MESSAGE_INTERVAL,
        falling back to REQUEST_DATA_STREAM groups where it is refused or not acked."""
        self._check_live()
        if self._target is None:
            self.wait_heartbeat(ack_timeout)
        target = int(self._target)  # type: ignore[arg-type]
        results: dict[str, RateResult] = {}
        fallback: dict[int, float] = {}
        for name, hz in rates_hz.items():
            msg_id = getattr(mavlink2, f"MAVLINK_MSG_ID_{name}", None)
            if msg_id is None:
                raise AutopilotConfigError(f"unknown MAVLink message {name!r}")
            interval_us = -1.0 if hz <= 0 else 1e6 / hz
            self._acks.pop(MAV_CMD_SET_MESSAGE_INTERVAL, None)
            self._conn.mav.command_long_send(
                target, 1, MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us, 0, 0, 0, 0, 0
            )
            self._pump_until(lambda: MAV_CMD_SET_MESSAGE_INTERVAL in self._acks, ack_timeout)
            ack = self._acks.pop(MAV_CMD_SET_MESSAGE_INTERVAL, None)
            accepted = ack == MAV_RESULT_ACCEPTED
            if not accepted and name in STREAM_OF_MESSAGE:
                stream = STREAM_OF_MESSAGE[name]
                fallback[stream] = max(fallback.get(stream, 0.0), hz)
            outcome = "accepted" if accepted else "stream_fallback"
            results[name] = RateResult(name, hz, outcome, ack)
        for stream, hz in fallback.items():
            rate = max(0, round(hz))
            self._conn.mav.request_data_stream_send(target, 1, stream, rate, 1 if rate else 0)
        return results

    # -- internals --------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise AutopilotClosedError("autopilot link is closed")

    def _check_live(self) -> None:
        self._check_open()
        if self._replay:
            raise AutopilotReadOnlyError("a replayed capture cannot be commanded")

    def _now(self) -> float:
        return self._replay_now if self._clock is None or self._tlog_replay else self._clock()

    def _pump_until(self, done: Callable[[], bool], timeout: float) -> bool:
        budget = RecvBudget(self._now, timeout, slice_s=0.05)
        while not done():
            msg = self._read()
            if msg is not None:
                self._handle(msg)
                continue
            self._service()
            if not self._wait(budget):
                return False
        return True

    def _read(self) -> Any:
        """Next parsed message, or ``None`` once nothing is buffered or waiting."""
        try:
            if self._tlog_replay:
                return self._conn.recv_msg()
            while not self._parsed:
                if not self._read_chunk():
                    return None
            return self._parsed.popleft()
        except OSError as exc:
            raise AutopilotConnectionError(f"autopilot link failed: {exc}") from exc

    def _read_chunk(self) -> bool:
        """Read what the link has (one datagram or read), tap it, parse every message in it."""
        data = self._conn.recv(_CHUNK_BYTES)
        if not data:
            return False
        data = bytes(data)
        stamp = self._now()
        if self._raw_sink is not None:
            self._raw_sink(MAVLINK_CHANNEL, stamp, data)
        self._chunk_stamp = stamp
        self._watch_heartbeat(stamp)
        self._parsed.extend(self._conn.mav.parse_buffer(data) or ())
        return True

    def _service(self) -> None:
        """Periodic GCS heartbeat and TIMESYNC request; heartbeat watchdog."""
        now = self._now()
        self._watch_heartbeat(now)
        if self._replay:
            return
        mav = self._conn.mav
        if now - self._last_sent["heartbeat"] >= self._gcs_hb_period:
            self._last_sent["heartbeat"] = now
            mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 4)
        if self._timesync_period > 0 and now - self._last_sent["timesync"] >= self._timesync_period:
            self._last_sent["timesync"] = now
            mav.timesync_send(0, round(now * 1e9))

    def _watch_heartbeat(self, now: float) -> None:
        ok = self._last_hb is not None and now - self._last_hb <= self._hb_timeout
        if self._hb_ok and not ok:
            self._counts["heartbeat_losses"] += 1
        self._hb_ok = ok

    def _receipt_time(self, msg: Any) -> float:
        if self._tlog_replay:
            self._replay_now = round(msg._timestamp * 1e6) / 1e6
            return self._replay_now
        return round(self._chunk_stamp * 1e6) / 1e6

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self._counts["bad_data"] += 1
            self._rejected[classify_bad_data(str(msg.reason))] += 1
            return
        if msg.get_msgId() < 0:
            self._rejected["unknown_msgid"] += 1
            return
        now = self._receipt_time(msg)
        if self._tlog is not None:
            self._tlog.write(struct.pack(">Q", round(now * 1e6)) + bytes(msg.get_msgbuf()))
        self._track_sequence(msg)
        self._received[kind] += 1
        system = msg.get_srcSystem()
        if kind == "HEARTBEAT" and self._target is None and msg.type != mavlink2.MAV_TYPE_GCS:
            self._target = system
        if system != self._target:
            self._rejected["foreign_system"] += 1
            return
        try:
            self._dispatch(kind, msg, now)
        except dec.DecodeError as exc:
            self._rejected[exc.reason] += 1

    def _track_sequence(self, msg: Any) -> None:
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        seq = msg.get_seq()
        last = self._seq.get(key)
        self._seq[key] = seq
        if last is not None and seq != (last + 1) % 256:
            self._counts["seq_gaps"] += 1
            self._counts["lost_messages"] += (seq - last - 1) % 256

    def _dispatch(self, kind: str, msg: Any, now: float) -> None:
        if kind == "HEARTBEAT":
            self._last_hb = now
            self._counts["heartbeats"] += 1
            self._watch_heartbeat(now)
        elif kind == "SYSTEM_TIME":
            self._mapper.on_system_time(msg.time_unix_usec, msg.time_boot_ms, now)
        elif kind == "TIMESYNC":
            if msg.tc1 == 0 and not self._replay:
                self._conn.mav.timesync_send(round(now * 1e9), msg.ts1)
            elif msg.tc1 != 0 and not self._mapper.on_timesync_reply(msg.tc1, msg.ts1, now):
                self._rejected["timesync_implausible"] += 1
        elif kind == "COMMAND_ACK":
            self._acks[msg.command] = msg.result
        elif kind == "GPS_RAW_INT":
            self._deliver(dec.gps_fix(msg, self._stamp(msg, now), self._gps_uere))
        elif kind in dec.IMU_SOURCE_RANK:
            self._imu_rank = dec.outranks(dec.IMU_SOURCE_RANK[kind], self._imu_rank)
            attitude = self._attitude
            fresh = attitude is not None and now - attitude[1] <= self._att_max_age
            orientation = attitude[0] if fresh and attitude is not None else None
            self._deliver(dec.imu_sample(msg, self._stamp(msg, now), orientation, self._cov))
        elif kind in dec.ATTITUDE_SOURCE_RANK:
            self._att_rank = dec.outranks(dec.ATTITUDE_SOURCE_RANK[kind], self._att_rank)
            self._attitude = (dec.attitude_orientation(msg), now)

    def _stamp(self, msg: Any, now: float) -> float:
        stamp = self._mapper.to_local(dec.message_time_us(msg))
        source = self._mapper.source if stamp is not None else "receipt"
        self._stamp_sources[source] += 1
        return now if stamp is None else stamp

    def _deliver(self, value: AutopilotValue) -> None:
        self._decoded[type(value).__name__] += 1
        self._pending.append(value)
