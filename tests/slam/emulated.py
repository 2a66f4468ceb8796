"""Deterministic emulated runs: sim_hw World + device emulators + the real drivers.

One run steps the world of sim_hw/scenarios/default.yaml (hall geometry, robots'
true kinematics, targets, GPS noise) in-process at the physics rate (5 ms) and,
for each robot, the device emulators and the drivers that decode their bytes:

- base: ``HuskyBase`` (drivers/husky_base.py) commands a scripted ``cmd_vel`` over a
  python-can ``virtual`` bus to the ``LynxEmulator``, whose motors move the robot
  through ``World.set_wheel_speeds``; the driver's ``WheelOdometry`` (50 Hz) is
  recorded (the real CAN path, for every fixture);
- autopilot: ``AutopilotEmulator`` sends MAVLink 2 over loopback UDP to the
  ``Autopilot`` driver (``udpin``), which yields ``ImuSample`` (HIGHRES_IMU 200 Hz,
  with ATTITUDE) and ``GpsFix`` (GPS_RAW_INT 10 Hz);
- lidar (lidar robots only): ``Vlp16Emulator`` packets go through the Velodyne
  codec (``parse_packet``) and ``ScanAssembler`` into ``LidarScan`` s (10 Hz);
- detector: ``DetectorEmulator`` payloads decoded by ``drivers.detections.decode``.

Every clock is the world's sim time, so a run depends only on its arguments: the
same call gives the same streams (nothing is cached on disk; ``emulate`` is
memoised per session). Duration is kept short (10-20 s) because the ray casting
of a full-resolution VLP-16 costs ~0.3 CPU s per simulated second here.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache

import can
import numpy as np

from drivers.autopilot import Autopilot
from drivers.detections import decode as decode_detection
from drivers.husky_base import HuskyBase, HuskyBaseConfig
from drivers.velodyne.assembler import ScanAssembler
from drivers.velodyne.codec import parse_packet
from drivers.velodyne.stamps import resolve_hour
from estimation.geodesy import LocalTangentPlane
from estimation.slam.lidar_inertial import LidarInertialEngine, LioConfig
from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine
from estimation.types import GpsFix, ImuSample, LidarScan, TargetDetection, WheelOdometry
from sim_hw.autopilot_emulator import AutopilotEmulator, GpsNoise
from sim_hw.detector import DetectorEmulator
from sim_hw.lynx_emulator import LynxEmulator
from sim_hw.scenario import DEFAULT_SCENARIO, load_scenario
from sim_hw.sensors import RelativePositionNoise
from sim_hw.vlp16_emulator import Vlp16Config, Vlp16Emulator
from sim_hw.world import RobotSetup, TargetSetup, World, scene_from_scenario

PHYSICS_DT = 0.005
CMD_EVERY = 10  # cmd_vel at 20 Hz
LIDAR_HEIGHT = 0.6
_channel_ids = itertools.count()

#: Scripted drives (v m/s, omega rad/s) by robot; ``phase`` varies with the seed.
Drive = Callable[[float, float], tuple[float, float]]
DRIVES: dict[str, Drive] = {
    "husky1": lambda t, ph: (min(0.8, 0.4 * t), 0.25 * math.sin(0.4 * t + ph)),
    "husky2": lambda t, ph: (min(0.7, 0.35 * t), -0.2 * math.sin(0.3 * t + ph)),
}


@dataclass
class RobotStreams:
    """What one robot's drivers delivered, and the truth at every physics step."""

    robot_id: str
    measurements: list = field(default_factory=list)
    detections: list[TargetDetection] = field(default_factory=list)
    truth_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    truth: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # x, y, yaw
    counts: dict[str, int] = field(default_factory=dict)

    def truth_at(self, t: float) -> np.ndarray:
        """Truth (x, y, yaw) at ``t`` (linear interpolation between physics steps)."""
        return np.array([
            np.interp(t, self.truth_t, self.truth[:, 0]),
            np.interp(t, self.truth_t, self.truth[:, 1]),
            np.interp(t, self.truth_t, np.unwrap(self.truth[:, 2])),
        ])

    def of_type(self, kind: type) -> list:
        return [m for m in self.measurements if isinstance(m, kind)]


@dataclass
class EmulatedRun:
    seed: int
    duration: float
    datum: LocalTangentPlane
    robots: dict[str, RobotStreams]
    target_t: np.ndarray  # the eq. 8 grid (s)
    targets: dict[str, np.ndarray]  # (len(target_t), 4) true states [X, Xdot, Y, Ydot]
    target_dt: float
    lidar_robots: tuple[str, ...]


class _RobotRig:
    """The emulators of one robot and the drivers reading them."""

    def __init__(self, world: World, rid: str, seed: int, lidar: bool, spec) -> None:
        self.rid = rid
        self.streams = RobotStreams(rid)
        channel = f"slam-emulated-{next(_channel_ids)}"
        self.lynx = LynxEmulator(world, rid, can.Bus(interface="virtual", channel=channel))
        self.base = HuskyBase(f"virtual:{channel}", world.now, HuskyBaseConfig(stream_hz=0))
        self.autopilot = Autopilot("udpin:127.0.0.1:0", world.now, heartbeat_timeout=60.0)
        gps = spec.devices.autopilot.gps
        self.ap_emulator = AutopilotEmulator(
            world, rid, udp_port=self.autopilot.local_address[1], seed=seed,
            gps_noise=GpsNoise(gps.horizontal_std_m, gps.vertical_std_m),
        )
        for name, hz in (("HIGHRES_IMU", 200.0), ("GPS_RAW_INT", 10.0), ("ATTITUDE", 50.0),
                         ("RAW_IMU", 0.0), ("SCALED_IMU2", 0.0)):
            self.ap_emulator.set_rate(name, hz, world.now())
        self.packets: list[bytes] = []
        self.vlp: Vlp16Emulator | None = None
        self.assembler = ScanAssembler()
        if lidar:
            self.vlp = Vlp16Emulator(
                world,
                Vlp16Config(rid, ("127.0.0.1", 9), mount_xyz=(0.0, 0.0, LIDAR_HEIGHT),
                            range_noise_m=spec.devices.lidar.range_std_m, seed=seed),
                send=lambda payload, _dest: self.packets.append(payload),
            )
        det = spec.devices.detector
        R = np.asarray(det.covariance) if det.covariance is not None else (
            np.eye(2) * det.noise_std_m**2)
        self.payloads: list[bytes] = []
        self.detector = DetectorEmulator(
            world, rid, self.payloads.append, RelativePositionNoise(R, det.range_m),
            rate_hz=det.rate_hz, seed=seed + 17,
        )

    def step(self, t: float) -> None:
        self.lynx.step(t)
        self.ap_emulator.step(t)
        if self.vlp is not None:
            self.vlp.step(t)
        self.detector.step(t)

    def drain(self, t: float) -> None:
        out = self.streams.measurements
        while (value := self.base.recv(0.0)) is not None:
            if isinstance(value, WheelOdometry):
                out.append(value)
        while (value := self.autopilot.recv(0.0)) is not None:
            out.append(value)
        for payload in self.packets:
            info = parse_packet(payload)
            out.extend(self.assembler.add(payload, info, resolve_hour(info.timestamp_us, t)))
        self.packets.clear()
        for payload in self.payloads:
            self.streams.detections.append(decode_detection(payload)[1])
        self.payloads.clear()

    def close(self) -> None:
        self.base.close()
        self.lynx.close()
        self.autopilot.close()
        self.ap_emulator.close()
        if self.vlp is not None:
            self.vlp.close()


def _world(seed: int, robot_ids: tuple[str, ...]):
    scenario = load_scenario(DEFAULT_SCENARIO)
    specs = {r.id: r for r in scenario.robots}
    setups = []
    for rid in robot_ids:
        r, b = specs[rid], specs[rid].devices.base
        setups.append(RobotSetup(rid, r.start.x, r.start.y, r.start.yaw, b.true_wheel_radius_m,
                                 b.true_track_m, b.slip, b.slip_noise))
    targets = [
        TargetSetup(t.id, t.initial) for t in scenario.targets
    ]
    world = World(
        scene_from_scenario(scenario), setups, targets,
        target_dt=scenario.target_model.dt_s, process_noise=scenario.target_model.process_noise,
        datum=World.from_scenario(scenario).datum, physics_dt=PHYSICS_DT, seed=seed,
    )
    return world, specs, scenario.target_model.dt_s


@lru_cache(maxsize=16)
def emulate(
    seed: int, duration: float, robot_ids: tuple[str, ...] = ("husky1",),
    lidar_robots: tuple[str, ...] = ("husky1",),
) -> EmulatedRun:
    """Run the emulated world for ``duration`` s of sim time (see module docstring)."""
    world, specs, target_dt = _world(seed, robot_ids)
    rigs = [_RobotRig(world, rid, 100 * seed + k, rid in lidar_robots, specs[rid])
            for k, rid in enumerate(robot_ids)]
    phase = float(np.random.default_rng(seed).uniform(0.0, 2.0 * math.pi))
    truth: dict[str, list] = {rid: [] for rid in robot_ids}
    target_t, target_x = [], {tid: [] for tid in world.target_states()}
    try:
        for i in range(round(duration / PHYSICS_DT) + 1):
            t = i * PHYSICS_DT
            world.step(t)
            for rig in rigs:
                if i % CMD_EVERY == 0:
                    rig.base.command_velocity(*DRIVES[rig.rid](t, phase))
                rig.step(t)
                rig.drain(t)
                rt = world.robot_truth(rig.rid)
                truth[rig.rid].append((t, rt.position[0], rt.position[1], rt.yaw))
            if abs(t / target_dt - round(t / target_dt)) < 1e-9:
                target_t.append(t)
                for tid, state in world.target_states().items():
                    target_x[tid].append(state)
        for rig in rigs:
            rig.streams.counts = {
                "can_odometry": len(rig.streams.of_type(WheelOdometry)),
                "imu": len(rig.streams.of_type(ImuSample)),
                "gps": len(rig.streams.of_type(GpsFix)),
                "scans": len(rig.streams.of_type(LidarScan)),
                "detections": len(rig.streams.detections),
            }
    finally:
        for rig in rigs:
            rig.close()
    order = {ImuSample: 0, WheelOdometry: 1, GpsFix: 2, LidarScan: 3}
    robots = {}
    for rig in rigs:
        s = rig.streams
        s.measurements.sort(key=lambda m: (m.stamp, order[type(m)]))
        arr = np.asarray(truth[rig.rid])
        s.truth_t, s.truth = arr[:, 0], arr[:, 1:]
        robots[rig.rid] = s
    return EmulatedRun(
        seed, duration, LocalTangentPlane.from_datum(world.datum), robots,
        np.asarray(target_t), {k: np.asarray(v) for k, v in target_x.items()}, target_dt,
        tuple(lidar_robots),
    )


def perturbed_start(streams: RobotStreams, seed: int, sxy: float, syaw: float):
    """Truth at t = 0 plus a draw from the engine's own prior (so NEES can be checked)."""
    rng = np.random.default_rng(10_000 + seed)
    x, y, yaw = streams.truth_at(0.0)
    return x + rng.normal(0.0, sxy), y + rng.normal(0.0, sxy), yaw + rng.normal(0.0, syaw)


def wheel_gps_engine(run: EmulatedRun, rid: str, inflation: float = 1.0) -> WheelGpsEngine:
    """A wheel-GPS engine that has ingested robot ``rid``'s streams."""
    base = WheelGpsConfig(datum=run.datum, noise_inflation=inflation)
    start = perturbed_start(run.robots[rid], run.seed, *base.initial_sigma)
    engine = WheelGpsEngine(WheelGpsConfig(datum=run.datum, initial_pose=start,
                                           noise_inflation=inflation))
    for m in run.robots[rid].measurements:
        engine.ingest(m)
    return engine


def lio_config(run: EmulatedRun, rid: str, inflation: float = 1.0) -> LioConfig:
    """Lidar 0.6 m above the base, GPS in the run's datum, start drawn from the prior."""
    T = np.eye(4)
    T[2, 3] = LIDAR_HEIGHT
    base = LioConfig(T_body_lidar=tuple(map(tuple, T)), datum=run.datum,
                     noise_inflation=inflation)
    x, y, yaw = perturbed_start(run.robots[rid], run.seed, base.initial_position_sigma,
                                 base.initial_yaw_sigma)
    return LioConfig(T_body_lidar=base.T_body_lidar, datum=run.datum, initial_yaw=float(yaw),
                     initial_position=(float(x), float(y), 0.0), noise_inflation=inflation)


def lidar_engine(run: EmulatedRun, rid: str, inflation: float = 1.0) -> LidarInertialEngine:
    """A lidar-inertial engine that has ingested robot ``rid``'s streams."""
    engine = LidarInertialEngine(lio_config(run, rid, inflation))
    for m in run.robots[rid].measurements:
        engine.ingest(m)
    return engine
