"""The emulated world: robots, targets and landmarks behind ``WorldView``.

``World`` implements ``sim_hw.interfaces.WorldView`` (DESIGN.md section 5): device
emulators read ground truth from it and the CAN base emulator drives the robots
through ``set_wheel_speeds``, the only way a robot moves. ``step(t)`` advances
everything to sim time ``t``; the runner calls it from one thread, while emulator
threads may call ``set_wheel_speeds`` or read truth at any time (a lock guards the
state).

Robots are skid-steer bases: with actual wheel speeds (w_l, w_r) in rad/s, true
wheel radius r and effective track b,

    v = r (w_l + w_r) / 2 * (1 - s),   omega = r (w_r - w_l) / b * (1 - s),

where s is the slip fraction (a constant plus optional Gaussian jitter per physics
step). Motion is integrated exactly along arcs, so a constant command gives a circle
of radius v / omega regardless of the step size. The IMU truth is the specific
force in FLU (dv/dt forward, v omega to the left, +g up) and the yaw rate.

Targets follow paper eq. 8 (``sim_hw.targets``). Randomness (slip jitter, target
noise) comes from generators spawned from one seed, so a run is reproducible given
the same sequence of calls. Not modelled: terrain, tilt, wheel-ground dynamics
beyond the slip fraction, collisions.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

import numpy as np

from sim_hw.geometry import Scene
from sim_hw.interfaces import GeodeticDatum, RobotTruth
from sim_hw.scenario import (
    NOMINAL_TRACK_M,
    NOMINAL_WHEEL_RADIUS_M,
    Scenario,
)
from sim_hw.targets import InputScript, Target

GRAVITY_M_S2 = 9.80665
DEFAULT_DATUM = GeodeticDatum(40.0076, -105.2659, 1624.0)


@dataclass(frozen=True)
class RobotSetup:
    """A robot's start pose and true base geometry."""

    robot_id: str
    x: float
    y: float
    yaw: float = 0.0
    wheel_radius_m: float = NOMINAL_WHEEL_RADIUS_M
    track_m: float = NOMINAL_TRACK_M
    slip: float = 0.0
    slip_noise: float = 0.0


@dataclass(frozen=True)
class TargetSetup:
    target_id: str
    initial: tuple[float, float, float, float]
    script: InputScript = field(default_factory=InputScript)


class _Robot:
    """Mutable skid-steer state of one robot."""

    def __init__(self, setup: RobotSetup, rng: np.random.Generator) -> None:
        self.setup = setup
        self.rng = rng
        self.x, self.y, self.yaw = setup.x, setup.y, setup.yaw
        self.v = 0.0
        self.omega = 0.0
        self.accel = 0.0
        self.wheels = (0.0, 0.0)

    def body_rates(self) -> tuple[float, float]:
        s = self.setup
        slip = s.slip
        if s.slip_noise > 0.0:
            slip += s.slip_noise * float(self.rng.standard_normal())
        keep = 1.0 - min(max(slip, 0.0), 0.95)
        wl, wr = self.wheels
        v = s.wheel_radius_m * (wl + wr) / 2.0 * keep
        omega = s.wheel_radius_m * (wr - wl) / s.track_m * keep
        return v, omega

    def integrate(self, dt: float) -> None:
        v, omega = self.body_rates()
        if abs(omega) > 1e-9:
            yaw_end = self.yaw + omega * dt
            self.x += v / omega * (math.sin(yaw_end) - math.sin(self.yaw))
            self.y -= v / omega * (math.cos(yaw_end) - math.cos(self.yaw))
            self.yaw = math.atan2(math.sin(yaw_end), math.cos(yaw_end))
        else:
            self.x += v * dt * math.cos(self.yaw)
            self.y += v * dt * math.sin(self.yaw)
        self.accel = (v - self.v) / dt
        self.v, self.omega = v, omega

    def truth(self, stamp: float) -> RobotTruth:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return RobotTruth(
            stamp=stamp,
            position=np.array([self.x, self.y, 0.0]),
            yaw=self.yaw,
            velocity=np.array([self.v * c, self.v * s, 0.0]),
            yaw_rate=self.omega,
            specific_force_body=np.array([self.accel, self.v * self.omega, GRAVITY_M_S2]),
            angular_velocity_body=np.array([0.0, 0.0, self.omega]),
            wheel_speeds=self.wheels,
        )


class World:
    """Ground truth of an emulated run; implements ``WorldView``."""

    def __init__(
        self,
        scene: Scene,
        robots: list[RobotSetup],
        targets: list[TargetSetup] = (),  # type: ignore[assignment]
        *,
        target_dt: float = 1.0,
        process_noise: float = 0.08,
        gps_outages: dict[str, list[tuple[float, float]]] | None = None,
        datum: GeodeticDatum = DEFAULT_DATUM,
        physics_dt: float = 0.005,
        seed: int = 0,
    ) -> None:
        if physics_dt <= 0.0 or target_dt <= 0.0:
            raise ValueError("physics_dt and target_dt must be positive")
        self.scene = scene
        self.datum = datum
        self.physics_dt = physics_dt
        self._lock = threading.RLock()
        self._t = 0.0
        streams = np.random.SeedSequence(seed).spawn(len(robots) + len(targets))
        self._robots = {
            r.robot_id: _Robot(r, np.random.default_rng(ss))
            for r, ss in zip(robots, streams[: len(robots)], strict=True)
        }
        if len(self._robots) != len(robots):
            raise ValueError("robot ids must be unique")
        self._targets = {
            t.target_id: Target(
                np.asarray(t.initial), t.script, target_dt, process_noise, np.random.default_rng(ss)
            )
            for t, ss in zip(targets, streams[len(robots) :], strict=True)
        }
        self._outages = {rid: list(windows) for rid, windows in (gps_outages or {}).items()}

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> World:
        """Build the world a scenario file describes."""
        return cls(
            scene_from_scenario(scenario),
            [
                RobotSetup(
                    r.id,
                    r.start.x,
                    r.start.y,
                    r.start.yaw,
                    *(
                        (b.true_wheel_radius_m, b.true_track_m, b.slip, b.slip_noise)
                        if (b := r.devices.base) is not None
                        else ()
                    ),
                )
                for r in scenario.robots
            ],
            [
                TargetSetup(
                    t.id,
                    t.initial,
                    InputScript(tuple(s.t for s in t.script), tuple(s.u for s in t.script)),
                )
                for t in scenario.targets
            ],
            target_dt=scenario.target_model.dt_s,
            process_noise=scenario.target_model.process_noise,
            gps_outages={
                r.id: [(o.start_s, o.end_s) for o in scenario.gps_outages if o.robot == r.id]
                for r in scenario.robots
            },
            datum=GeodeticDatum(**scenario.datum.model_dump()),
            physics_dt=scenario.world.physics_dt_s,
            seed=scenario.seed,
        )

    # --- WorldView -------------------------------------------------------------------

    def now(self) -> float:
        with self._lock:
            return self._t

    def robot_ids(self) -> list[str]:
        return list(self._robots)

    def robot_truth(self, robot_id: str) -> RobotTruth:
        with self._lock:
            return self._robot(robot_id).truth(self._t)

    def set_wheel_speeds(self, robot_id: str, left_rad_s: float, right_rad_s: float) -> None:
        if not (math.isfinite(left_rad_s) and math.isfinite(right_rad_s)):
            raise ValueError(f"wheel speeds must be finite, got {left_rad_s}, {right_rad_s}")
        with self._lock:
            self._robot(robot_id).wheels = (float(left_rad_s), float(right_rad_s))

    def raycast(self, origins: np.ndarray, directions: np.ndarray, max_range: float) -> np.ndarray:
        return self.scene.raycast(origins, directions, max_range)

    def target_states(self) -> dict[str, np.ndarray]:
        with self._lock:
            return {tid: target.state_at(self._t) for tid, target in self._targets.items()}

    def gps_available(self, robot_id: str) -> bool:
        with self._lock:
            self._robot(robot_id)
            return not any(a <= self._t < b for a, b in self._outages.get(robot_id, ()))

    # --- stepping --------------------------------------------------------------------

    def step(self, t: float) -> None:
        """Advance robots and targets to sim time ``t`` (no-op if ``t`` is not later)."""
        with self._lock:
            span = t - self._t
            if span <= 0.0:
                return
            n = max(1, math.ceil(span / self.physics_dt - 1e-9))
            dt = span / n
            for _ in range(n):
                for robot in self._robots.values():
                    robot.integrate(dt)
            self._t = t
            for target in self._targets.values():
                target.advance_to(t)

    def _robot(self, robot_id: str) -> _Robot:
        try:
            return self._robots[robot_id]
        except KeyError:
            raise KeyError(f"unknown robot '{robot_id}', known: {list(self._robots)}") from None


def scene_from_scenario(scenario: Scenario) -> Scene:
    """Walls (room sides and free walls), boxes and cylinders as ``Scene`` arrays."""
    spec = scenario.world
    walls = [(*w.start, *w.end, w.height) for w in spec.walls]
    if (room := spec.room) is not None:
        x0, y0, x1, y1 = room.xmin, room.ymin, room.xmax, room.ymax
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        walls += [(*corners[i], *corners[(i + 1) % 4], room.height) for i in range(4)]
    boxes = [(*b.min, *b.max) for b in spec.boxes]
    cylinders = [(*c.center, c.radius, c.z_min, c.z_min + c.height) for c in spec.cylinders]
    return Scene(walls=np.array(walls), boxes=np.array(boxes), cylinders=np.array(cylinders))
