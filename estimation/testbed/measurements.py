"""Measurement values of the linear testbed (DESIGN.md §4: "a linear reference engine
for exact tests").

The testbed replaces the Husky's nonlinear sensors by linear ones over planar world
positions, so that every estimate has a closed form and the SLAM-tracking channel
filter can be checked for exactness (paper eq. 5):

- ``OdometryStep``: displacement x(stamp) − x(start_stamp) + v;
- ``LandmarkObservation``: landmark position minus robot position + v;
- ``PositionFix``: a GPS-like fix x(stamp) + v (also used as a start prior).

Stamps are seconds; every value is validated on construction (``create``) so that a
malformed one never reaches an engine.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from estimation.gaussian import FloatArray


class MeasurementError(ValueError):
    """A testbed measurement with wrong shapes, non-finite values or a bad covariance."""


def _vector(values: Any, what: str) -> FloatArray:
    v = np.array(values, dtype=np.float64)
    if v.shape != (2,):
        raise MeasurementError(f"{what} must have shape (2,), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise MeasurementError(f"{what} has non-finite entries")
    v.setflags(write=False)
    return v


def _covariance(values: Any, what: str) -> FloatArray:
    c = np.array(values, dtype=np.float64)
    if c.shape != (2, 2):
        raise MeasurementError(f"{what} must have shape (2, 2), got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise MeasurementError(f"{what} has non-finite entries")
    if not np.allclose(c, c.T, atol=1e-12) or np.linalg.eigvalsh(c).min() <= 0.0:
        raise MeasurementError(f"{what} must be symmetric positive definite")
    c.setflags(write=False)
    return c


def _stamp(value: float, what: str) -> float:
    s = float(value)
    if not np.isfinite(s):
        raise MeasurementError(f"{what} must be finite, got {value!r}")
    return s


@dataclass(frozen=True, slots=True, eq=False)
class OdometryStep:
    """Displacement of the robot from ``start_stamp`` to ``stamp`` with covariance R."""

    start_stamp: float
    stamp: float
    displacement: FloatArray
    covariance: FloatArray

    @staticmethod
    def create(
        start_stamp: float, stamp: float, displacement: Any, covariance: Any
    ) -> OdometryStep:
        start = _stamp(start_stamp, "start_stamp")
        end = _stamp(stamp, "stamp")
        if end <= start:
            raise MeasurementError(f"odometry step must move forward in time ({start} -> {end})")
        return OdometryStep(
            start, end, _vector(displacement, "displacement"), _covariance(covariance, "covariance")
        )


@dataclass(frozen=True, slots=True, eq=False)
class LandmarkObservation:
    """Landmark position minus robot position at ``stamp``, world-aligned, covariance R."""

    stamp: float
    landmark_id: str
    relative_position: FloatArray
    covariance: FloatArray

    @staticmethod
    def create(
        stamp: float, landmark_id: str, relative_position: Any, covariance: Any
    ) -> LandmarkObservation:
        if not landmark_id:
            raise MeasurementError("landmark_id must be non-empty")
        return LandmarkObservation(
            _stamp(stamp, "stamp"),
            landmark_id,
            _vector(relative_position, "relative_position"),
            _covariance(covariance, "covariance"),
        )


@dataclass(frozen=True, slots=True, eq=False)
class PositionFix:
    """A direct planar position fix (GPS-like) at ``stamp`` with covariance R."""

    stamp: float
    position: FloatArray
    covariance: FloatArray

    @staticmethod
    def create(stamp: float, position: Any, covariance: Any) -> PositionFix:
        return PositionFix(
            _stamp(stamp, "stamp"),
            _vector(position, "position"),
            _covariance(covariance, "covariance"),
        )
