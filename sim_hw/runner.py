"""Compose the emulated world and its devices into one run (``python -m sim_hw``).

From a scenario the runner builds the ``World``, one Zenoh peer session (listening
on the scenario's endpoint; the sim clock and the detectors publish on it) and, per
robot, the devices the scenario gives it:

- base: ``sim_hw.can_bus.RemoteCanServer`` (one python-can-remote server per robot)
  and ``sim_hw.lynx_emulator.LynxEmulator.connect(channel, world, robot_id)``;
  driver URL ``remote:127.0.0.1:PORT``.
- detector: ``sim_hw.detector.ZenohDetector(session, world, robot_id, noise=,
  rate_hz=, seed=)``; driver URL
  ``zenoh:fleet/<robot>/detections?connect=tcp/127.0.0.1:PORT``.
- autopilot: ``sim_hw.autopilot_emulator.AutopilotEmulator(world, robot_id,
  tcp_port=, seed=, imu_noise=, gps_noise=)`` serving MAVLink 2 on TCP like SITL's
  5760; driver URL ``tcp:127.0.0.1:PORT``.
- lidar: ``sim_hw.vlp16_emulator.Vlp16Emulator(world, Vlp16Config(robot_id,
  destination=, position_destination=, mount_xyz=, range_noise_m=, seed=))`` sending
  UDP to free loopback ports; driver URL ``udp://127.0.0.1:PORT?position_port=PORT``
  (the driver binds them).
- clock: ``sim_hw.clock.SimClock`` publishing on ``sim/clock`` through the session.

Faults: a scenario's optional ``faults:`` section (``sim_hw.scenario_faults``) gives
the lidar, autopilot and detector a seeded ``FaultInjector`` (drop, corrupt, truncate,
delay), and wraps the base (CAN power resets, error frames, silent controllers at
given times) and the autopilot (garbage bytes at a rate) in ``ScheduledFaults``.

One runner thread advances the ``SimClock`` in fixed ticks and, at each tick,
steps the world and then every emulator to the new sim time, in a fixed order.
An emulator that raises stops the run (the error is kept in ``Runner.error``)
rather than letting the world run on without it.
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from drivers.zenoh_config import zenoh_config
from sim_hw.clock import CLOCK_KEY, SimClock, encode_clock
from sim_hw.faults import FaultInjector
from sim_hw.scenario import AutopilotSpec, DetectorSpec, LidarSpec, RobotSpec, Scenario
from sim_hw.scenario_faults import ScheduledFaults, can_actions
from sim_hw.sensors import RelativePositionNoise
from sim_hw.truth import TruthWriter
from sim_hw.world import World

DEFAULT_TICK_S = 0.005


class Device(Protocol):
    def step(self, now: float) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class Endpoint:
    """Where a driver finds an emulated device."""

    robot: str
    device: str
    url: str


def free_port(host: str = "127.0.0.1", kind: int = socket.SOCK_STREAM) -> int:
    """A port the kernel considers free now, for a server that cannot report a port-0
    bind (Zenoh) or for a receiver that binds it later (the lidar driver)."""
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def _resolve_listen(endpoint: str) -> str:
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if port == "0":
        return f"{proto}/{host}:{free_port(host)}"
    return endpoint


class Runner:
    """Builds, steps and tears down one emulated run."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        speed: float | None = None,
        duration_s: float | None = None,
        tick_s: float = DEFAULT_TICK_S,
        hold: bool = False,
        truth_path: str | None = None,
    ) -> None:
        self.scenario = scenario
        self.speed = scenario.speed if speed is None else speed
        self.duration_s = scenario.duration_s if duration_s is None else duration_s
        self.tick_s = tick_s
        self.world = World.from_scenario(scenario)
        self.endpoints: list[Endpoint] = []
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._devices: list[tuple[str, Device]] = []
        self._closers: list[Callable[[], None]] = []
        self._thread: threading.Thread | None = None
        self._session: Any = None
        self.clock: SimClock | None = None
        self.zenoh_listen = ""
        #: with ``hold``, sim time stays at 0 (still published) until every scenario
        #: robot's liveliness token ``fleet/<id>/alive`` is up, or ``release()``
        self._release = threading.Event()
        if not hold:
            self._release.set()
        self._alive: set[str] = set()
        self._truth_path = truth_path

    # --- set-up ----------------------------------------------------------------------

    def start(self) -> list[Endpoint]:
        """Start every device and the runner thread; returns the endpoints."""
        try:
            self._open_zenoh()
            for robot in self.scenario.robots:
                self._start_robot(robot)
        except BaseException:
            self.close()
            raise
        self._thread = threading.Thread(target=self._loop, name="sim_hw-runner", daemon=True)
        self._thread.start()
        return self.endpoints

    def _open_zenoh(self) -> None:
        import zenoh

        self.zenoh_listen = _resolve_listen(self.scenario.zenoh.listen)
        self._session = zenoh.open(zenoh_config(listen=[self.zenoh_listen]))
        self._closers.append(self._session.close)
        pub = self._session.declare_publisher(CLOCK_KEY)
        self._closers.append(pub.undeclare)
        self.clock = SimClock(
            self.speed, publish=pub.put, publish_period_s=self.tick_s, stop_event=self._stop
        )
        self._publish_clock = pub.put
        self.endpoints.append(Endpoint("*", "clock", self._zenoh_url(CLOCK_KEY)))
        if not self._release.is_set():
            sub = self._session.liveliness().declare_subscriber(
                "fleet/*/alive", self._on_alive, history=True
            )
            self._closers.append(sub.undeclare)

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        robot = str(sample.key_expr).split("/")[1]
        if sample.kind == zenoh.SampleKind.PUT:
            self._alive.add(robot)
        if {r.id for r in self.scenario.robots} <= self._alive:
            self._release.set()

    def release(self) -> None:
        """Let sim time run (for a run started with ``hold``)."""
        self._release.set()

    def _zenoh_url(self, key: str) -> str:
        return f"zenoh:{key}?connect={self.zenoh_listen}"

    def _start_robot(self, robot: RobotSpec) -> None:
        devices = robot.devices
        if devices.base is not None:
            self._start_base(robot.id)
        if devices.autopilot is not None:
            self._start_autopilot(robot.id, devices.autopilot)
        if devices.lidar is not None:
            self._start_lidar(robot.id, devices.lidar)
        if devices.detector is not None:
            self._start_detector(robot.id, devices.detector)

    def _add(self, robot_id: str, name: str, device: Device, url: str) -> None:
        self._devices.append((f"{robot_id}/{name}", device))
        self._closers.append(device.close)
        self.endpoints.append(Endpoint(robot_id, name, url))

    def _start_base(self, robot_id: str) -> None:
        from sim_hw.can_bus import RemoteCanServer
        from sim_hw.lynx_emulator import LynxEmulator

        server = RemoteCanServer(channel_name=f"{robot_id}_can").start()
        self._closers.append(server.stop)
        emulator = LynxEmulator.connect(server.channel, self.world, robot_id)
        faults = self.scenario.faults_for(robot_id, "base")
        device: Device = emulator
        if faults is not None and faults.events:
            device = ScheduledFaults(emulator, can_actions(emulator, faults.events))
        self._add(robot_id, "base", device, server.url)

    def _start_autopilot(self, robot_id: str, spec: AutopilotSpec) -> None:
        from sim_hw.autopilot_emulator import AutopilotEmulator, GpsNoise, ImuNoise

        emulator = AutopilotEmulator(
            self.world,
            robot_id,
            tcp_port=spec.port,
            seed=self._seed(robot_id, 1),
            imu_noise=ImuNoise(
                accel_sigma=spec.imu.accel_std_m_s2, gyro_sigma=spec.imu.gyro_std_rad_s
            ),
            gps_noise=GpsNoise(
                horizontal_sigma_m=spec.gps.horizontal_std_m,
                vertical_sigma_m=spec.gps.vertical_std_m,
            ),
            faults=self._injector(robot_id, "autopilot", 4),
        )
        faults = self.scenario.faults_for(robot_id, "autopilot")
        device: Device = emulator
        if faults is not None and faults.garbage_bytes_per_s > 0:
            device = ScheduledFaults(
                emulator, garbage=(faults.garbage_bytes_per_s, emulator.inject_garbage)
            )
        self._add(robot_id, "autopilot", device, f"tcp:127.0.0.1:{emulator.tcp_port}")

    def _start_lidar(self, robot_id: str, spec: LidarSpec) -> None:
        from sim_hw.vlp16_emulator import Vlp16Config, Vlp16Emulator

        host = "127.0.0.1"
        data = spec.data_port or free_port(host, socket.SOCK_DGRAM)
        position = spec.position_port or free_port(host, socket.SOCK_DGRAM)
        config = Vlp16Config(
            robot_id,
            destination=(host, data),
            position_destination=(host, position),
            mount_xyz=(0.0, 0.0, spec.height_m),
            range_noise_m=spec.range_std_m,
            seed=self._seed(robot_id, 2),
        )
        emulator = Vlp16Emulator(self.world, config, self._injector(robot_id, "lidar", 5))
        self._add(robot_id, "lidar", emulator, f"udp://{host}:{data}?position_port={position}")

    def _injector(self, robot_id: str, device: str, seed: int) -> FaultInjector | None:
        """The seeded packet-fault injector the scenario asks for, if any."""
        faults = self.scenario.faults_for(robot_id, device)
        packet = None if faults is None else faults.packet_faults()
        return None if packet is None else FaultInjector(packet, self._seed(robot_id, seed))

    def _seed(self, robot_id: str, device: int) -> int:
        """A distinct, reproducible seed per robot and device."""
        return self.scenario.seed * 1000 + 10 * self.world.robot_ids().index(robot_id) + device

    def _start_detector(self, robot_id: str, spec: DetectorSpec) -> None:
        from sim_hw.detector import ZenohDetector, detections_key

        R = (
            spec.covariance
            if spec.covariance is not None
            else (
                (spec.noise_std_m**2, 0.0),
                (0.0, spec.noise_std_m**2),
            )
        )
        noise = RelativePositionNoise(R, spec.range_m)  # type: ignore[arg-type]
        detector = ZenohDetector(
            self._session,
            self.world,
            robot_id,
            noise=noise,
            rate_hz=spec.rate_hz,
            latency_s=spec.latency_s,
            seed=self._seed(robot_id, 3),
            faults=self._injector(robot_id, "detector", 6),
        )
        self._add(robot_id, "detector", detector, self._zenoh_url(detections_key(robot_id)))

    # --- running ---------------------------------------------------------------------

    def _hold(self) -> None:
        """Publish sim time 0 until released, so robots can start on the sim clock."""
        while not self._release.wait(0.1) and not self._stop.is_set():
            self._publish_clock(encode_clock(0.0, self.speed))

    def _loop(self) -> None:
        assert self.clock is not None
        truth = TruthWriter(self._truth_path, self.world) if self._truth_path else None
        if truth is not None:
            self._devices.append(("truth", truth))
        try:
            self._hold()
            while not self._stop.is_set() and self.clock.now() < self.duration_s - 1e-9:
                t = self.clock.advance(min(self.tick_s, self.duration_s - self.clock.now()))
                self.world.step(t)
                for _, device in self._devices:
                    device.step(t)
        except BaseException as err:  # an emulator failed: stop the run and report it
            self.error = err
        finally:
            if truth is not None:
                truth.close()
            self._stop.set()

    def stop(self) -> None:
        """Ask the runner thread to stop (safe from a signal handler)."""
        self._stop.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the run ends (duration reached or stopped); False on timeout."""
        return self._stop.wait(timeout)

    def close(self) -> None:
        """Stop the thread, then close devices, publishers, the session and servers."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        problems = []
        while self._closers:
            closer = self._closers.pop()
            try:
                closer()
            except Exception as err:  # keep closing the rest; report at the end
                problems.append(f"{closer!r}: {err}")
        if problems:
            raise RuntimeError("errors while closing the run: " + "; ".join(problems))

    def __enter__(self) -> Runner:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
