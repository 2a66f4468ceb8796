"""Motion compensation (deskewing) of a spinning-lidar sweep with per-point times.

A VLP-16 sweep lasts 0.1 s; each point is measured in the body frame at its own
firing time ``tau`` (``LidarScan.points["time"]``, relative to the scan stamp).
Deskewing re-expresses every point in the body frame at the scan stamp:

    x_0 = R(tau) x_tau + p(tau),

where ``R(tau)`` is the body rotation from the sweep start to ``tau``, integrated from
the IMU gyro samples (piecewise constant rate: exact Rodrigues rotation at each
sample, first order within a sample period),
and ``p(tau)`` the body translation, from the IMU-predicted body velocity held
constant over the sweep and rotated at the midpoint, ``p(tau) = R(tau/2) v tau``
(LIO-SAM's imageProjection does the same with IMU rotation and odometry
translation; ros-zenoh-integration.md section 2.1 notes deskewing needs ``time``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from estimation.slam.lidar_registration import downsample

FloatArray = npt.NDArray[np.float64]

#: Largest in-interval rotation (rad) applied to first order.
FIRST_ORDER_MAX_ANGLE = 5e-3


def rotate_by_rotvec(phi: FloatArray, x: FloatArray) -> FloatArray:
    """Rotate each row of ``x`` by the rotation vector in the same row of ``phi``
    (Rodrigues' formula, vectorised; ``phi`` may also be one (3,) vector)."""
    phi = np.broadcast_to(phi, x.shape)
    theta = np.linalg.norm(phi, axis=-1, keepdims=True)
    small = theta < 1e-9
    safe = np.where(small, 1.0, theta)
    k = phi / safe
    cos, sin = np.cos(theta), np.sin(theta)
    kx = np.cross(k, x)
    kdot = np.sum(k * x, axis=-1, keepdims=True)
    rotated = x * cos + kx * sin + k * kdot * (1.0 - cos)
    first_order = x + np.cross(phi, x)
    return np.where(small, first_order, rotated)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross product (cheaper than ``np.cross`` for (N, 3) arrays)."""
    out = np.empty_like(b)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def exp_so3(phi: FloatArray) -> FloatArray:
    """Rotation matrix of one rotation vector."""
    return rotate_by_rotvec(np.asarray(phi, dtype=float), np.eye(3)).T


@dataclass(frozen=True)
class SweepMotion:
    """Body motion over one sweep, relative to the body frame at its start.

    ``knot_times`` are relative times (the first is 0) where the angular rate
    changes; ``knot_rotations[k]`` is ``R(knot_times[k])``; ``rates[k]`` the body
    angular velocity on ``[knot_times[k], knot_times[k+1])``; ``velocity`` the
    body-frame linear velocity at the sweep start.
    """

    knot_times: FloatArray
    knot_rotations: FloatArray
    rates: FloatArray
    velocity: FloatArray

    @staticmethod
    def from_gyro(
        sweep_start: float,
        stamps: Sequence[float] | FloatArray,
        gyro: FloatArray,
        velocity_body: FloatArray,
    ) -> SweepMotion:
        """Build from gyro samples (each held until the next sample).

        Samples before ``sweep_start`` only set the initial rate (the last one
        before the start); with no samples at all the body does not rotate.
        """
        stamps = np.asarray(stamps, dtype=float)
        gyro = np.asarray(gyro, dtype=float).reshape(-1, 3)
        velocity = np.asarray(velocity_body, dtype=float).reshape(3)
        if stamps.size == 0:
            return SweepMotion(np.zeros(1), np.eye(3)[None], np.zeros((1, 3)), velocity)
        first = max(int(np.searchsorted(stamps, sweep_start, side="right")) - 1, 0)
        rel = np.maximum(stamps[first:] - sweep_start, 0.0)
        rates = gyro[first:]
        rel[0] = 0.0
        rotations = np.empty((rel.size, 3, 3))
        rotations[0] = np.eye(3)
        for k in range(1, rel.size):
            rotations[k] = rotations[k - 1] @ exp_so3(rates[k - 1] * (rel[k] - rel[k - 1]))
        return SweepMotion(rel, rotations, rates, velocity)

    def rotate(self, tau: FloatArray, x: FloatArray) -> FloatArray:
        """``R(tau_i) x_i`` for every row.

        Within a knot interval (one IMU period, a few ms) the rotation is applied to
        first order, ``x + phi x x``, while ``|phi| <= FIRST_ORDER_MAX_ANGLE`` (the
        neglected term is ``|phi|^2 / 2`` <= 1.25e-5 rad); larger angles are exact.
        """
        k = np.clip(np.searchsorted(self.knot_times, tau, side="right") - 1, 0, None)
        phi = self.rates[k] * (tau - self.knot_times[k])[:, None]
        local = x + _cross(phi, x)
        big = np.einsum("ni,ni->n", phi, phi) > FIRST_ORDER_MAX_ANGLE**2
        if np.any(big):  # long gaps between gyro samples: exact rotation
            local[big] = rotate_by_rotvec(phi[big], x[big])
        return np.einsum("nij,nj->ni", self.knot_rotations[k], local)

    def translation(self, tau: FloatArray) -> FloatArray:
        """``p(tau_i) = R(tau_i / 2) v tau_i`` for every entry of ``tau``."""
        v = np.broadcast_to(self.velocity, (tau.size, 3))
        return self.rotate(0.5 * tau, v) * tau[:, None]


def deskew(xyz: FloatArray, times: FloatArray, motion: SweepMotion) -> FloatArray:
    """Points ``xyz`` (N, 3) measured at relative ``times`` (N,), expressed in the
    body frame at the sweep start."""
    xyz = np.asarray(xyz, dtype=float)
    tau = np.asarray(times, dtype=float)
    if xyz.shape[0] == 0:
        return xyz.reshape(0, 3)
    return motion.rotate(tau, xyz) + motion.translation(tau)


class Sweep:
    """A scan's points (body frame, with relative times) and bias-corrected gyro,
    kept for keyframes so they can be deskewed again with a better velocity."""

    def __init__(self, stamp: float, pts: np.ndarray, st: np.ndarray, gyro: np.ndarray) -> None:
        self.stamp, self.pts, self.st, self.gyro = stamp, pts, st, gyro
        self.velocity = np.zeros(3)

    def cloud(self, velocity_body: np.ndarray, resolution: float) -> np.ndarray:
        self.velocity = np.asarray(velocity_body, dtype=float)
        motion = SweepMotion.from_gyro(self.stamp, self.st, self.gyro, self.velocity)
        return downsample(
            deskew(self.pts[:, :3], self.pts[:, 3], motion), resolution, num_threads=1
        )
