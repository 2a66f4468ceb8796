"""WGS-84 geodetic coordinates <-> ECEF <-> local ENU about a datum (pure numpy).

Conventions (NIMA TR8350.2, "Department of Defense World Geodetic System 1984",
section 3 for the ellipsoid constants, section 4 for the ECEF formulas):

- semi-major axis a = 6378137 m, flattening f = 1 / 298.257223563, e² = f (2 − f);
- geodetic → ECEF with the prime-vertical radius N(φ) = a / √(1 − e² sin² φ):
  X = (N + h) cos φ cos λ,  Y = (N + h) cos φ sin λ,  Z = (N (1 − e²) + h) sin φ;
- ECEF → geodetic by Bowring's iteration (converges to < 1e-9 m within 3 steps for
  |h| < 1e4 km; five steps are done unconditionally);
- local ENU (REP-103 world frame) about a datum (φ0, λ0, h0): the rotation whose
  rows are the east, north and up unit vectors at the datum, applied to the ECEF
  offset from the datum.

All functions accept scalars or equally shaped arrays; angles are in degrees.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
WGS84_B = WGS84_A * (1.0 - WGS84_F)

_BOWRING_STEPS = 5


class GeodesyError(ValueError):
    """Invalid geodetic input (non-finite values, latitude outside ±90°)."""


class DatumLike(Protocol):
    """Anything with a WGS-84 origin (e.g. ``sim_hw.interfaces.GeodeticDatum``)."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float


def _validate(lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike, alt_m: npt.ArrayLike) -> tuple[
    FloatArray, FloatArray, FloatArray
]:
    lat = np.asarray(lat_deg, dtype=np.float64)
    lon = np.asarray(lon_deg, dtype=np.float64)
    alt = np.asarray(alt_m, dtype=np.float64)
    for what, value in (("latitude", lat), ("longitude", lon), ("altitude", alt)):
        if not np.all(np.isfinite(value)):
            raise GeodesyError(f"{what} has non-finite values")
    if np.any(np.abs(lat) > 90.0):
        raise GeodesyError("latitude must lie in [-90, 90] degrees")
    return lat, lon, alt


def geodetic_to_ecef(
    lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike, alt_m: npt.ArrayLike
) -> FloatArray:
    """ECEF (X, Y, Z) in metres, stacked on the last axis (TR8350.2 eq. 4-14)."""
    lat, lon, alt = _validate(lat_deg, lon_deg, alt_m)
    phi = np.radians(lat)
    lam = np.radians(lon)
    sin_phi = np.sin(phi)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * sin_phi**2)
    x = (n + alt) * np.cos(phi) * np.cos(lam)
    y = (n + alt) * np.cos(phi) * np.sin(lam)
    z = (n * (1.0 - WGS84_E2) + alt) * sin_phi
    return np.stack([x, y, z], axis=-1)


def ecef_to_geodetic(ecef: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(latitude°, longitude°, height m) from ECEF points (..., 3) by Bowring's method."""
    xyz = np.asarray(ecef, dtype=np.float64)
    if xyz.shape[-1:] != (3,) or not np.all(np.isfinite(xyz)):
        raise GeodesyError(f"ECEF points must be finite with a last axis of 3, got {xyz.shape}")
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    lam = np.arctan2(y, x)
    p = np.hypot(x, y)
    ep2 = WGS84_E2 / (1.0 - WGS84_E2)
    # Parametric latitude start value, then Bowring's fixed-point refinement.
    beta = np.arctan2(z, p * (1.0 - WGS84_F))
    phi = beta
    for _ in range(_BOWRING_STEPS):
        phi = np.arctan2(
            z + ep2 * WGS84_B * np.sin(beta) ** 3,
            p - WGS84_E2 * WGS84_A * np.cos(beta) ** 3,
        )
        beta = np.arctan2((1.0 - WGS84_F) * np.sin(phi), np.cos(phi))
    sin_phi = np.sin(phi)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * sin_phi**2)
    cos_phi = np.cos(phi)
    # Height: stable form away from the poles, the z form near them.
    near_pole = np.abs(cos_phi) < 1e-9
    safe_cos = np.where(near_pole, 1.0, cos_phi)
    h = np.where(
        near_pole,
        np.abs(z) - WGS84_B,
        p / safe_cos - n,
    )
    return np.degrees(phi), np.degrees(lam), h


def ecef_to_enu_rotation(lat_deg: float, lon_deg: float) -> FloatArray:
    """3x3 rotation whose rows are the east, north, up unit vectors at (lat, lon)."""
    phi = np.radians(lat_deg)
    lam = np.radians(lon_deg)
    sp, cp, sl, cl = np.sin(phi), np.cos(phi), np.sin(lam), np.cos(lam)
    return np.array(
        [
            [-sl, cl, 0.0],
            [-sp * cl, -sp * sl, cp],
            [cp * cl, cp * sl, sp],
        ]
    )


@dataclass(frozen=True)
class LocalTangentPlane:
    """The ENU world frame of the stack, about a WGS-84 datum (REP-103 world)."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float

    def __post_init__(self) -> None:
        _validate(self.latitude_deg, self.longitude_deg, self.altitude_m)

    @classmethod
    def from_datum(cls, datum: DatumLike) -> LocalTangentPlane:
        """Build from any object with ``latitude_deg``, ``longitude_deg``, ``altitude_m``."""
        return cls(float(datum.latitude_deg), float(datum.longitude_deg), float(datum.altitude_m))

    @property
    def origin_ecef(self) -> FloatArray:
        return geodetic_to_ecef(self.latitude_deg, self.longitude_deg, self.altitude_m)

    @property
    def rotation(self) -> FloatArray:
        """ECEF → ENU rotation at the datum."""
        return ecef_to_enu_rotation(self.latitude_deg, self.longitude_deg)

    def to_enu(
        self, lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike, alt_m: npt.ArrayLike
    ) -> FloatArray:
        """ENU (east, north, up) metres of geodetic points, stacked on the last axis."""
        offset = geodetic_to_ecef(lat_deg, lon_deg, alt_m) - self.origin_ecef
        return np.asarray(offset @ self.rotation.T)

    def to_geodetic(self, enu: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(latitude°, longitude°, height m) of ENU points (..., 3)."""
        local = np.asarray(enu, dtype=np.float64)
        if local.shape[-1:] != (3,) or not np.all(np.isfinite(local)):
            raise GeodesyError(f"ENU points must be finite, last axis 3, got {local.shape}")
        return ecef_to_geodetic(local @ self.rotation + self.origin_ecef)

    def covariance_to_enu(self, ecef_covariance: npt.ArrayLike) -> FloatArray:
        """Rotate a 3x3 ECEF covariance into this ENU frame."""
        rot = self.rotation
        return np.asarray(rot @ np.asarray(ecef_covariance, dtype=np.float64) @ rot.T)
