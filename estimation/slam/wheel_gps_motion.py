"""Planar dead reckoning from wheel odometry and gyro yaw rate, with its noise model.

Each ``WheelOdometry`` sample closes one *step* (from the previous sample). A step is
an exact arc ξ = (ds, 0, dθ) in GTSAM's Pose2 tangent (body frame at the step start):

- ds is the mean of the left/right wheel travel increments (cumulative travel, so
  dropped CAN frames lose no distance);
- dθ is the integrated gyro z rate when the IMU covers the step without a gap longer
  than ``imu_gap_s``, otherwise the wheel yaw rate (trapezoid of ``omega``).

Step covariance (diagonal, body frame; variances grow with distance/time, as in the
classic odometry model; constants are :class:`WheelNoise`):

    σ_ds² = k_ds² |ds| + q_ds dt,    σ_lat² = k_lat² |ds| + q_lat dt,
    σ_θ² = σ_g² dt (gyro)   or   k_θ² |dθ| + k_θs² |ds| + q_θ dt (wheels only).

:meth:`PlanarMotionLog.relative` integrates steps (pro rata for partial steps) from
t0 to t1 and propagates covariance with the Pose2 composition Jacobian
Σ ← Ad(δ⁻¹) Σ Ad(δ⁻¹)ᵀ + Σ_δ, which is what :class:`~estimation.slam.gtsam_support.
PoseChain` needs to create or split motion factors. The gyro bias is not estimated:
the gyro error is modelled as white (the driver or autopilot removes the bias).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import gtsam
import numpy as np
import numpy.typing as npt

from estimation.types import WheelOdometry

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class WheelNoise:
    """Noise constants of the wheel/gyro step model (see the module docstring)."""

    k_ds: float = 0.02  # √m per √m travelled: 2 cm after 1 m
    k_lat: float = 0.02
    q_ds: float = 1e-6  # m²/s floor (keeps a standing robot's factor well posed)
    q_lat: float = 1e-6
    gyro_density: float = 0.005  # rad/s/√Hz
    k_theta: float = 0.1  # wheel-only heading: √rad per √rad turned
    k_theta_s: float = 0.02  # wheel-only heading: √rad per √m travelled
    q_theta: float = 1e-7  # rad²/s floor


@dataclass(frozen=True)
class Step:
    t0: float
    t1: float
    xi: FloatArray
    variances: FloatArray
    gyro: bool


class GyroBuffer:
    """Recent gyro z rates; each sample's rate holds over the interval ending at it."""

    def __init__(self, horizon_s: float = 5.0) -> None:
        self._t: list[float] = []
        self._w: list[float] = []
        self._horizon = horizon_s

    def add(self, stamp: float, rate_z: float) -> None:
        self._t.append(stamp)
        self._w.append(rate_z)
        if self._t[-1] - self._t[0] > 2 * self._horizon:
            cut = bisect.bisect_left(self._t, stamp - self._horizon)
            del self._t[:cut]
            del self._w[:cut]

    def integrate(self, t0: float, t1: float, max_gap: float) -> float | None:
        """∫ω dt over [t0, t1], or ``None`` if a gap longer than ``max_gap`` hides it."""
        i = bisect.bisect_left(self._t, t0)
        if i >= len(self._t) or (i == 0 and self._t[0] - t0 > max_gap):
            return None
        total = 0.0
        start = t0
        while i < len(self._t) and start < t1:
            end = min(self._t[i], t1)
            if end - start > max_gap:
                return None
            total += self._w[i] * (end - start)
            start = end
            i += 1
        if t1 - start > max_gap:
            return None
        if start < t1:  # hold the newest rate over the short tail
            total += self._w[-1] * (t1 - start)
        return total


class PlanarMotionLog:
    """Dead-reckoned steps between wheel odometry samples (a ``RelativeMotion``).

    ``covariance_scale`` multiplies every covariance :meth:`relative` returns (the
    engine's ``noise_inflation``).
    """

    def __init__(
        self, noise: WheelNoise, imu_gap_s: float = 0.05, covariance_scale: float = 1.0
    ) -> None:
        self.noise = noise
        self.imu_gap_s = imu_gap_s
        self.covariance_scale = covariance_scale
        self.gyro = GyroBuffer()
        self._steps: list[Step] = []
        self._ends: list[float] = []
        self._last: WheelOdometry | None = None
        self.gyro_steps = 0
        self.wheel_only_steps = 0

    @property
    def start(self) -> float | None:
        return self._last.stamp if not self._steps and self._last else (
            self._steps[0].t0 if self._steps else None
        )

    @property
    def end(self) -> float | None:
        return self._last.stamp if self._last else None

    def last_step_used_gyro(self) -> bool:
        return bool(self._steps) and self._steps[-1].gyro

    def add_odometry(self, odo: WheelOdometry) -> Step | None:
        """Close a step at ``odo`` (the first sample only starts the log)."""
        prev = self._last
        self._last = odo
        if prev is None:
            return None
        dt = odo.stamp - prev.stamp
        ds = 0.5 * ((odo.left_travel_m - prev.left_travel_m)
                    + (odo.right_travel_m - prev.right_travel_m))
        n = self.noise
        dtheta = self.gyro.integrate(prev.stamp, odo.stamp, self.imu_gap_s)
        gyro = dtheta is not None
        if dtheta is not None:
            var_theta = n.gyro_density**2 * dt + n.q_theta * dt
            self.gyro_steps += 1
        else:
            dtheta = 0.5 * (prev.omega + odo.omega) * dt
            var_theta = n.k_theta**2 * abs(dtheta) + n.k_theta_s**2 * abs(ds) + n.q_theta * dt
            self.wheel_only_steps += 1
        variances = np.array([
            n.k_ds**2 * abs(ds) + n.q_ds * dt,
            n.k_lat**2 * abs(ds) + n.q_lat * dt,
            var_theta,
        ])
        step = Step(prev.stamp, odo.stamp, np.array([ds, 0.0, dtheta]), variances, gyro)
        self._steps.append(step)
        self._ends.append(odo.stamp)
        return step

    def drop_before(self, stamp: float) -> None:
        """Forget the steps that end before ``stamp`` (the engine's sliding window)."""
        k = bisect.bisect_left(self._ends, stamp)
        del self._steps[:k], self._ends[:k]

    def covers(self, stamp: float) -> bool:
        return bool(self._steps) and self._steps[0].t0 <= stamp <= self._ends[-1]

    def relative(self, t0: float, t1: float) -> tuple[gtsam.Pose2, FloatArray]:
        """Motion from t0 to t1 in the t0 body frame and its tangent covariance
        (times ``covariance_scale``)."""
        if not (self.covers(t0) and self.covers(t1)) or t1 < t0:
            raise ValueError(f"motion not known over [{t0}, {t1}]")
        pose = gtsam.Pose2()
        cov = np.zeros((3, 3))
        i = bisect.bisect_left(self._ends, t0)
        while i < len(self._steps) and self._steps[i].t0 < t1:
            step = self._steps[i]
            length = step.t1 - step.t0
            overlap = min(step.t1, t1) - max(step.t0, t0)
            if overlap > 0 and length > 0:
                frac = overlap / length
                piece = gtsam.Pose2.Expmap(frac * step.xi)
                ad = piece.inverse().AdjointMap()
                cov = ad @ cov @ ad.T + np.diag(frac * step.variances)
                pose = pose.compose(piece)
            i += 1
        if not np.any(np.diag(cov) > 0):
            cov = np.diag([self.noise.q_ds, self.noise.q_lat, self.noise.q_theta]) * 1e-3
        return pose, 0.5 * self.covariance_scale * (cov + cov.T)
