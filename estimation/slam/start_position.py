"""Where an engine's first pose is: the configured start, or the GPS fix (issue 5).

A robot restarted mid-run starts its engine with the launch config's ``initial_pose``
/ ``initial_position`` although it has moved. With a tight start prior the engine then
sits metres away from every GPS fix, and the Mahalanobis gate (χ²₂ 0.999 = 13.82)
rejects them all. So an engine with GPS decides its start position from the fix
nearest in time to its first pose among those that arrived when it starts (the
engines hold the start up to ``start_gps_wait`` / ``start_gps_wait_s`` for one):

- the configured position is kept when the fix agrees with it: squared Mahalanobis
  distance of z − p_cfg under P_cfg + R + (v_max Δt)² I at most the engine's GPS gate
  (Δt: fix stamp to first pose, v_max = :data:`MAX_SPEED`). On a fresh start this is
  the usual case, and the (surveyed) configured position is more precise than one fix;
  the fix is then used as an ordinary GPS factor;
- otherwise the configured position is stale: the first pose takes the fix's ENU
  position (estimation/geodesy.py, as every fix) with covariance R + (v_max Δt)² I,
  and the fix is not used again.

Yaw: GPS gives none. The wheel-GPS engine keeps the configured yaw unless it uses IMU
attitude (``use_imu_attitude``); the lidar-inertial engine takes the IMU orientation
when the IMU reports one (``use_imu_orientation``, its behaviour before this), else
the configured yaw. A robot restarted after turning, without an attitude source,
therefore starts with the configured, wrong yaw. Without any fix by then the
configured pose is the fallback, as before.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from estimation.types import FloatArray

#: Speed bound (m/s) for the motion between a fix and the first pose (Husky: ~1 m/s).
MAX_SPEED = 1.5


@dataclass(frozen=True)
class StartFix:
    """A usable GPS fix in the world frame: ENU ``xy`` and its 2x2 covariance ``R``."""

    stamp: float
    xy: FloatArray
    R: FloatArray

    def covariance_at(self, stamp: float) -> FloatArray:
        """R grown by the motion possible between the fix and ``stamp``."""
        return self.R + (MAX_SPEED * abs(stamp - self.stamp)) ** 2 * np.eye(2)


def nearest_fix(fixes: list[StartFix], stamp: float) -> StartFix | None:
    """The fix closest in time to ``stamp`` (``None`` if there is none)."""
    return min(fixes, key=lambda f: abs(f.stamp - stamp), default=None)


@dataclass(frozen=True)
class StartChoice:
    """The start position (world XY), its covariance, the fix it came from (``None``:
    the configured position) and a description for ``health()['start']``."""

    xy: FloatArray
    covariance: FloatArray
    fix: StartFix | None
    source: str


def choose_start(
    configured_xy: FloatArray, configured_variance: float, fixes: list[StartFix],
    stamp: float, gate: float,
) -> StartChoice:
    """The configured position unless the fix nearest to ``stamp`` rejects it."""
    xy = np.asarray(configured_xy, dtype=float)[:2]
    fix = nearest_fix(fixes, stamp)
    if fix is None or not configured_is_stale(xy, configured_variance, fix, stamp, gate):
        source = "configured" if fix is not None else "configured (no gps fix)"
        return StartChoice(xy, configured_variance * np.eye(2), None, source)
    off = float(np.linalg.norm(fix.xy - xy))
    return StartChoice(fix.xy, fix.covariance_at(stamp), fix,
                       f"gps (configured position {off:.1f} m off)")


def configured_is_stale(
    configured_xy: FloatArray, configured_variance: float, fix: StartFix, stamp: float,
    gate: float,
) -> bool:
    """Whether ``fix`` rejects the configured start position (module docstring)."""
    r = np.asarray(fix.xy, dtype=float) - np.asarray(configured_xy, dtype=float)[:2]
    S = fix.covariance_at(stamp) + configured_variance * np.eye(2)
    return float(r @ np.linalg.solve(S, r)) > gate


def start_pose_covariance(
    attitude: npt.ArrayLike, rotation_sigmas: Sequence[float], position_covariance: npt.ArrayLike,
    z_sigma: float,
) -> FloatArray:
    """6x6 Pose3 tangent covariance ([r, t], body frame) of a start pose with the given
    rotation sigmas and world XY covariance (z: ``z_sigma``): the world translation
    perturbation is R v, so Σ_v = Rᵀ Σ_world R."""
    R = np.asarray(attitude, dtype=float)
    world = np.zeros((3, 3))
    world[:2, :2], world[2, 2] = position_covariance, z_sigma**2
    cov = np.zeros((6, 6))
    cov[:3, :3] = np.diag(np.square(np.asarray(rotation_sigmas, dtype=float)))
    cov[3:, 3:] = R.T @ world @ R
    return 0.5 * (cov + cov.T)
