"""Health values of the Husky A300 base driver (reference/hardware-protocols.md 2.3, 9.2).

``BaseHealth`` is what ``HuskyBase.recv`` delivers beside ``WheelOdometry``: frame
counters by type, rejected frames by reason, per-joint feedback age, temperatures
and controller flags, bus-off and watchdog state, and why it was emitted.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from drivers import lynx


@dataclass(frozen=True, slots=True)
class JointHealth:
    """One controller as the driver last heard it; ``None`` where nothing arrived yet."""

    name: str
    can_id: int
    feedback_age_s: float | None
    silent: bool
    power_resets: int
    version: str | None = None
    motor_temp_c: float | None = None
    mcu_temp_c: float | None = None
    pcb_temp_c: float | None = None
    status_flags: int = 0
    warning_flags: int = 0
    error_flags: int = 0
    current_a: float | None = None
    voltage_v: float | None = None


@dataclass(frozen=True, slots=True)
class BaseHealth:
    """A snapshot of the driver's view of the base.

    ``reason`` says why it was emitted: ``periodic``, ``silent`` (a controller
    stopped reporting), ``recovered``, ``power_reset``, ``bus_off``, ``bus_restarted``,
    ``flags`` (controller error/warning flags changed) or ``watchdog``.
    """

    stamp: float
    reason: str
    joints: tuple[JointHealth, ...]
    frames: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    error_classes: dict[str, int] = field(default_factory=dict)
    bus_off: bool = False
    watchdog_tripped: bool = False
    watchdog_stops: int = 0
    odometry_delivered: int = 0

    @property
    def ok(self) -> bool:
        """No silent controller, no error flags, bus on, watchdog not tripped."""
        return not (
            self.bus_off
            or self.watchdog_tripped
            or any(j.silent or j.error_flags for j in self.joints)
        )

    def joint(self, can_id: int) -> JointHealth:
        for j in self.joints:
            if j.can_id == can_id:
                return j
        raise KeyError(can_id)


class JointState:
    """What the driver knows of one controller (mutable, owned by the driver's lock).

    ``accum`` is the joint's travel since the driver started, in motor radians,
    with power-reset jumps bridged; ``fresh`` marks good travel in this cycle.
    """

    def __init__(self, joint: lynx.Joint) -> None:
        self.joint = joint
        self.last_feedback: float | None = None
        self.last_travel: float | None = None
        self.last_travel_stamp = 0.0
        self.accum = 0.0
        self.velocity = 0.0
        self.fresh = False
        self.silent = False
        self.power_resets = 0
        self.version: int | None = None
        self.status: dict[lynx.StatusIndex, float | int] = {}
        self.feedback: dict[lynx.FeedbackIndex, float] = {}

    def health(self, now: float) -> JointHealth:
        s, f, idx = self.status, self.feedback, lynx.StatusIndex
        age = None if self.last_feedback is None else now - self.last_feedback
        version = None if self.version is None else str(lynx.FirmwareVersion.from_u32(self.version))
        return JointHealth(
            self.joint.name, self.joint.can_id, age, self.silent, self.power_resets, version,
            _opt_float(s.get(idx.MOTOR_TEMP)), _opt_float(s.get(idx.MCU_TEMP)),
            _opt_float(s.get(idx.PCB_TEMP)), int(s.get(idx.STATUS_FLAGS, 0)),
            int(s.get(idx.WARNING_FLAGS, 0)), int(s.get(idx.ERROR_FLAGS, 0)),
            f.get(lynx.FeedbackIndex.CURRENT), f.get(lynx.FeedbackIndex.VOLTAGE),
        )


def _opt_float(value: float | int | None) -> float | None:
    return None if value is None else float(value)
