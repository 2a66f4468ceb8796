"""The linear testbed world: robots, landmarks, GPS-like fixes, moving targets.

Everything is linear-Gaussian so that the exact posterior is available in closed
form (DESIGN.md §4, "a linear reference engine for exact tests"):

- robots drive scripted circles; their true path is piecewise linear between
  odometry stamps, and odometry is the true displacement plus N(0, σ² Δt I) noise
  (so a step splits exactly at any stamp, see odometry.py);
- static landmarks are observed as landmark minus robot position, within a range;
- GPS-like fixes are the true position plus noise, every ``gps_period``;
- targets move by paper eq. 8 with scripted inputs u(t) = a ⊙ [cos νt, sin νt]
  and process noise N(0, q I);
- detections follow paper eq. 9 (robot minus target position + noise), only
  within ``detection_range`` of the robot.

All stamps lie on the grid k·dt (dt = the target step), and every random draw
comes from streams seeded by ``WorldConfig.seed``: a world is reproducible.
``stream(robot)`` lists a robot's measurements in processing order: a detection
is released once the odometry covering its stamp has arrived.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from estimation.gaussian import FloatArray
from estimation.models import ConstantVelocityModel
from estimation.testbed.measurements import LandmarkObservation, OdometryStep, PositionFix
from estimation.types import TargetDetection


@dataclass(frozen=True)
class RobotSpec:
    """A robot driving a circle: c + r [cos(ωt + φ), sin(ωt + φ)] at odometry stamps."""

    name: str
    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 8.0
    angular_speed: float = 0.1
    phase: float = 0.0

    def waypoint(self, t: float) -> FloatArray:
        a = self.angular_speed * t + self.phase
        return np.array(self.center) + self.radius * np.array([np.cos(a), np.sin(a)])


@dataclass(frozen=True)
class TargetSpec:
    """A target of eq. 8: initial [X, Ẋ, Y, Ẏ] and the scripted input amplitude/frequency."""

    target_id: str
    initial_state: tuple[float, float, float, float]
    input_amplitude: tuple[float, float] = (0.0, 0.0)
    input_frequency: float = 0.0

    def input(self, t: float) -> FloatArray:
        nu = self.input_frequency * t
        return np.array(self.input_amplitude) * np.array([np.cos(nu), np.sin(nu)])


@dataclass(frozen=True)
class WorldConfig:
    """Rates (multiples of ``dt``), noise levels and ranges of the testbed world."""

    seed: int = 0
    duration: float = 20.0
    dt: float = 0.1
    odometry_period: float = 0.5
    odometry_sigma: float = 0.05
    prior_sigma: float = 0.1
    landmark_count: int = 8
    landmark_extent: float = 15.0
    landmark_sigma: float = 0.3
    landmark_range: float = 12.0
    gps_period: float = 2.0
    gps_sigma: float = 1.0
    detection_period: float = 0.7
    detection_sigma: float = 0.5
    detection_range: float = 15.0
    target_q: float = 1e-3


def _ticks(period: float, dt: float, what: str) -> int:
    n = round(period / dt)
    if n < 1 or abs(n * dt - period) > 1e-9 * max(1.0, period):
        raise ValueError(f"{what} = {period} s must be a positive multiple of dt = {dt} s")
    return n


class LinearWorld:
    """Ground truth and measurements of one reproducible testbed run."""

    def __init__(
        self,
        config: WorldConfig,
        robots: Sequence[RobotSpec],
        targets: Sequence[TargetSpec] = (),
        landmarks: Mapping[str, Sequence[float]] | None = None,
    ) -> None:
        self.config = config
        self.robots = {r.name: r for r in robots}
        if len(self.robots) != len(robots):
            raise ValueError("robot names must be unique")
        self.targets = {t.target_id: t for t in targets}
        self._n_odo = _ticks(config.odometry_period, config.dt, "odometry_period")
        self._n_gps = _ticks(config.gps_period, config.dt, "gps_period")
        self._n_det = _ticks(config.detection_period, config.dt, "detection_period")
        self._n_end = _ticks(config.duration, config.dt, "duration")
        self.model = ConstantVelocityModel(dt=config.dt)
        self.landmarks = self._make_landmarks(landmarks)
        self._target_truth = self._simulate_targets()
        self._streams = {spec.name: self._simulate_robot(i, spec) for i, spec in enumerate(robots)}

    # ------------------------------------------------------------------ random streams
    def _rng(self, *stream: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([self.config.seed, *stream]))

    def _make_landmarks(self, given: Mapping[str, Sequence[float]] | None) -> dict[str, FloatArray]:
        if given is not None:
            return {k: np.asarray(v, dtype=float).reshape(2) for k, v in given.items()}
        rng = self._rng(0)
        e = self.config.landmark_extent
        pts = rng.uniform(-e, e, size=(self.config.landmark_count, 2))
        return {f"L{i}": p for i, p in enumerate(pts)}

    def _simulate_targets(self) -> dict[str, FloatArray]:
        truth: dict[str, FloatArray] = {}
        m = self.model
        for j, spec in enumerate(self.targets.values()):
            rng = self._rng(1, j)
            states = np.zeros((self._n_end + 1, 4))
            states[0] = spec.initial_state
            for k in range(self._n_end):
                w = rng.normal(scale=np.sqrt(self.config.target_q), size=4)
                states[k + 1] = m.F @ states[k] + m.G @ spec.input(k * self.config.dt) + w
            truth[spec.target_id] = states
        return truth

    # ------------------------------------------------------------------ truth
    def stamp(self, tick: int) -> float:
        return round(tick * self.config.dt, 9)

    def _tick(self, stamp: float) -> int:
        k = round(stamp / self.config.dt)
        if abs(self.stamp(k) - stamp) > 1e-9 or not 0 <= k <= self._n_end:
            raise ValueError(f"stamp {stamp} is not on the world's grid of {self.config.dt} s")
        return k

    def robot_position(self, robot: str, stamp: float) -> FloatArray:
        """True position: the circle at odometry stamps, linear in between."""
        spec = self.robots[robot]
        k = self._tick(stamp)
        a = (k // self._n_odo) * self._n_odo
        if a == k:
            return spec.waypoint(self.stamp(k))
        b = a + self._n_odo
        alpha = (k - a) / self._n_odo
        return (1 - alpha) * spec.waypoint(self.stamp(a)) + alpha * spec.waypoint(self.stamp(b))

    def target_state(self, target_id: str, stamp: float) -> FloatArray:
        return self._target_truth[target_id][self._tick(stamp)].copy()

    # ------------------------------------------------------------------ measurements
    def prior(self, robot: str) -> PositionFix:
        """The start prior of ``robot``: its true start position plus prior noise."""
        rng = self._rng(2, list(self.robots).index(robot))
        s = self.config.prior_sigma
        x0 = self.robot_position(robot, 0.0) + rng.normal(scale=s, size=2)
        return PositionFix.create(0.0, x0, s**2 * np.eye(2))

    def stream(self, robot: str) -> list[Any]:
        """``robot``'s measurements (start prior excluded) in processing order."""
        return list(self._streams[robot])

    def detections(self, robot: str) -> list[TargetDetection]:
        return [m for m in self._streams[robot] if isinstance(m, TargetDetection)]

    def _simulate_robot(self, index: int, spec: RobotSpec) -> list[Any]:
        cfg = self.config
        rng = self._rng(3, index)
        events: list[tuple[int, int, Any]] = []  # (release tick, kind, measurement)
        eye = np.eye(2)
        for k in range(self._n_odo, self._n_end + 1, self._n_odo):
            t0, t1 = self.stamp(k - self._n_odo), self.stamp(k)
            truth_d = self.robot_position(spec.name, t1) - self.robot_position(spec.name, t0)
            var = cfg.odometry_sigma**2 * (t1 - t0)
            d = truth_d + rng.normal(scale=np.sqrt(var), size=2)
            events.append((k, 0, OdometryStep.create(t0, t1, d, var * eye)))
            x = self.robot_position(spec.name, t1)
            for lid, pos in self.landmarks.items():
                if np.linalg.norm(pos - x) <= cfg.landmark_range:
                    z = pos - x + rng.normal(scale=cfg.landmark_sigma, size=2)
                    obs = LandmarkObservation.create(t1, lid, z, cfg.landmark_sigma**2 * eye)
                    events.append((k, 1, obs))
            if k % self._n_gps == 0:
                z = x + rng.normal(scale=cfg.gps_sigma, size=2)
                events.append((k, 1, PositionFix.create(t1, z, cfg.gps_sigma**2 * eye)))
        last_odo = (self._n_end // self._n_odo) * self._n_odo
        for k in range(self._n_det, last_odo + 1, self._n_det):
            x = self.robot_position(spec.name, self.stamp(k))
            release = -(-k // self._n_odo) * self._n_odo
            for tid, states in self._target_truth.items():
                rel = x - states[k][[0, 2]]
                if np.linalg.norm(rel) > cfg.detection_range:
                    continue
                z = rel + rng.normal(scale=cfg.detection_sigma, size=2)
                det = TargetDetection.create(self.stamp(k), tid, z, cfg.detection_sigma**2 * eye)
                events.append((release, 2, det))
        events.sort(key=lambda e: (e[0], e[1], e[2].stamp))
        return [m for _, _, m in events]
