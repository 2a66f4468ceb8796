"""The optional ``faults:`` section of a scenario, and how the runner applies it.

One entry per robot and device (hardware-protocols.md sections 2, 5 and 6 say what the
drivers must survive)::

    faults:
      - robot: husky1
        device: lidar            # lidar | autopilot | detector: packet faults
        drop: 0.01               # probability per packet/frame/message
        corrupt: 0.01
        truncate: 0.0
        delay: 0.0
        delay_s: 0.05
      - robot: husky1
        device: autopilot
        garbage_bytes_per_s: 200 # random bytes between MAVLink frames
      - robot: husky1
        device: base             # CAN: events at sim times
        events:
          - {at_s: 5.0, kind: power_reset, joint: 102}
          - {at_s: 6.0, kind: error_frame, error_class: 0x20}
          - {at_s: 8.0, kind: silence, joint: 103, duration_s: 0.5}

GPS outages stay in ``gps_outages``. Packet faults go to the emulator's
``sim_hw.faults.FaultInjector`` (seeded per robot and device); CAN events and garbage
are fired by ``ScheduledFaults`` around the emulator's ``step``. What does not fit a
device (events on a lidar, packet faults on the CAN base, garbage anywhere but the
autopilot) is a validation error naming the key and the fix.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from sim_hw.faults import PacketFaults

Probability = Annotated[float, Field(ge=0.0, le=1.0)]
NonNegative = Annotated[float, Field(ge=0.0)]
JOINTS = (101, 102, 103, 104)
Action = tuple[float, Callable[[float], None]]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CanEvent(_Model):
    at_s: NonNegative
    kind: Literal["power_reset", "error_frame", "silence"]
    joint: int | None = None
    duration_s: Annotated[float, Field(gt=0.0)] = 0.5
    error_class: Annotated[int, Field(ge=1, le=0x1FFFFFFF)] = 0x20

    @model_validator(mode="after")
    def _joint(self) -> CanEvent:
        needs = self.kind in ("power_reset", "silence")
        if needs and self.joint not in JOINTS:
            raise ValueError(f"{self.kind} needs joint; fix: set joint to one of {JOINTS}")
        if not needs and self.joint is not None:
            raise ValueError("error_frame takes no joint; fix: remove joint")
        return self


class DeviceFaults(_Model):
    robot: str
    device: Literal["base", "autopilot", "lidar", "detector"]
    drop: Probability = 0.0
    corrupt: Probability = 0.0
    truncate: Probability = 0.0
    delay: Probability = 0.0
    delay_s: NonNegative = 0.05
    garbage_bytes_per_s: NonNegative = 0.0
    events: list[CanEvent] = []

    @model_validator(mode="after")
    def _fits_device(self) -> DeviceFaults:
        packet = any((self.drop, self.corrupt, self.truncate, self.delay))
        if self.device == "base" and packet:
            raise ValueError("the CAN base takes no packet faults; fix: use events "
                             "(power_reset, error_frame, silence) instead")  # fmt: skip
        if self.device != "base" and self.events:
            raise ValueError(f"events are CAN faults; fix: move them to device 'base' "
                             f"(the {self.device} takes drop/corrupt/truncate/delay)")  # fmt: skip
        if self.device != "autopilot" and self.garbage_bytes_per_s:
            raise ValueError("garbage_bytes_per_s is a MAVLink fault; fix: use it on "
                             "device 'autopilot' only")  # fmt: skip
        if self.device == "detector" and self.delay:
            raise ValueError("the detector does not model delays; fix: remove delay")
        return self

    def packet_faults(self) -> PacketFaults | None:
        """The ``FaultInjector`` settings, or ``None`` when no packet fault is set."""
        if not any((self.drop, self.corrupt, self.truncate, self.delay)):
            return None
        return PacketFaults(self.drop, self.corrupt, self.truncate, self.delay, self.delay_s)


class ScheduledFaults:
    """A device wrapped so that timed faults fire at the sim time they are due.

    ``actions`` are ``(at_s, fire(now))`` pairs; ``garbage`` is ``(bytes_per_s,
    inject(n))`` for a rate of random bytes (fired as whole bytes accumulate).
    """

    def __init__(
        self,
        device: Any,
        actions: list[Action] = (),  # type: ignore[assignment]
        garbage: tuple[float, Callable[[int], None]] | None = None,
    ) -> None:
        self.device = device
        self._actions = sorted(actions, key=lambda a: a[0])
        self._garbage = garbage
        self._garbage_due = 0.0
        self._last: float | None = None
        self.fired = 0

    def step(self, now: float) -> None:
        while self._actions and self._actions[0][0] <= now:
            _, fire = self._actions.pop(0)
            fire(now)
            self.fired += 1
        if self._garbage is not None and self._last is not None:
            rate, inject = self._garbage
            self._garbage_due += rate * max(0.0, now - self._last)
            if self._garbage_due >= 1.0:
                n = int(self._garbage_due)
                self._garbage_due -= n
                inject(n)
        self._last = now
        self.device.step(now)

    def close(self) -> None:
        self.device.close()


def can_actions(emulator: Any, events: list[CanEvent]) -> list[Action]:
    """``ScheduledFaults`` actions for a ``LynxEmulator``'s fault hooks."""

    def action(e: CanEvent) -> Callable[[float], None]:
        if e.kind == "power_reset":
            return lambda now: emulator.power_reset(e.joint)
        if e.kind == "silence":
            return lambda now: emulator.silence(e.joint, e.duration_s, now)
        return lambda now: emulator.inject_error_frame(e.error_class)

    return [(e.at_s, action(e)) for e in events]
