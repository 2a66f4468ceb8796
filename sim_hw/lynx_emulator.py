"""Four emulated Lynx motor controllers of a Husky A300 on a python-can bus.

Implements the emulator row of reference/hardware-protocols.md sections 2 and 10:
each controller (can_id 101-104) accepts VELOCITY_DEMAND (DLC 4, float32 rad/s in
motor direction), runs a first-order motor model, and streams FEEDBACK indices
0-3 at 50 Hz and STATUS indices 0-6 at 20 Hz, each index its own DLC-5 frame.
Frames are packed here with plain ``struct``, independently of ``drivers.lynx``,
so that the driver and this twin check each other.

The wheels reach the world only through ``WorldView.set_wheel_speeds``; time comes
only from the ``now`` given to ``step`` (the runner passes ``world.now()``).

Assumptions (the sources do not say, section 2.3 "unverified"): a controller that
receives no demand for ``command_timeout_s`` (0.5 s, conservative) ramps to zero;
travel is reported in radians of the motor shaft; a power reset zeroes travel,
speed and demand and re-sends the version status at once.

Not modelled: current limits, thermal dynamics (temperatures drift slowly toward
a speed-dependent value), wheel slip, CAN timing, bus load.
"""

from __future__ import annotations

import math
import struct
import threading
from dataclasses import dataclass, field

import can

from sim_hw.interfaces import WorldView

_DEMAND_MSG, _FEEDBACK_MSG, _STATUS_MSG = 0x606B, 0x7000, 0x7001
#: (can_id, direction, side) as in section 2.1.
CONTROLLERS: tuple[tuple[int, int, str], ...] = (
    (101, +1, "left"),
    (102, +1, "left"),
    (103, -1, "right"),
    (104, -1, "right"),
)
FIRMWARE_VERSION = (1, 4, 2)


def _frame_id(msg_id: int, can_id: int) -> int:
    return (msg_id << 7) | can_id


@dataclass
class EmulatorConfig:
    time_constant_s: float = 0.08
    command_timeout_s: float = 0.5
    max_speed_rad_s: float = 16.0
    feedback_hz: float = 50.0
    status_hz: float = 20.0
    voltage_v: float = 25.6


@dataclass
class _Motor:
    can_id: int
    direction: int
    side: str
    demand: float = 0.0  # motor frame, rad/s
    speed: float = 0.0
    travel: float = 0.0
    current: float = 0.0
    last_demand: float | None = None
    silent_until: float = -math.inf
    temps: list[float] = field(default_factory=lambda: [30.0, 35.0, 32.0])
    error_flags: int = 0
    warning_flags: int = 0


class LynxEmulator:
    """The A300's four Lynx controllers, stepped by the sim runner with ``step(now)``."""

    def __init__(
        self,
        world: WorldView,
        robot_id: str,
        bus: can.BusABC,
        config: EmulatorConfig | None = None,
    ) -> None:
        self.world = world
        self.robot_id = robot_id
        self.bus = bus
        self.config = config or EmulatorConfig()
        self.motors = {cid: _Motor(cid, d, side) for cid, d, side in CONTROLLERS}
        self.counters: dict[str, int] = {
            "demands_received": 0,
            "demands_rejected": 0,
            "frames_ignored": 0,
            "feedback_sent": 0,
            "status_sent": 0,
            "command_timeouts": 0,
            "wrong_dlc_injected": 0,
            "bad_index_injected": 0,
            "unknown_id_injected": 0,
            "error_frames_injected": 0,
            "silences": 0,
            "power_resets": 0,
        }
        self._pending: list[can.Message] = []
        self._lock = threading.Lock()
        self._last_step: float | None = None
        self._next_feedback = -math.inf
        self._next_status = -math.inf

    @classmethod
    def connect(
        cls,
        channel: str,
        world: WorldView,
        robot_id: str,
        config: EmulatorConfig | None = None,
    ) -> LynxEmulator:
        """Join a python-can-remote server at ``host:port`` as a client."""
        return cls(world, robot_id, can.Bus(interface="remote", channel=channel), config)

    def close(self) -> None:
        self.bus.shutdown()

    # -- the sim loop -------------------------------------------------------------
    def step(self, now: float) -> None:
        """Take demands off the bus, advance the motors to ``now``, send what is due."""
        self._receive(now)
        dt = 0.0 if self._last_step is None else max(0.0, now - self._last_step)
        self._last_step = now
        for motor in self.motors.values():
            self._advance(motor, now, dt)
        left, right = self._side_speeds()
        self.world.set_wheel_speeds(self.robot_id, left, right)
        out: list[can.Message] = []
        if now >= self._next_feedback:
            self._next_feedback = _next_tick(self._next_feedback, now, self.config.feedback_hz)
            out += self._feedback_frames(now)
        if now >= self._next_status:
            self._next_status = _next_tick(self._next_status, now, self.config.status_hz)
            out += self._status_frames(now)
        with self._lock:
            out += self._pending
            self._pending = []
        for msg in out:
            msg.timestamp = now  # what SocketCAN would stamp on receipt, in sim time
            self.bus.send(msg)

    def _receive(self, now: float) -> None:
        while (msg := self.bus.recv(0.0)) is not None:
            arb = msg.arbitration_id
            cid = arb & 0x7F
            if msg.is_error_frame or not msg.is_extended_id or (arb >> 7) != _DEMAND_MSG:
                self.counters["frames_ignored"] += 1
                continue
            motor = self.motors.get(cid)
            if motor is None or len(msg.data) != 4:
                self.counters["demands_rejected"] += 1
                continue
            value = struct.unpack("<f", bytes(msg.data))[0]
            if not math.isfinite(value):
                self.counters["demands_rejected"] += 1
                continue
            limit = self.config.max_speed_rad_s
            motor.demand = min(max(value, -limit), limit)
            motor.last_demand = now
            self.counters["demands_received"] += 1

    def _advance(self, motor: _Motor, now: float, dt: float) -> None:
        cfg = self.config
        if motor.last_demand is not None and now - motor.last_demand > cfg.command_timeout_s:
            motor.demand = 0.0
            motor.last_demand = None
            self.counters["command_timeouts"] += 1
        previous = motor.speed
        alpha = 1.0 - math.exp(-dt / cfg.time_constant_s) if dt > 0 else 0.0
        motor.speed += (motor.demand - motor.speed) * alpha
        motor.travel += 0.5 * (previous + motor.speed) * dt
        accel = (motor.speed - previous) / dt if dt > 0 else 0.0
        motor.current = 0.8 + 0.15 * abs(motor.speed) + 0.3 * abs(accel)
        if dt > 0:
            target = 30.0 + 0.5 * abs(motor.speed)
            motor.temps = [t + (target - t) * dt / 120.0 for t in motor.temps]

    def _side_speeds(self) -> tuple[float, float]:
        sides: dict[str, list[float]] = {"left": [], "right": []}
        for m in self.motors.values():
            sides[m.side].append(m.speed * m.direction)
        return sum(sides["left"]) / 2.0, sum(sides["right"]) / 2.0

    # -- frames -------------------------------------------------------------------
    def _feedback_frames(self, now: float) -> list[can.Message]:
        out = []
        for m in self.motors.values():
            if now < m.silent_until:
                continue
            values = (m.current, self.config.voltage_v, m.speed, m.travel)
            for index, value in enumerate(values):
                out.append(_indexed(_FEEDBACK_MSG, m.can_id, struct.pack("<Bf", index, value)))
            self.counters["feedback_sent"] += 4
        return out

    def _status_frames(self, now: float) -> list[can.Message]:
        out = []
        for m in self.motors.values():
            if now < m.silent_until:
                continue
            out.append(_version_frame(m.can_id))
            for index, temp in enumerate(m.temps, start=1):
                out.append(_indexed(_STATUS_MSG, m.can_id, struct.pack("<Bf", index, temp)))
            for index, flags in ((4, 0), (5, m.warning_flags), (6, m.error_flags)):
                out.append(_indexed(_STATUS_MSG, m.can_id, struct.pack("<BI", index, flags)))
            self.counters["status_sent"] += 7
        return out

    # -- fault hooks (thread-safe; frames go out on the next step) -----------------
    def inject_wrong_dlc(self, can_id: int = 101, length: int = 3) -> None:
        """A FEEDBACK travel frame cut to ``length`` bytes (the reference driver's gap)."""
        data = struct.pack("<Bf", 3, 1.0e6)[:length] if length <= 5 else bytes(length)
        self._queue(_indexed(_FEEDBACK_MSG, can_id, data), "wrong_dlc_injected")

    def inject_bad_index(self, can_id: int = 101, index: int = 9) -> None:
        """A FEEDBACK frame with an out-of-range index and a huge value."""
        data = struct.pack("<Bf", index, 1.0e6)
        self._queue(_indexed(_FEEDBACK_MSG, can_id, data), "bad_index_injected")

    def inject_unknown_id(self, arbitration_id: int = 0x1ABCDE) -> None:
        """A frame whose id is neither Lynx demand, feedback nor status."""
        self._queue(
            _indexed(arbitration_id >> 7, arbitration_id & 0x7F, bytes(5)), "unknown_id_injected"
        )

    def inject_error_frame(self, error_class: int = 0x20) -> None:
        """A SocketCAN error frame (section 9.2; 0x20 no-ACK, 0x40 bus-off)."""
        msg = can.Message(
            arbitration_id=0x20000000 | error_class,
            data=bytes(8),
            is_error_frame=True,
            is_extended_id=False,
        )
        self._queue(msg, "error_frames_injected")

    def silence(self, can_id: int, duration_s: float, now: float) -> None:
        """Stop one controller transmitting for ``duration_s``; its motor keeps running."""
        with self._lock:
            self.motors[can_id].silent_until = now + duration_s
            self.counters["silences"] += 1

    def power_reset(self, can_id: int) -> None:
        """Reboot one controller: travel, speed and demand go to 0, version re-sent."""
        with self._lock:
            motor = self.motors[can_id]
            motor.travel = motor.speed = motor.demand = 0.0
            motor.last_demand = None
            self._pending.append(_version_frame(can_id))
            self.counters["power_resets"] += 1

    def set_flags(self, can_id: int, warning: int = 0, error: int = 0) -> None:
        with self._lock:
            self.motors[can_id].warning_flags = warning
            self.motors[can_id].error_flags = error

    def _queue(self, msg: can.Message, counter: str) -> None:
        with self._lock:
            self._pending.append(msg)
            self.counters[counter] += 1


def _indexed(msg_id: int, can_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=_frame_id(msg_id, can_id), data=data, is_extended_id=True)


def _version_frame(can_id: int) -> can.Message:
    major, minor, patch = FIRMWARE_VERSION
    return _indexed(
        _STATUS_MSG, can_id, struct.pack("<BI", 0, (major << 24) | (minor << 16) | (patch << 8))
    )


def _next_tick(previous: float, now: float, hz: float) -> float:
    """Next send time on a fixed grid; skips ticks missed by a late step."""
    period = 1.0 / hz
    if not math.isfinite(previous) or now - previous > 5 * period:
        return now + period
    return previous + period * max(1, math.floor((now - previous) / period) + 1)
