"""Scenario files for ``python -m sim_hw``: one YAML file describes an emulated run.

A scenario holds the world geometry (a room, walls, boxes, cylinders), the robots
with their start poses, true kinematics and devices, the targets (paper eq. 8) with
their scripted inputs, the noise models, the GPS outages and where each device
listens. Every section is a pydantic model with unknown keys forbidden, so a typo
fails loudly. ``load_scenario`` turns any problem into a ``ScenarioError`` that
names the file, the key, the problem and the fix.

Ports set to 0 mean "any free port, chosen at start and printed".
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from sim_hw.scenario_faults import DeviceFaults

#: Husky A300 kinematics from the Lynx control config (hardware-protocols.md section 2.3):
#: wheel_separation 0.562 m x wheel_separation_multiplier 1.75.
NOMINAL_WHEEL_RADIUS_M = 0.1625
NOMINAL_TRACK_M = 0.562 * 1.75

DEFAULT_SCENARIO = Path(__file__).with_name("scenarios") / "default.yaml"

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
Port = Annotated[int, Field(ge=0, le=65535)]
Positive = Annotated[float, Field(gt=0.0)]
NonNegative = Annotated[float, Field(ge=0.0)]


class ScenarioError(ValueError):
    """A scenario file is unusable; the message says where, what and how to fix it."""

    def __init__(self, file: str | Path, key: str, problem: str, fix: str) -> None:
        self.file, self.key, self.problem, self.fix = str(file), key, problem, fix
        super().__init__(f"{file}: key '{key}': {problem}. Fix: {fix}")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Room(_Model):
    """Four walls enclosing the rectangle [xmin, xmax] x [ymin, ymax]."""

    xmin: float
    ymin: float
    xmax: float
    ymax: float
    height: Positive = 3.0

    @model_validator(mode="after")
    def _ordered(self) -> Room:
        if not (self.xmin < self.xmax and self.ymin < self.ymax):
            raise ValueError("room needs xmin < xmax and ymin < ymax; fix: swap the bounds")
        return self


class Wall(_Model):
    start: Vec2
    end: Vec2
    height: Positive = 3.0


class Box(_Model):
    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> Box:
        if not all(a < b for a, b in zip(self.min, self.max, strict=True)):
            raise ValueError("box needs min < max on every axis; fix: swap min and max")
        return self


class Cylinder(_Model):
    center: Vec2
    radius: Positive
    height: Positive
    z_min: float = 0.0


class WorldSpec(_Model):
    physics_dt_s: Positive = 0.005
    room: Room | None = None
    walls: list[Wall] = []
    boxes: list[Box] = []
    cylinders: list[Cylinder] = []


class Datum(_Model):
    latitude_deg: Annotated[float, Field(ge=-90.0, le=90.0)] = 40.0076
    longitude_deg: Annotated[float, Field(ge=-180.0, le=180.0)] = -105.2659
    altitude_m: float = 1624.0


class Pose2(_Model):
    x: float
    y: float
    yaw: float = 0.0


class BaseSpec(_Model):
    """Skid-steer base; the true geometry may differ from the nominal the driver uses."""

    true_wheel_radius_m: Positive = NOMINAL_WHEEL_RADIUS_M
    true_track_m: Positive = NOMINAL_TRACK_M
    slip: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.0
    slip_noise: NonNegative = 0.0


class GpsNoise(_Model):
    horizontal_std_m: NonNegative = 0.5
    vertical_std_m: NonNegative = 1.0


class ImuNoise(_Model):
    accel_std_m_s2: NonNegative = 0.05
    gyro_std_rad_s: NonNegative = 0.005


class AutopilotSpec(_Model):
    port: Port = 0
    gps: GpsNoise = GpsNoise()
    imu: ImuNoise = ImuNoise()


class LidarSpec(_Model):
    data_port: Port = 0
    position_port: Port = 0
    height_m: float = 0.6
    range_std_m: NonNegative = 0.01


class DetectorSpec(_Model):
    """Relative position detections, paper eq. 9: z = robot - target + v, v ~ N(0, R)."""

    rate_hz: Positive = 2.0
    range_m: Positive = 15.0
    noise_std_m: Positive = 0.3
    #: Full 2x2 R; overrides ``noise_std_m`` when given.
    covariance: tuple[Vec2, Vec2] | None = None
    #: processing time from capture (the stamp) to publication, s (sim_hw.detector)
    latency_s: float = Field(default=0.0, ge=0.0)

    @model_validator(mode="after")
    def _pd(self) -> DetectorSpec:
        if self.covariance is not None:
            (a, b), (c, d) = self.covariance
            if abs(b - c) > 1e-12 or a <= 0 or a * d - b * c <= 0:
                raise ValueError(
                    "covariance must be symmetric positive definite; "
                    "fix: e.g. [[0.09, 0.0], [0.0, 0.09]]"
                )
        return self


class Devices(_Model):
    base: BaseSpec | None = BaseSpec()
    autopilot: AutopilotSpec | None = AutopilotSpec()
    lidar: LidarSpec | None = None
    detector: DetectorSpec | None = DetectorSpec()


class RobotSpec(_Model):
    id: Annotated[str, Field(pattern=r"^[A-Za-z][A-Za-z0-9_]*$")]
    start: Pose2
    devices: Devices = Devices()


class InputStep(_Model):
    """From sim time ``t`` on, the target's input ``u`` (m/s^2 on X and Y) is held."""

    t: NonNegative
    u: Vec2


class TargetSpec(_Model):
    id: Annotated[str, Field(pattern=r"^[A-Za-z][A-Za-z0-9_]*$")]
    initial: tuple[float, float, float, float]
    script: list[InputStep] = []

    @model_validator(mode="after")
    def _sorted(self) -> TargetSpec:
        times = [s.t for s in self.script]
        if times != sorted(times):
            raise ValueError("script steps must be sorted by t; fix: order them by time")
        return self


class TargetModel(_Model):
    """Paper eq. 8: t_{k+1} = F t_k + G u_k + w_k, w_k ~ N(0, process_noise * I)."""

    dt_s: Positive = 1.0
    process_noise: NonNegative = 0.08


class Outage(_Model):
    robot: str
    start_s: NonNegative
    end_s: NonNegative

    @model_validator(mode="after")
    def _ordered(self) -> Outage:
        if self.end_s <= self.start_s:
            raise ValueError("outage needs end_s > start_s; fix: swap or widen the window")
        return self


class ZenohSpec(_Model):
    #: Endpoint the emulator session listens on; port 0 picks a free one.
    listen: str = "tcp/127.0.0.1:0"


class Scenario(_Model):
    name: str
    seed: int = 0
    duration_s: Positive = 120.0
    #: Sim seconds per wall second; 0 runs as fast as possible.
    speed: NonNegative = 1.0
    datum: Datum = Datum()
    world: WorldSpec = WorldSpec()
    robots: Annotated[list[RobotSpec], Field(min_length=1)]
    targets: list[TargetSpec] = []
    target_model: TargetModel = TargetModel()
    gps_outages: list[Outage] = []
    #: Optional device faults per robot and device (``sim_hw.scenario_faults``).
    faults: list[DeviceFaults] = []
    zenoh: ZenohSpec = ZenohSpec()

    @model_validator(mode="after")
    def _references(self) -> Scenario:
        robot_ids = [r.id for r in self.robots]
        for ids, what in ((robot_ids, "robot"), ([t.id for t in self.targets], "target")):
            dupes = sorted({i for i in ids if ids.count(i) > 1})
            if dupes:
                raise ValueError(f"duplicate {what} ids {dupes}; fix: give each a unique id")
        for outage in self.gps_outages:
            if outage.robot not in robot_ids:
                raise ValueError(
                    f"gps_outages names unknown robot '{outage.robot}'; fix: use one of {robot_ids}"
                )
        self._check_faults()
        return self

    def _check_faults(self) -> None:
        robots = {r.id: r for r in self.robots}
        seen: set[tuple[str, str]] = set()
        for f in self.faults:
            robot = robots.get(f.robot)
            if robot is None:
                raise ValueError(f"faults names unknown robot '{f.robot}'; "
                                 f"fix: use one of {sorted(robots)}")  # fmt: skip
            if getattr(robot.devices, f.device) is None:
                raise ValueError(f"faults for {f.robot}'s {f.device}, which it does not have; "
                                 f"fix: add devices.{f.device} or remove the entry")  # fmt: skip
            if (f.robot, f.device) in seen:
                raise ValueError(f"two faults entries for {f.robot}'s {f.device}; "
                                 "fix: merge them into one")  # fmt: skip
            seen.add((f.robot, f.device))

    def faults_for(self, robot_id: str, device: str) -> DeviceFaults | None:
        """The ``faults`` entry of one robot's device, if any."""
        return next((f for f in self.faults if (f.robot, f.device) == (robot_id, device)), None)


_FIXES = {
    "missing": "add this key",
    "extra_forbidden": "remove it or correct its spelling (unknown keys are not allowed)",
    "float_parsing": "write a number",
    "float_type": "write a number",
    "int_parsing": "write an integer",
    "int_from_float": "write an integer",
    "string_type": "write a string",
    "string_pattern_mismatch": "use letters, digits and '_', starting with a letter",
    "greater_than": "use a larger value",
    "greater_than_equal": "use a larger value",
    "less_than": "use a smaller value",
    "less_than_equal": "use a smaller value",
    "too_short": "add at least one entry",
    "tuple_type": "write a list of numbers",
    "list_type": "write a list",
    "model_type": "write a mapping of keys",
    "too_long": "remove the extra entries",
}


def _error_from_validation(path: Path, err: ValidationError) -> ScenarioError:
    first = err.errors()[0]
    loc = list(first["loc"])
    message = str(first["msg"]).removeprefix("Value error, ")
    problem, _, fix = message.partition("; fix: ")
    if first["type"] == "missing" and loc and isinstance(loc[-1], int):
        fix = f"give the full list (entry {loc.pop()} is missing)"
        problem = "too few entries"
    if not fix:
        fix = _FIXES.get(first["type"], "see sim_hw/scenario.py for the expected form")
    key = ".".join(str(part) for part in loc) or "<top level>"
    more = len(err.errors()) - 1
    if more:
        problem += f" (and {more} more problem{'s' if more > 1 else ''})"
    return ScenarioError(path, key, problem, fix)


def parse_scenario(data: Any, path: str | Path = "<scenario>") -> Scenario:
    """Validate already-loaded YAML data; errors name ``path``."""
    if not isinstance(data, dict):
        raise ScenarioError(path, "<top level>", "not a mapping", "start with 'name: ...'")
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise _error_from_validation(Path(path), err) from None


def load_scenario(path: str | Path = DEFAULT_SCENARIO) -> Scenario:
    """Read and validate a scenario YAML file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        problem = f"cannot read it ({err.strerror})"
        raise ScenarioError(path, "<file>", problem, "check the path") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "<file>"
        raise ScenarioError(path, where, f"not valid YAML ({err})", "fix the YAML syntax") from None
    return parse_scenario(data, path)
