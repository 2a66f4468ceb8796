"""Launch configs: one YAML file per robot (or per emulated fleet), validated by pydantic.

A config says who the robot is, where its devices are (driver URLs), which SLAM
engine it runs, how it tracks, whom it fuses with and by which rule, on which
clock it stamps, what it logs and which bridges it starts. Unknown keys are
errors; ``load_robot_config`` (``field.fleet_config.load_fleet_config``: a fleet)
turns every problem into a ``ConfigError`` naming the file, the key, the problem
and the fix. The effective config (defaults filled in) is written into every run
directory (``dump``).
"""

from __future__ import annotations

import difflib
from collections.abc import Container, Mapping
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any, TypeVar

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    StrictInt,
    ValidationError,
    model_validator,
)

Identifier = Annotated[str, Field(pattern=r"^[A-Za-z][A-Za-z0-9_]*$")]
Positive = Annotated[float, Field(gt=0.0)]


class ConfigError(ValueError):
    """A launch config is unusable: where (file, key), what is wrong, and how to fix it."""

    def __init__(self, file: str | Path, key: str, problem: str, fix: str) -> None:
        self.file, self.key, self.problem, self.fix = str(file), key, problem, fix
        super().__init__(f"{file}: key '{key}': {problem}. Fix: {fix}")


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, use_enum_values=False)


class ClockSource(StrEnum):
    SYSTEM = "system"  # on the robot
    SIM = "sim"  # stamps from sim_hw's published clock (as ROS use_sim_time)


class SlamEngineName(StrEnum):
    LIDAR_INERTIAL = "lidar_inertial"
    WHEEL_GPS = "wheel_gps"
    LINEAR = "linear"
    LIO_SAM = "lio_sam"


class TrackingMode(StrEnum):
    """How a robot keeps its common-target estimates consistent (ddf-math §8)."""

    CONSERVATIVE = "conservative"  # HS-CF with conservative filtering (trees)
    HS_CI = "hs_ci"  # covariance intersection (any topology, dropouts)
    AUGMENTED = "augmented"  # exact, growing state (trees, full-rate)


class FusionRule(StrEnum):
    HS_CF = "hs_cf"  # channel filter: exact on trees, needs acknowledged exchange
    HS_CI = "hs_ci"  # covariance intersection: any topology


class Devices(Section):
    """Driver URLs. ``auto`` (emulation only) takes the URL sim_hw prints at start."""

    base: str | None = None
    autopilot: str | None = None
    lidar: str | None = None
    detections: str | None = None


class Datum(Section):
    """WGS-84 origin of the fleet's shared ENU world frame (every robot must use the same)."""

    latitude_deg: Annotated[float, Field(ge=-90.0, le=90.0)]
    longitude_deg: Annotated[float, Field(ge=-180.0, le=180.0)]
    altitude_m: float = 0.0


class SlamConfig(Section):
    engine: SlamEngineName
    #: the shared world frame; needed by every engine that uses GPS
    datum: Datum | None = None
    #: start pose [x, y, yaw] in the world frame (m, m, rad), when known at deployment
    initial_pose: tuple[float, float, float] | None = None
    #: engine parameters by name (the fields of the engine's config dataclass)
    params: dict[str, Any] = {}


class TargetPrior(Section):
    mean: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    variance: Positive = 100.0


class TrackingConfig(Section):
    mode: TrackingMode = TrackingMode.CONSERVATIVE
    targets: Annotated[list[Identifier], Field(min_length=1)]
    dt_s: Positive = 0.1
    process_noise: Positive = 0.08
    prior: TargetPrior = TargetPrior()


class ZenohLinkConfig(Section):
    """The robot's Zenoh session. ``peer`` (the default): it listens and connects to its
    neighbours directly. ``client``: it connects to a Zenoh router (``field router``),
    which routes between the robots, for a fleet too large for a full mesh; a client
    neither listens nor reaches anyone but its router (scouting is off)."""

    mode: str = Field(default="peer", pattern="^(peer|client)$")
    listen: list[str] = []
    connect: list[str] = []
    lease_ms: Annotated[int, Field(ge=100)] = 1000

    @model_validator(mode="after")
    def _client_has_a_router(self) -> ZenohLinkConfig:
        if self.mode == "client" and not self.connect:
            raise ValueError(
                "a client session needs its router; fix: set zenoh.connect to the "
                "router's endpoint, e.g. ['tcp/192.168.131.1:7447'] (field router)"
            )
        if self.mode == "client" and self.listen:
            raise ValueError(
                "a client session does not listen; fix: remove zenoh.listen or use mode: peer"
            )
        return self


class Neighbour(Section):
    id: Identifier
    rule: FusionRule = FusionRule.HS_CI
    #: Common targets; when omitted, the intersection of both robots' target lists.
    common_targets: list[Identifier] | None = None


class FusionSchedule(Section):
    """When rounds happen and how long one waits for a live neighbour.

    A round closes when every live neighbour's message was fused (and, on an HS-CF
    link, our message acknowledged), at once for a neighbour whose liveliness token is
    gone, else after the timeout of the link's rule: ``ack_timeout_s`` for HS-CI
    (a late message is just not fused), ``cf_timeout_s`` for HS-CF, where a miss
    degrades the link to HS-CI for the rest of the epoch (ddf-math §8). Waiting holds
    this robot's detections after the round stamp, so a long ``cf_timeout_s`` costs
    latency only while a live neighbour is behind.
    """

    period_s: Positive = 0.5
    ack_timeout_s: Positive = 0.5
    cf_timeout_s: Positive = 2.0

    def wait_s(self, awaited: Mapping[str, str], alive: Container[str]) -> float:
        """How long a round may stay open while ``awaited`` (neighbour -> its link's
        rule) are awaited; neighbours not ``alive`` are not waited for, and with none
        left the round closes at once (0)."""
        rules = {rule for peer, rule in awaited.items() if peer in alive}
        if FusionRule.HS_CF in rules:
            return self.cf_timeout_s
        return self.ack_timeout_s if rules else 0.0


class LoggingConfig(Section):
    run_dir: str = "runs"
    record_raw: bool = True
    #: build the centralized reference's input while running (field/reference_feed.py)
    reference_inputs: bool = False


class RuntimeConfig(Section):
    """The robot process's interpreter settings.

    ``gil_switch_interval_s`` is ``sys.setswitchinterval``: how long a thread may hold
    the GIL while another waits (Python's default, 5 ms, is kept). A longer interval
    lets the estimator run a detection with fewer forced hand-overs to the reader
    threads, but it also waits longer behind a busy reader or Zenoh callback. In four
    alternating A/B runs of the default fleet at 1x on 2 shared cores (3-4 runs per
    variant each; benchmarks/field_variants.py, variant ``switch 20 ms``; the committed
    results table holds the last of them), 20 ms changed
    the median detection-latency p99 by factors of 0.69-0.93 in six of the eight robot
    comparisons and of 1.25 and 1.54 in the other two (one A/B, on a slower host): a
    likely gain of about 15 %, not shown beyond this machine's noise, so not the
    default. With a longer interval the readers' frames keep their interface or
    device stamps (drivers/receive_stamps.py), and a VLP-16 sends about 15 packets
    in 20 ms, well within a socket buffer.
    ``estimator_nice`` / ``estimator_realtime`` favour the estimator thread with the
    scheduler (field/priority.py; set at most one): SCHED_FIFO is what measurably cut
    the latency; ``zenoh_realtime`` (above the estimator's) cut it further in-node;
    ``node_realtime`` (below it) gives every other thread of the node SCHED_FIFO, so
    that a thread holding the GIL is never starved by normal work.
    ``device_process``: the base, autopilot and lidar drivers run in a child process
    (field/device_host.py), so that their decoding does not hold the node's GIL. It
    costs CPU (pickling, pipes: +0.02-0.10 cores per robot in benchmarks/field.py runs).
    On the 2-core emulation host it lowered the lidar robot's GIL-blocked time, but no
    gain in its detection latency was shown (README): off by default, robot configs too.
    """

    gil_switch_interval_s: Annotated[float, Field(gt=0.0, le=0.1)] = 0.005
    #: niceness of the estimator thread (field/priority.py; negative needs CAP_SYS_NICE)
    estimator_nice: Annotated[StrictInt, Field(ge=-20, le=19)] | None = None
    #: SCHED_FIFO priority of the estimator thread (field/priority.py; CAP_SYS_NICE)
    estimator_realtime: Annotated[StrictInt, Field(ge=1, le=99)] | None = None
    #: SCHED_FIFO priority of Zenoh's runtime threads (field/priority.py; CAP_SYS_NICE)
    zenoh_realtime: Annotated[StrictInt, Field(ge=1, le=99)] | None = None
    #: SCHED_FIFO priority of every other thread of the node, below the estimator's
    #: (field/priority.py; CAP_SYS_NICE)
    node_realtime: Annotated[StrictInt, Field(ge=1, le=99)] | None = None
    #: the hardware drivers in a process of their own (field/device_host.py)
    device_process: StrictBool = False

    @model_validator(mode="after")
    def _one_priority(self) -> RuntimeConfig:
        if self.estimator_nice is not None and self.estimator_realtime is not None:
            raise ValueError(
                "estimator_nice has no effect under estimator_realtime (SCHED_FIFO); "
                "fix: set only one of them"
            )
        if self.node_realtime is not None and not (
            self.estimator_realtime is not None and self.node_realtime < self.estimator_realtime
        ):
            raise ValueError(
                "node_realtime must be below estimator_realtime (the estimator first); "
                "fix: set estimator_realtime above it, or remove node_realtime"
            )
        return self


class BridgeConfig(Section):
    ros2: bool = False
    ros2_namespace: str | None = None
    ros1: bool = False
    ros1_master_uri: str | None = None
    #: namespace of the ROS 1 outputs and ``detections`` input (default ``/<robot id>``)
    ros1_namespace: str | None = None


class DriveSegment(Section):
    """From sim time (or seconds since start) ``t`` on, command (v, omega) to the base."""

    t: Annotated[float, Field(ge=0.0)]
    v: Annotated[float, Field(ge=-2.0, le=2.0)]
    omega: Annotated[float, Field(ge=-3.0, le=3.0)]


class RobotConfig(Section):
    id: Identifier
    clock: ClockSource = ClockSource.SYSTEM
    devices: Devices = Devices()
    slam: SlamConfig
    tracking: TrackingConfig
    zenoh: ZenohLinkConfig = ZenohLinkConfig()
    neighbours: list[Neighbour] = []
    fusion: FusionSchedule = FusionSchedule()
    logging: LoggingConfig = LoggingConfig()
    bridge: BridgeConfig = BridgeConfig()
    runtime: RuntimeConfig = RuntimeConfig()
    #: a scripted drive (piecewise-constant cmd_vel), e.g. for emulated soak runs; on a
    #: robot, cmd_vel usually comes from the ROS bridge instead
    drive: list[DriveSegment] = []

    @model_validator(mode="after")
    def _consistent(self) -> RobotConfig:
        starts = [seg.t for seg in self.drive]
        if starts != sorted(starts):
            raise ValueError("drive segments must be in time order; fix: sort them by t")
        if self.drive and not self.devices.base:
            raise ValueError("a drive script needs a base; fix: set devices.base or drop drive")
        ids = [n.id for n in self.neighbours]
        if self.id in ids:
            raise ValueError(f"robot '{self.id}' lists itself as a neighbour; fix: remove it")
        dupes = sorted({i for i in ids if ids.count(i) > 1})
        if dupes:
            raise ValueError(f"neighbours {dupes} listed twice; fix: keep one entry each")
        for n in self.neighbours:
            unknown = sorted(set(n.common_targets or []) - set(self.tracking.targets))
            if unknown:
                raise ValueError(
                    f"neighbour '{n.id}' shares targets {unknown} this robot does not track; "
                    f"fix: add them to tracking.targets or remove them"
                )
        if (
            self.clock is ClockSource.SYSTEM
            and self.slam.datum is None
            and self.slam.engine is SlamEngineName.WHEEL_GPS
        ):
            raise ValueError(
                "the wheel_gps engine needs the fleet's datum; fix: add slam.datum with "
                "latitude_deg, longitude_deg, altitude_m (in emulation it comes from the "
                "scenario)"
            )
        if self.clock is ClockSource.SYSTEM:
            autos = [k for k, v in self.devices.model_dump().items() if v == "auto"]
            if autos:
                raise ValueError(
                    f"devices {autos} are 'auto' but clock is 'system'; fix: give real driver "
                    f"URLs, or set clock: sim for emulation"
                )
        return self


# ---------------------------------------------------------------------------- loading
_FIXES = {
    "missing": "add this key",
    "string_pattern_mismatch": "use letters, digits and '_', starting with a letter",
    "float_parsing": "write a number",
    "int_parsing": "write an integer",
    "bool_parsing": "write true or false",
    "list_type": "write a list",
    "too_short": "add at least one entry",
    "model_type": "write a mapping of keys",
    "greater_than": "use a larger value",
    "greater_than_equal": "use a larger value",
    "less_than": "use a smaller value",
    "less_than_equal": "use a smaller value",
}

M = TypeVar("M", bound=BaseModel)


def _fix_for(error: Any, model: type[BaseModel]) -> str:
    kind = error["type"]
    if kind == "enum":
        return f"use one of: {error.get('ctx', {}).get('expected', '')}"
    if kind == "extra_forbidden":
        known = _known_keys(model, error["loc"][:-1])
        close = difflib.get_close_matches(str(error["loc"][-1]), known, n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        return f"{hint}remove it or correct its spelling; known keys here: {', '.join(known)}"
    return _FIXES.get(kind, "see field/config.py for the expected form")


def _known_keys(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str]:
    current: Any = model
    for part in loc:
        if isinstance(part, int):
            continue
        field = getattr(current, "model_fields", {}).get(part)
        if field is None:
            return []
        annotation = field.annotation
        args = getattr(annotation, "__args__", ())
        candidates = [annotation, *args]
        current = next(
            (c for c in candidates if isinstance(c, type) and issubclass(c, BaseModel)), None
        )
        if current is None:
            return []
    return sorted(getattr(current, "model_fields", {}))


def _parse(model: type[M], data: Any, path: Path) -> M:
    if not isinstance(data, dict):
        raise ConfigError(path, "<top level>", "not a mapping of keys", "start with 'id: ...'")
    try:
        return model.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]
        key = ".".join(str(p) for p in first["loc"]) or "<top level>"
        problem, _, fix = str(first["msg"]).removeprefix("Value error, ").partition("; fix: ")
        extra = len(err.errors()) - 1
        if extra:
            problem += f" (and {extra} more problem{'s' if extra > 1 else ''})"
        raise ConfigError(path, key, problem, fix or _fix_for(first, model)) from None


def _read_yaml(path: Path) -> Any:
    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(
            path, "<file>", f"cannot read it ({err.strerror})", "check the path"
        ) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "<file>"
        raise ConfigError(path, where, "not valid YAML", "fix the YAML syntax") from None


def load(model: type[M], path: str | Path) -> M:
    """Read the YAML file at ``path`` and validate it as ``model`` (``ConfigError``)."""
    return _parse(model, _read_yaml(Path(path)), Path(path))


def load_robot_config(path: str | Path) -> RobotConfig:
    """Read and validate one robot's launch config."""
    return load(RobotConfig, path)


def dump(config: BaseModel, path: str | Path) -> None:
    """Write the effective config (defaults filled in) as YAML."""
    Path(path).write_text(yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False))
