"""IMU (and wheel) motion between consecutive pose nodes, and the node chain itself.

The lidar-inertial engine keeps its states ``X(i)`` (Pose3), ``V(i)`` (velocity) in
a chain sorted by stamp; consecutive nodes are joined by one *edge*: an
``ImuFactor`` built from the raw samples between the two stamps (plus, optionally,
a wheel-odometry ``BetweenFactorPose3``). Bias nodes ``B(j)`` exist at keyframes
only; an edge uses the bias of its start node. Because every edge can be rebuilt
from the buffered samples, a node can be inserted at any stamp by *splitting* an
edge: its factors are removed from iSAM2 and two half edges are added, so no
sample is ever counted twice and nothing snaps to a keyframe.

IMU model (ros-zenoh-integration.md section 2.2 parameters; GTSAM
``PreintegrationParams.MakeSharedU``: ENU, z up, specific force +g on z at rest).
Each sample is held until the next one. If two samples are further apart than
``gap_s``, or the edge runs past the newest sample, the edge is *degraded*: the gap
is filled with a constant-velocity prediction (gyro held, specific force equal to
gravity in the start attitude) and the whole edge uses noise densities inflated by
``gap_inflation``.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
import numpy.typing as npt

from estimation.types import ImuSample, WheelOdometry

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ImuConfig:
    """Continuous-time IMU noise (densities) and gap handling."""

    gravity: float = 9.81
    accel_noise_density: float = 2e-3  # m/s^2/sqrt(Hz)
    gyro_noise_density: float = 2e-4  # rad/s/sqrt(Hz)
    accel_bias_rw: float = 1e-3  # m/s^3/sqrt(Hz)
    gyro_bias_rw: float = 1e-4  # rad/s^2/sqrt(Hz)
    integration_sigma: float = 1e-4
    gap_s: float = 0.05
    gap_inflation: float = 30.0

    def params(self, inflation: float = 1.0, scale: float = 1.0) -> gtsam.PreintegrationParams:
        """Preintegration parameters: densities times ``inflation`` (gap edges), and
        every covariance (accelerometer, gyroscope, integration) times ``scale`` (the
        engine's ``noise_inflation``). The preintegrated covariance is linear in these
        three, so an ``ImuFactor`` built with ``scale`` k has exactly k times the
        covariance of one built with 1."""
        p = gtsam.PreintegrationParams.MakeSharedU(self.gravity)
        acc, gyro = inflation * self.accel_noise_density, inflation * self.gyro_noise_density
        p.setAccelerometerCovariance(np.eye(3) * scale * acc**2)
        p.setGyroscopeCovariance(np.eye(3) * scale * gyro**2)
        p.setIntegrationCovariance(np.eye(3) * scale * self.integration_sigma**2)
        return p


def drop_before(stamps: list[float], stamp: float, *columns: list[Any]) -> None:
    """Drop the samples before ``stamp`` from ``stamps`` and its parallel ``columns``,
    all but the last one before it (an interval from ``stamp`` on still has its start)."""
    k = max(bisect.bisect_left(stamps, stamp) - 1, 0)
    for column in (stamps, *columns):
        del column[:k]


class ImuBuffer:
    """All IMU samples in stamp order (out-of-order or non-finite ones are refused).

    ``noise_scale`` multiplies the covariance of every preintegrated edge (``ImuConfig.
    params``'s ``scale``).
    """

    def __init__(self, config: ImuConfig, noise_scale: float = 1.0) -> None:
        self.config = config
        self._params = config.params(scale=noise_scale)
        self._gap_params = config.params(config.gap_inflation, noise_scale)
        self.stamps: list[float] = []
        self._gyro: list[FloatArray] = []
        self._accel: list[FloatArray] = []

    def __len__(self) -> int:
        return len(self.stamps)

    @property
    def last_stamp(self) -> float:
        return self.stamps[-1] if self.stamps else float("-inf")

    def add(self, sample: ImuSample) -> bool:
        w = np.asarray(sample.angular_velocity, dtype=float).reshape(-1)
        f = np.asarray(sample.linear_acceleration, dtype=float).reshape(-1)
        ok = (
            w.shape == (3,)
            and f.shape == (3,)
            and np.all(np.isfinite(w))
            and np.all(np.isfinite(f))
        )
        if not ok or not np.isfinite(sample.stamp) or sample.stamp <= self.last_stamp:
            return False
        self.stamps.append(float(sample.stamp))
        self._gyro.append(w)
        self._accel.append(f)
        return True

    def drop_before(self, stamp: float) -> None:
        """Forget the samples no interval from ``stamp`` on needs (a sliding window)."""
        drop_before(self.stamps, stamp, self._gyro, self._accel)

    def mean_specific_force(self, t0: float, t1: float) -> FloatArray:
        """Mean accelerometer sample over [t0, t1] (the newest one if none falls there)."""
        i0 = bisect.bisect_left(self.stamps, t0)
        i1 = bisect.bisect_right(self.stamps, t1)
        chosen = self._accel[i0:i1] or self._accel[-1:]
        return np.mean(np.asarray(chosen), axis=0)

    def gyro_between(self, t0: float, t1: float) -> tuple[FloatArray, FloatArray]:
        """Stamps and gyro of the samples covering [t0, t1] (incl. the one before t0)."""
        i0 = max(bisect.bisect_right(self.stamps, t0) - 1, 0)
        i1 = bisect.bisect_right(self.stamps, t1)
        return np.asarray(self.stamps[i0:i1]), np.asarray(self._gyro[i0:i1]).reshape(-1, 3)

    def preintegrate(
        self, t0: float, t1: float, bias: gtsam.imuBias.ConstantBias, R_start: gtsam.Rot3
    ) -> tuple[gtsam.PreintegratedImuMeasurements, bool]:
        """Preintegrated measurements over [t0, t1] and whether the edge is degraded."""
        i0 = max(bisect.bisect_right(self.stamps, t0) - 1, 0)
        i1 = bisect.bisect_left(self.stamps, t1)
        gap = self.config.gap_s
        g_body = R_start.unrotate(gtsam.Point3(0.0, 0.0, self.config.gravity))
        pieces: list[tuple[FloatArray, FloatArray, float]] = []
        degraded = False
        held = np.zeros(3)
        cursor = t0
        for i in range(i0, i1):
            s = self.stamps[i]
            end = min(self.stamps[i + 1] if i + 1 < len(self.stamps) else t1, t1)
            start = max(s, t0)
            if end <= start:
                continue
            if start > cursor:  # the first sample comes after t0
                degraded = degraded or start - cursor > gap
                pieces.append((self._gyro[i], g_body, start - cursor))
            if end - s > gap:
                degraded = True
                pieces.append((self._gyro[i], g_body, end - start))
            else:
                pieces.append((self._gyro[i], self._accel[i], end - start))
            held = self._gyro[i]
            cursor = end
        if cursor < t1:
            degraded = degraded or t1 - cursor > gap
            pieces.append((held, g_body, t1 - cursor))
        pim = gtsam.PreintegratedImuMeasurements(
            self._gap_params if degraded else self._params, bias
        )
        for w, f, dt in pieces:
            if dt > 0.0:
                pim.integrateMeasurement(f, w, dt)
        return pim, degraded


@dataclass(frozen=True)
class WheelConfig:
    """Wheel odometry noise: sigma = floor + gain * |motion| (per edge)."""

    xy_floor: float = 0.01
    xy_per_m: float = 0.05
    yaw_floor: float = 0.005
    yaw_per_rad: float = 0.05
    yaw_per_m: float = 0.02
    out_of_plane_sigma: float = 0.05


class WheelBuffer:
    """Wheel (v, omega) samples in stamp order, integrated along arcs between stamps."""

    def __init__(self, config: WheelConfig) -> None:
        self.config = config
        self.stamps: list[float] = []
        self._rates: list[tuple[float, float]] = []

    def add(self, odom: WheelOdometry) -> bool:
        vals = (odom.stamp, odom.v, odom.omega)
        if not all(np.isfinite(vals)) or (self.stamps and odom.stamp <= self.stamps[-1]):
            return False
        self.stamps.append(float(odom.stamp))
        self._rates.append((float(odom.v), float(odom.omega)))
        return True

    def drop_before(self, stamp: float) -> None:
        """Forget the samples no interval from ``stamp`` on needs (a sliding window)."""
        drop_before(self.stamps, stamp, self._rates)

    def covers(self, t0: float, t1: float, max_gap: float = 0.2) -> bool:
        if not self.stamps or self.stamps[0] > t0 or self.stamps[-1] < t1 - max_gap:
            return False
        i0 = max(bisect.bisect_right(self.stamps, t0) - 1, 0)
        i1 = bisect.bisect_right(self.stamps, t1)
        s = [*self.stamps[i0:i1], t1]
        return bool(np.max(np.diff(s)) <= max_gap) if len(s) > 1 else True

    def between(self, t0: float, t1: float) -> tuple[gtsam.Pose3, FloatArray]:
        """Relative planar motion over [t0, t1] and its 6x6 Pose3-tangent covariance."""
        x = y = th = dist = 0.0
        i0 = max(bisect.bisect_right(self.stamps, t0) - 1, 0)
        for i in range(i0, len(self.stamps)):
            start = max(self.stamps[i], t0)
            end = min(self.stamps[i + 1] if i + 1 < len(self.stamps) else t1, t1)
            if end <= start:
                continue
            v, w = self._rates[i]
            dt = end - start
            mid = th + 0.5 * w * dt
            x += v * dt * np.cos(mid)
            y += v * dt * np.sin(mid)
            th += w * dt
            dist += abs(v) * dt
        c = self.config
        s_xy = c.xy_floor + c.xy_per_m * dist
        s_yaw = c.yaw_floor + c.yaw_per_rad * abs(th) + c.yaw_per_m * dist
        o = c.out_of_plane_sigma
        cov = np.diag(np.array([o, o, s_yaw, s_xy, s_xy, o]) ** 2)
        return gtsam.Pose3(gtsam.Rot3.Yaw(th), gtsam.Point3(x, y, 0.0)), cov


@dataclass
class Node:
    """One pose node: ``X(index)``/``V(index)`` at ``stamp``; the edge starting here
    uses bias ``B(bias_index)``."""

    index: int
    stamp: float
    bias_index: int
    keyframe: bool


class NodeChain:
    """Pose nodes sorted by stamp, with the edge that leaves each one."""

    def __init__(self) -> None:
        self.nodes: list[Node] = []
        self._stamps: list[float] = []
        self.by_index: dict[int, Node] = {}

    def __len__(self) -> int:
        return len(self.nodes)

    @property
    def last(self) -> Node:
        return self.nodes[-1]

    def find(self, stamp: float, tol: float = 1e-9) -> Node | None:
        i = bisect.bisect_left(self._stamps, stamp - tol)
        if i < len(self.nodes) and abs(self._stamps[i] - stamp) <= tol:
            return self.nodes[i]
        return None

    def since(self, stamp: float, tol: float = 1e-9) -> list[Node]:
        """The nodes at or after ``stamp``, oldest first."""
        return self.nodes[bisect.bisect_left(self._stamps, stamp - tol) :]

    def bracket(self, stamp: float) -> tuple[Node | None, Node | None]:
        """The nodes just before and just after ``stamp`` (either may be ``None``)."""
        i = bisect.bisect_left(self._stamps, stamp)
        before = self.nodes[i - 1] if i > 0 else None
        after = self.nodes[i] if i < len(self.nodes) else None
        return before, after

    def drop_before(self, stamp: float) -> list[Node]:
        """Remove and return the nodes before ``stamp``, oldest first (never the newest)."""
        k = min(bisect.bisect_left(self._stamps, stamp), len(self.nodes) - 1)
        old = self.nodes[:k]
        del self.nodes[:k], self._stamps[:k]
        for node in old:
            del self.by_index[node.index]
        return old

    def insert(self, node: Node) -> None:
        i = bisect.bisect_left(self._stamps, node.stamp)
        self.nodes.insert(i, node)
        self._stamps.insert(i, node.stamp)
        self.by_index[node.index] = node
