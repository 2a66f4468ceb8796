"""Husky A300 base driver: four Lynx controllers over any python-can bus.

Shaped like a python-can bus (reference/style-anchors.md, habit 3): a blocking
``recv(timeout)`` that returns typed values (``WheelOdometry`` or ``BaseHealth``),
``send``, ``command_velocity``, ``close`` and a context manager. The bus is named
by a URL ``interface:channel`` (``socketcan:can0`` on the robot,
``remote:127.0.0.1:PORT`` in emulation, ``virtual:NAME`` in one process).

What it implements (reference/hardware-protocols.md):
- 2.1-2.3 through ``drivers.lynx``: every frame's id, kind, DLC and index are
  checked; failures are counted by reason and skipped (the reference driver's
  robustness gap).
- 9.2: error frames are counted by class; bus-off and restart are tracked.
- Command streaming: demands are re-sent at ``stream_hz`` from a thread; if the
  caller stops commanding for ``watchdog_timeout_s`` (on the injected clock) the
  driver streams zero demands instead (the base stops).
- Silent controller: no feedback for ``silent_periods`` feedback periods flags the
  joint; no odometry is delivered until every joint reports travel again.
- Power reset: a travel jump the joint's velocity cannot explain, or a changed
  firmware version, is counted; the jump is bridged with velocity x dt and that
  cycle's odometry is withheld, so cumulative travel never jumps back.

No wall-clock reads: stamps, ages and the watchdog use ``clock``; a frame's stamp is
the interface's receive timestamp when it is on that clock (``drivers.receive_stamps``). The stream
thread is paced by ``threading.Event.wait``; ``recv`` timeouts are waited on the
bus and end on ``clock`` or after ``timeout`` of idle bus waits (``drivers.raw``),
so a stopped sim clock cannot hang ``recv``. Travel is taken as motor-shaft radians
(inferred).

Raw tap and replay (``drivers.raw``): ``raw_sink`` gets every received frame, error
frames included, as a 16-byte ``struct can_frame`` on channel ``can`` before it is
decoded; ``HuskyBase.from_recording(frames)`` replays them (no bus, nothing sent: the
stream thread and watchdog are off, commands raise ``HuskyReplayError``). Replay
reproduces every ``WheelOdometry``, the frame/rejection/error-class counters and the
frame-driven health events (power reset, flags, bus off/restart) exactly. Events that
depend on when the caller polled (periodic, silent/recovered, watchdog) are evaluated
at frame stamps in replay, so they may differ in stamp (not in what the frames say).

Emulated twin: ``sim_hw/lynx_emulator.py`` (no current limits, slip, CAN timing
or bus-off; its command timeout is an assumption).
"""

from __future__ import annotations

import math
import threading
from collections import Counter, deque
from collections.abc import Callable, Iterable
from types import TracebackType
from typing import Any

import can

from drivers import can_frame, lynx
from drivers.husky_health import BaseHealth, JointState
from drivers.husky_types import (
    HuskyBaseConfig,
    HuskyBaseError,
    HuskyBusError,
    HuskyClosedError,
    HuskyConfigError,
    HuskyReplayError,
    ReplayCanBus,
    parse_url,
)
from drivers.raw import CAN_CHANNEL, RawSink, Recording, RecvBudget
from drivers.receive_stamps import ReceiveStamper
from estimation.types import WheelOdometry

__all__ = ["BaseValue", "HuskyBase", "HuskyBaseConfig", "HuskyBaseError", "HuskyBusError",
           "HuskyClosedError", "HuskyConfigError", "HuskyReplayError", "parse_url"]  # fmt: skip

BaseValue = WheelOdometry | BaseHealth


def _mean_pair(values: list[tuple[float, float]]) -> tuple[float, float]:
    n = len(values)
    return sum(v[0] for v in values) / n, sum(v[1] for v in values) / n


class HuskyBase:
    """The A300 base on a CAN bus. Thread-safe: one reader, any number of commanders."""

    def __init__(
        self, url: str, clock: Callable[[], float], config: HuskyBaseConfig | None = None,
        *, raw_sink: RawSink | None = None, **bus_kwargs: Any,
    ) -> None:
        interface, channel = parse_url(url)
        try:
            bus = can.Bus(interface=interface, channel=channel, **bus_kwargs)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise HuskyBusError(f"cannot open CAN bus {url!r}: {exc}") from exc
        self._setup(url, bus, clock, config, raw_sink)

    @classmethod
    def from_recording(
        cls, frames: Iterable[tuple[str, float, bytes]], config: HuskyBaseConfig | None = None,
        *, raw_sink: RawSink | None = None,
    ) -> HuskyBase:
        """A driver that replays ``(channel, stamp, bytes)`` frames a ``raw_sink`` recorded."""
        recording = Recording(frames, [CAN_CHANNEL])
        driver = cls.__new__(cls)
        driver._setup("replay:", ReplayCanBus(recording), recording.clock, config, raw_sink)
        return driver

    def _setup(
        self, url: str, bus: can.BusABC | ReplayCanBus, clock: Callable[[], float],
        config: HuskyBaseConfig | None, raw_sink: RawSink | None,
    ) -> None:
        self.config = config or HuskyBaseConfig()
        self._clock = clock
        self._bus = bus
        self._replay = isinstance(bus, ReplayCanBus)
        self._raw_sink = raw_sink
        self.at_end = False
        self.url = url
        self._joints = {j.can_id: JointState(j) for j in self.config.joints}
        self._known_ids = frozenset(self._joints)
        self._lock = threading.RLock()
        self._send_lock = threading.Lock()
        self._ready: deque[BaseValue] = deque()
        self.frames: Counter[str] = Counter()
        self._stamper = ReceiveStamper()  # frames' receive stamps (drivers.receive_stamps)
        self.rejected: Counter[str] = Counter()
        self.error_classes: Counter[str] = Counter()
        self.bus_off = False
        self._start = clock()
        self._next_health = self._start + self.config.health_period_s
        self._odometry_count = 0
        self._wheel_demand: tuple[float, float] | None = None  # (left, right) rad/s
        self._last_command = -math.inf
        self.watchdog_tripped = False
        self.watchdog_stops = 0
        self.send_errors = 0
        self._closed = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if self.config.stream_hz > 0 and not self._replay:
            self._thread = threading.Thread(target=self._stream, name="husky-cmd", daemon=True)
            self._thread.start()

    # -- commanding ---------------------------------------------------------------
    def command_velocity(self, v: float, omega: float) -> None:
        """Command body ``v`` (m/s) and ``omega`` (rad/s); re-arms the watchdog."""
        if self._replay:
            raise HuskyReplayError("a replayed Husky base cannot be commanded")
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise HuskyConfigError(f"velocity command must be finite, got ({v}, {omega})")
        left, right = self.config.kinematics.wheel_speeds(v, omega)
        peak = max(abs(left), abs(right))
        limit = self.config.max_wheel_speed_rad_s
        if peak > limit:  # scale both sides: keeps the curvature
            left, right = left * limit / peak, right * limit / peak
        with self._lock:
            self._check_open()
            self._wheel_demand = (left, right)
            self._last_command = self._clock()
            self.watchdog_tripped = False
        self._send_demands(left, right, raise_errors=True)

    def stop(self) -> None:
        """Command zero velocity."""
        self.command_velocity(0.0, 0.0)

    def send(self, msg: can.Message) -> None:
        """Send a raw frame on the base's bus."""
        self._check_open()
        try:
            with self._send_lock:
                self._bus.send(msg)
        except can.CanError as exc:
            self.send_errors += 1
            raise HuskyBusError(f"send failed: {exc}") from exc

    def _send_demands(self, left: float, right: float, raise_errors: bool) -> None:
        for joint in self.config.joints:
            speed = left if joint.side == "left" else right
            msg = can.Message(
                arbitration_id=lynx.arbitration_id(lynx.MessageId.VELOCITY_DEMAND, joint.can_id),
                data=lynx.encode_velocity_demand(speed * joint.direction + 0.0),  # no -0.0
                is_extended_id=True,
            )
            try:
                self.send(msg)
            except HuskyBaseError:
                if raise_errors:
                    raise
                return

    def _stream(self) -> None:
        period = 1.0 / self.config.stream_hz
        while not self._stop.wait(period):
            with self._lock:
                self._watchdog(self._clock())
                demand = self._wheel_demand
            if demand is not None:
                self._send_demands(*demand, raise_errors=False)

    def _watchdog(self, now: float) -> None:
        if self._wheel_demand is None or self.watchdog_tripped:
            return
        if now - self._last_command > self.config.watchdog_timeout_s:
            self.watchdog_tripped = True
            self.watchdog_stops += 1
            self._wheel_demand = (0.0, 0.0)
            self._ready.append(self._health(now, "watchdog"))
            self._send_demands(0.0, 0.0, raise_errors=False)

    # -- receiving ----------------------------------------------------------------
    def recv(self, timeout: float | None = None) -> BaseValue | None:
        """Next ``WheelOdometry`` or ``BaseHealth``; ``None`` after ``timeout`` seconds
        (injected clock, or idle bus waits: ``drivers.raw``) or at the end of a replay."""
        self._check_open()
        budget = RecvBudget(self._clock, timeout, slice_s=1.0 / self.config.feedback_hz)
        while True:
            with self._lock:
                self._service(self._clock())
                if self._ready:
                    return self._ready.popleft()
            if self._replay:
                if not self._replay_one():
                    self.at_end = True
                    return None
                continue
            if budget.expired():
                return None
            wait = budget.wait()
            try:
                msg = self._bus.recv(wait)
            except (can.CanError, OSError) as exc:
                raise HuskyBusError(f"receive failed: {exc}") from exc
            if msg is None:
                budget.idle(wait)
                continue
            with self._lock:
                stamp = self._stamper(msg.timestamp, self._clock())
                if self._raw_sink is not None:
                    self._raw_sink(CAN_CHANNEL, stamp, can_frame.pack(msg))
                self._handle(msg, stamp)

    def _replay_one(self) -> bool:
        """Handle the next recorded frame at its stamp; False at the end of the recording."""
        msg = self._bus.recv(0.0)
        if msg is None:
            return False
        with self._lock:
            stamp = self._clock()
            if self._raw_sink is not None:
                self._raw_sink(CAN_CHANNEL, stamp, can_frame.pack(msg))
            self._handle(msg, stamp)
        return True

    def health(self, reason: str = "snapshot") -> BaseHealth:
        with self._lock:
            return self._health(self._clock(), reason)

    def _health(self, now: float, reason: str) -> BaseHealth:
        return BaseHealth(
            now, reason, tuple(j.health(now) for j in self._joints.values()),
            dict(self.frames), dict(self.rejected), dict(self.error_classes), self.bus_off,
            self.watchdog_tripped, self.watchdog_stops, self._odometry_count,
        )

    def _service(self, now: float) -> None:
        """Watchdog, silent-controller transitions and the periodic health report."""
        self._watchdog(now)
        limit = self.config.silent_after_s
        for j in self._joints.values():
            heard = self._start if j.last_feedback is None else j.last_feedback
            silent = now - heard > limit
            if silent != j.silent:
                j.silent = silent
                self._ready.append(self._health(now, "silent" if silent else "recovered"))
        if now >= self._next_health:
            self._next_health = now + self.config.health_period_s
            self._ready.append(self._health(now, "periodic"))

    def _handle(self, msg: can.Message, now: float) -> None:
        if msg.is_error_frame:
            self._handle_error_frame(msg, now)
            return
        try:
            decoded = lynx.decode(
                msg.arbitration_id, bytes(msg.data), is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame, known_can_ids=self._known_ids,
            )
        except lynx.LynxDecodeError as exc:
            self.rejected[exc.reason] += 1
            return
        if isinstance(decoded, lynx.Feedback):
            self.frames["FEEDBACK"] += 1
            self._handle_feedback(self._joints[decoded.can_id], decoded, now)
        elif isinstance(decoded, lynx.Status):
            self.frames["STATUS"] += 1
            self._handle_status(self._joints[decoded.can_id], decoded, now)
        else:
            self.frames["VELOCITY_DEMAND"] += 1  # another node commanding: seen, not used

    def _handle_error_frame(self, msg: can.Message, now: float) -> None:
        frame = lynx.decode_error_frame(msg.arbitration_id, bytes(msg.data))
        self.frames["ERROR"] += 1
        self.rejected["error_frame"] += 1
        self.error_classes.update(frame.classes)
        if frame.bus_off and not self.bus_off:
            self.bus_off = True
            self._ready.append(self._health(now, "bus_off"))
        elif frame.restarted and self.bus_off:
            self.bus_off = False
            self._ready.append(self._health(now, "bus_restarted"))

    def _handle_feedback(self, j: JointState, fb: lynx.Feedback, now: float) -> None:
        j.last_feedback = now
        j.feedback[fb.index] = fb.value
        if fb.index == lynx.FeedbackIndex.VELOCITY:
            j.velocity = fb.value
        elif fb.index == lynx.FeedbackIndex.TRAVEL:
            self._handle_travel(j, fb.value, now)

    def _handle_travel(self, j: JointState, travel: float, now: float) -> None:
        previous, j.last_travel = j.last_travel, travel
        dt, j.last_travel_stamp = now - j.last_travel_stamp, now
        if previous is None:
            j.fresh = True
            self._maybe_emit_odometry(now)
            return
        expected = j.velocity * dt
        jump = travel - previous
        # Receive stamps are not send times: on a loaded host two feedback frames can
        # arrive together (dt ~ 0) or late. Up to two feedback periods of motion at the
        # reported speed are therefore always explainable, never a power reset.
        slack = 2.0 * abs(j.velocity) / self.config.feedback_hz
        limit = self.config.reset_tolerance_rad + 0.25 * abs(expected) + slack
        if abs(jump - expected) > limit:
            self._power_reset(j, now)
            j.accum += expected  # bridge the gap; this cycle's odometry is withheld
            return
        j.accum += jump
        j.fresh = True
        self._maybe_emit_odometry(now)

    def _handle_status(self, j: JointState, st: lynx.Status, now: float) -> None:
        if st.index == lynx.StatusIndex.VERSION:
            if j.version is not None and j.version != st.value:
                self._power_reset(j, now)
            j.version = int(st.value)
            return
        flag_index = st.index in (lynx.StatusIndex.WARNING_FLAGS, lynx.StatusIndex.ERROR_FLAGS)
        changed = flag_index and j.status.get(st.index, 0) != st.value
        j.status[st.index] = st.value
        if changed:
            self._ready.append(self._health(now, "flags"))

    def _power_reset(self, j: JointState, now: float) -> None:
        j.power_resets += 1
        j.fresh = False
        self._ready.append(self._health(now, "power_reset"))

    def _maybe_emit_odometry(self, now: float) -> None:
        """One ``WheelOdometry`` per cycle in which every joint reported good travel."""
        if not all(j.fresh for j in self._joints.values()):
            return
        side: dict[str, list[tuple[float, float]]] = {"left": [], "right": []}
        for j in self._joints.values():
            d = j.joint.direction
            side[j.joint.side].append((j.accum * d, j.velocity * d))
            j.fresh = False
        l_travel, l_speed = _mean_pair(side["left"])
        r_travel, r_speed = _mean_pair(side["right"])
        self._odometry_count += 1
        self._ready.append(
            self.config.kinematics.odometry(now, l_travel, r_travel, l_speed, r_speed)
        )

    # -- lifecycle ----------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise HuskyClosedError("the Husky base driver is closed")

    def close(self) -> None:
        """Stop streaming, send one zero demand if the base was commanded, release the bus."""
        if self._closed:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self._wheel_demand is not None:
            self._send_demands(0.0, 0.0, raise_errors=False)
        self._closed = True
        self._bus.shutdown()

    def __enter__(self) -> HuskyBase:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
