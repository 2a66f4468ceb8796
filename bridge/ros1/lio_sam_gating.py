"""LIO-SAM's GPS-factor gating, replicated (ros-zenoh-integration.md §2.3).

LIO-SAM (TixiaoShan/LIO-SAM ``mapOptmization.cpp`` ``addGPSFactor()``) runs once per new
keyframe and adds at most one GPS factor. This module mirrors those rules so that the
adapter can predict whether a GPS sample (an own fix or a pose factor sent back as
``odometry/gps``) will be used, and so that the shadow graph adds the same factors.
Pure Python, no ROS.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from estimation.types import FloatArray

#: Keyframe-spread and GPS-spacing distance of ``addGPSFactor`` (metres, hard-coded there).
MIN_SPREAD_M = 5.0
#: Window around the scan time inside which a GPS sample is used (seconds, hard-coded).
STAMP_WINDOW_S = 0.2
#: Variance floor of the GPS noise model (m², ``max(noise, 1.0f)``).
GPS_VARIANCE_FLOOR = 1.0
#: Variance LIO-SAM gives z when ``useGpsElevation`` is false.
NO_ELEVATION_VARIANCE = 0.01


@dataclass(frozen=True)
class GateParams:
    """The ``lio_sam:`` parameters that drive the gate (``config/params.yaml`` defaults)."""

    gps_cov_threshold: float = 2.0  # gpsCovThreshold, m²
    pose_cov_threshold: float = 25.0  # poseCovThreshold, m²
    use_gps_elevation: bool = False  # useGpsElevation


@dataclass(frozen=True)
class GpsSample:
    """One ``odometry/gps`` message as LIO-SAM reads it: stamp, position, variances."""

    stamp: float
    position: FloatArray  # (3,) in LIO-SAM's map frame (our ENU world)
    variances: FloatArray  # (3,) pose.covariance[0], [7], [14]
    source: str = "gps"


@dataclass(frozen=True)
class GpsFactorSpec:
    """A GPS factor the gate admitted: position and the floored diagonal variances."""

    stamp: float
    position: FloatArray
    variances: FloatArray
    source: str


def sample_rejection(sample: GpsSample, params: GateParams) -> str | None:
    """Why a sample can never pass, independent of the graph state (rules 5 and 7), or None."""
    if max(sample.variances[0], sample.variances[1]) > params.gps_cov_threshold:
        return (
            f"GPS variance {max(sample.variances[:2]):.3g} m² exceeds gpsCovThreshold "
            f"{params.gps_cov_threshold} m² (rule 5)"
        )
    if abs(sample.position[0]) < 1e-6 and abs(sample.position[1]) < 1e-6:
        return "x and y both below 1e-6 m, read as uninitialised GPS (rule 7)"
    return None


@dataclass
class GpsGate:
    """LIO-SAM's GPS queue and ``lastGPSPoint``, evaluated at each new keyframe."""

    params: GateParams = field(default_factory=GateParams)
    queue: deque[GpsSample] = field(default_factory=deque)
    last_gps_point: FloatArray = field(default_factory=lambda: np.zeros(3))
    discarded: list[tuple[GpsSample, str]] = field(default_factory=list)

    def push(self, sample: GpsSample) -> None:
        """Queue a sample in stamp order (LIO-SAM's ``gpsHandler`` appends as received)."""
        self.queue.append(sample)

    def at_keyframe(
        self,
        scan_stamp: float,
        first_keyframe: FloatArray | None,
        last_keyframe: FloatArray | None,
        pose_variance_xy: tuple[float, float],
        current_z: float,
    ) -> GpsFactorSpec | None:
        """Run ``addGPSFactor`` for the keyframe at ``scan_stamp``; return the factor or None.

        ``first_keyframe``/``last_keyframe`` are the positions of the keyframes saved so far
        (the new one not yet included); ``pose_variance_xy`` is ``poseCovariance(3,3)`` and
        ``(4,4)`` from the previous update.
        """
        if not self.queue:  # rule 1
            return None
        if first_keyframe is None or last_keyframe is None:
            return None
        if float(np.linalg.norm(first_keyframe - last_keyframe)) < MIN_SPREAD_M:  # rule 2
            return None
        if max(pose_variance_xy) < self.params.pose_cov_threshold:  # rule 3
            return None
        while self.queue:
            sample = self.queue[0]
            if sample.stamp < scan_stamp - STAMP_WINDOW_S:  # rule 4: too old, dropped
                self.queue.popleft()
                self.discarded.append((sample, "older than scan - 0.2 s (rule 4)"))
                continue
            if sample.stamp > scan_stamp + STAMP_WINDOW_S:  # rule 4: for a later scan
                return None
            self.queue.popleft()
            reason = sample_rejection(sample, self.params)
            if reason is not None:
                self.discarded.append((sample, reason))
                continue
            position = np.array(sample.position, dtype=np.float64)
            variances = np.array(sample.variances, dtype=np.float64)
            if not self.params.use_gps_elevation:  # rule 6
                position[2] = current_z
                variances[2] = NO_ELEVATION_VARIANCE
            if float(np.linalg.norm(position - self.last_gps_point)) < MIN_SPREAD_M:  # rule 8
                self.discarded.append((sample, "within 5 m of the previous GPS factor (rule 8)"))
                continue
            self.last_gps_point = position
            return GpsFactorSpec(
                sample.stamp, position, np.maximum(variances, GPS_VARIANCE_FLOOR), sample.source
            )
        return None
