"""``SlamEngine`` adapter for an external LIO-SAM over ROS 1 (ros-zenoh-integration.md §2).

Data flow (LIO-SAM ``config/params.yaml`` topics, via ``lio_sam_link.Ros1LioSamLink``):

- ``LidarScan`` -> ``points_raw``: PointCloud2, velodyne XYZIRT, point_step 22,
  ``is_dense`` true (non-finite points dropped and counted; hardware-protocols.md §8);
- ``ImuSample`` -> ``imu_correct``: sensor_msgs/Imu with orientation (9-axis); samples
  without orientation are counted and not used;
- ``GpsFix`` -> ``odometry/gps``: nav_msgs/Odometry, ENU about ``datum``;
- consumed: ``LioSamOdometry`` (``lio_sam/mapping/odometry``, poses) and ``LioSamPath``
  (``lio_sam/mapping/path``, keyframes), ``bridge.ros1.lio_sam_outputs``.

LIO-SAM's outputs are *measurements* of this engine: ``ingest`` applies them, like any
input, on the caller's thread and in the caller's order. In a robot run they come from
the node's queue (recorded raw, injected as device ``lio_sam``), so the engine's state is
a pure function of the journalled inputs and ``field replay`` reproduces it exactly. The
engine holds no ROS: ``link`` publishes the inputs; with ``link=None`` (replay) nothing is
sent and everything else, counters and the shadow graph included, runs the same.

``pose_marginal`` is **approximate**: LIO-SAM publishes no covariance (§1), so it is served
from ``LioSamShadowGraph`` (LIO-SAM's constant noise model, §2.4) and every returned
``PoseFactor.metadata`` says so. ``add_pose_factor`` sends the information back as
``odometry/gps`` samples, the only input LIO-SAM accepts; see its docstring for what passes.

Frames: LIO-SAM's map/odometry frame is taken to be the stack's ENU world. That holds once
GPS factors have anchored it (before the first one its x/y variance is ~1e8 m², which the
marginal reports) and requires ``useImuHeadingInitialization: true``.
"""

from __future__ import annotations

import bisect
import math
import threading
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from bridge.ros1.lio_sam_gating import STAMP_WINDOW_S, GateParams, GpsSample, sample_rejection
from bridge.ros1.lio_sam_marginal import interpolated_factor
from bridge.ros1.lio_sam_outputs import LioSamOdometry, LioSamPath
from bridge.ros1.lio_sam_shadow import LioSamShadowGraph, pose3
from bridge.ros1.ros1_wire import ros1_seconds, ros1_time
from estimation.geodesy import LocalTangentPlane
from estimation.slam.base import SlamEngine, SlamError
from estimation.types import FloatArray, GpsFix, ImuSample, LidarScan, PoseEstimate, PoseFactor

#: Variance of the GPS sample components LIO-SAM does not read (z when elevation is off).
UNKNOWN_VARIANCE = 1e6


class PoseFactorRejectedError(SlamError):
    """No stamp of a pose factor can pass LIO-SAM's GPS gate; ``reasons`` maps stamp -> why."""

    def __init__(self, reasons: dict[float, str]) -> None:
        self.reasons = reasons
        text = "; ".join(f"t={s:.3f}: {r}" for s, r in reasons.items())
        super().__init__(f"LIO-SAM would not use this pose factor: {text}")


class LioSamLink(Protocol):
    """Where the engine's inputs go (``lio_sam_link.Ros1LioSamLink`` on ROS 1)."""

    def connected(self) -> bool: ...

    def send_cloud(self, stamp: float, points: np.ndarray) -> None: ...

    def send_imu(self, sample: ImuSample) -> None: ...

    def send_gps(self, stamp: float, position: FloatArray, covariance: FloatArray) -> None: ...

    def close(self) -> None: ...


def finite_points(points: np.ndarray) -> np.ndarray:
    """The points of a scan whose x, y, z, intensity and time are all finite (contiguous)."""
    finite = np.isfinite(points["x"]) & np.isfinite(points["y"]) & np.isfinite(points["z"])
    finite &= np.isfinite(points["intensity"]) & np.isfinite(points["time"])
    return np.ascontiguousarray(points[finite])


class LioSamEngine(SlamEngine):
    """LIO-SAM as a ``SlamEngine``: inputs to ``link``, LIO-SAM's outputs via ``ingest``."""

    name = "lio_sam"

    def __init__(
        self,
        datum: LocalTangentPlane,
        link: LioSamLink | None = None,
        gate: GateParams | None = None,
        max_extrapolation_s: float = 1.0,
    ) -> None:
        self.datum = datum
        self.link = link
        self.gate = gate or GateParams()
        self.max_extrapolation_s = max_extrapolation_s
        self.shadow = LioSamShadowGraph(self.gate)
        self._lock = threading.RLock()
        self._poses: list[PoseEstimate] = []
        self._pose_stamps: list[float] = []
        self._keyframes: list[PoseEstimate] = []
        self._horizon = -math.inf
        self.counters: dict[str, int] = dict.fromkeys(
            (
                "scans_sent", "points_dropped_nonfinite", "imu_sent", "imu_rejected_no_orientation",
                "gps_sent", "gps_rejected", "pose_factors", "pose_factor_samples_sent",
                "pose_factor_samples_rejected", "odometry_received", "odometry_out_of_order",
                "paths_received", "paths_shorter",
            ),
            0,
        )  # fmt: skip
        self.last_rejection = ""

    def connected(self) -> bool:
        """True when a link is there and LIO-SAM subscribes to its inputs."""
        return self.link is not None and self.link.connected()

    # -- measurements: the stack's inputs, and LIO-SAM's outputs ------------------------
    def ingest(self, measurement: Any) -> bool:
        with self._lock:
            if isinstance(measurement, LioSamOdometry):
                return self._odometry(measurement)
            if isinstance(measurement, LioSamPath):
                return self._path(measurement)
            if isinstance(measurement, LidarScan):
                kept = finite_points(measurement.points)
                if self.link is not None:
                    self.link.send_cloud(measurement.stamp, kept)
                self.counters["scans_sent"] += 1
                self.counters["points_dropped_nonfinite"] += int(
                    measurement.points.size - kept.size
                )
                return True
            if isinstance(measurement, ImuSample):
                if measurement.orientation_xyzw is None:
                    self.counters["imu_rejected_no_orientation"] += 1
                    return False
                if self.link is not None:
                    self.link.send_imu(measurement)
                self.counters["imu_sent"] += 1
                return True
            if isinstance(measurement, GpsFix):
                return self._send_gps_fix(measurement)
            return False

    def _send_gps_fix(self, fix: GpsFix) -> bool:
        enu = self.datum.to_enu(fix.latitude_deg, fix.longitude_deg, fix.altitude_m)
        cov = np.asarray(fix.position_covariance, dtype=np.float64)
        if not (np.all(np.isfinite(enu)) and np.all(np.isfinite(cov))):
            self.counters["gps_rejected"] += 1
            return False
        self._send_sample(GpsSample(fix.stamp, enu, np.diag(cov).copy(), "gps"), cov)
        self.counters["gps_sent"] += 1
        return True

    def _send_sample(self, sample: GpsSample, covariance: np.ndarray) -> None:
        """Send on ``odometry/gps`` and queue in the shadow gate with the stamp as LIO-SAM
        reads it (``ros1_time`` on the wire, ``toSec`` there), so the ±0.2 s edges agree."""
        if self.link is not None:
            self.link.send_gps(sample.stamp, sample.position, covariance)
        wire = ros1_seconds(*ros1_time(sample.stamp))
        self.shadow.push_gps(GpsSample(wire, sample.position, sample.variances, sample.source))

    def _odometry(self, odom: LioSamOdometry) -> bool:
        if self._pose_stamps and odom.stamp <= self._pose_stamps[-1]:
            self.counters["odometry_out_of_order"] += 1
            return False
        self._poses.append(PoseEstimate(odom.stamp, odom.position, odom.orientation_xyzw))
        self._pose_stamps.append(odom.stamp)
        self.counters["odometry_received"] += 1
        self._update_horizon()
        return True

    def _path(self, path: LioSamPath) -> bool:
        """New keyframes grow the shadow graph; the path's (corrected) poses are kept."""
        self.counters["paths_received"] += 1
        known = len(self.shadow.keyframes)
        count = len(path.keyframe_stamps)
        if count < known:  # LIO-SAM's path only grows; a shorter one is not used
            self.counters["paths_shorter"] += 1
            return False
        for i in range(known, count):
            stamp = float(path.keyframe_stamps[i])
            self.shadow.add_keyframe(stamp, pose3(path.positions[i], path.orientations_xyzw[i]))
        self._keyframes = [
            PoseEstimate(float(s), p, q)
            for s, p, q in zip(
                path.keyframe_stamps, path.positions, path.orientations_xyzw, strict=True
            )
        ]
        self._update_horizon()
        return True

    def _update_horizon(self) -> None:
        if self._keyframes and self._pose_stamps:
            reach = self._keyframes[-1].stamp + self.max_extrapolation_s
            self._horizon = max(self._horizon, min(reach, self._pose_stamps[-1]))

    # -- estimates ----------------------------------------------------------------------
    def horizon(self) -> float:
        """Newest stamp ``pose_marginal([s])`` answers from what LIO-SAM has mapped: the
        newest ``mapping/odometry`` stamp, but at most ``max_extrapolation_s`` after the
        last keyframe (``lio_sam_marginal`` refuses later stamps); -inf before the first
        keyframe and odometry. Not the extrapolation limit alone: that runs ahead of the
        data (up to ``max_extrapolation_s`` into the future), and a caller that trusts it
        would move tracking past detections still to come. Never decreases."""
        return self._horizon

    def pose(self, stamp: float) -> PoseEstimate:
        """LIO-SAM's mapped pose at ``stamp``: position interpolated between the bracketing
        ``mapping/odometry`` messages, orientation of the nearer one."""
        with self._lock:
            poses, stamps = self._poses, self._pose_stamps
            if not poses or stamp < stamps[0] - 1e-6:
                raise SlamError(f"LIO-SAM has no pose at t={stamp:.3f} yet")
            if stamp > stamps[-1] + 1e-6:
                raise SlamError(
                    f"LIO-SAM has mapped up to t={stamps[-1]:.3f}, not t={stamp:.3f} yet"
                )
            j = min(max(bisect.bisect_left(stamps, stamp), 1), len(poses) - 1)
            i = max(j - 1, 0)
            span = stamps[j] - stamps[i]
            a = 0.0 if span <= 0 else float(np.clip((stamp - stamps[i]) / span, 0.0, 1.0))
            position = (1 - a) * poses[i].position + a * poses[j].position
            nearer = poses[j] if a >= 0.5 else poses[i]
            return PoseEstimate(float(stamp), position, nearer.orientation_xyzw)

    def trajectory(self) -> list[PoseEstimate]:
        with self._lock:
            return list(self._keyframes)

    def pose_marginal(self, stamps: Sequence[float]) -> PoseFactor:
        with self._lock:
            return interpolated_factor(
                self.shadow, self._keyframes, [float(s) for s in stamps], self.max_extrapolation_s
            )

    # -- information back into LIO-SAM ------------------------------------------------------
    def add_pose_factor(self, factor: PoseFactor) -> None:
        """Send ``factor`` to LIO-SAM as ``odometry/gps`` samples, one per stamp.

        LIO-SAM takes external information only as unary GPS factors with diagonal noise,
        so the joint factor is split conservatively: the joint covariance ``Σ = Λ⁻¹`` gives
        per-stamp means ``(Σ η)_i``; each 2x2 block is inflated by the number of stamps
        ``n`` (``Σ ≤ n·blockdiag(Σ)``) and replaced by its largest eigenvalue on both axes
        (diagonal noise that covers the block). This is *not* "exactly once, as one factor":
        LIO-SAM also floors the variance at 1 m² and its gate (§2.3) may drop samples.

        A stamp is rejected now, and not sent, when it can never pass: variance above
        ``gpsCovThreshold`` (rule 5), x and y ~0 (rule 7), the stamp already mapped more
        than 0.2 s ago (rule 4) or within 5 m of the previous GPS factor (rule 8, as the
        shadow graph knows it). Rules 2 and 3 depend on keyframes still to come; the shadow
        graph replays them and ``health()`` counts what it predicts LIO-SAM used.
        Raises ``ValueError`` for a malformed factor and ``PoseFactorRejectedError`` (listing
        every stamp's reason) when no stamp is sent; partial rejections are counted in
        ``health()`` and kept in ``last_rejection``.
        """
        with self._lock:
            self._add_pose_factor(factor)

    def _add_pose_factor(self, factor: PoseFactor) -> None:
        mean, cov = _validated_moments(factor)
        self.counters["pose_factors"] += 1
        n = len(factor.stamps)
        mapped_until = self._poses[-1].stamp if self._poses else -np.inf
        z = float(self._poses[-1].position[2]) if self._poses else 0.0
        reasons: dict[float, str] = {}
        for k, stamp in enumerate(factor.stamps):
            block = n * cov[2 * k : 2 * k + 2, 2 * k : 2 * k + 2]
            variance = float(np.linalg.eigvalsh(block).max())
            position = np.array([mean[2 * k], mean[2 * k + 1], z])
            sample = GpsSample(
                stamp, position, np.array([variance, variance, UNKNOWN_VARIANCE]),
                "pose_factor",
            )  # fmt: skip
            reason = sample_rejection(sample, self.gate)
            if reason is None and stamp < mapped_until - STAMP_WINDOW_S:
                reason = f"LIO-SAM already mapped up to t={mapped_until:.3f} (rule 4)"
            if reason is None:
                planar = np.linalg.norm(position[:2] - self.shadow.gate.last_gps_point[:2])
                if planar < 5.0:
                    reason = "within 5 m of the previous GPS factor (rule 8)"
            if reason is not None:
                reasons[stamp] = reason
                continue
            cov3 = np.diag([variance, variance, UNKNOWN_VARIANCE])
            self._send_sample(sample, cov3)
            self.counters["pose_factor_samples_sent"] += 1
        self.counters["pose_factor_samples_rejected"] += len(reasons)
        if reasons:
            self.last_rejection = str(PoseFactorRejectedError(reasons))
        if len(reasons) == n:
            raise PoseFactorRejectedError(reasons)

    def health(self) -> dict[str, float | int | str]:
        with self._lock:
            sources = [f.source for f in self.shadow.gps_factors]
            var_x, var_y = self.shadow.pose_variance_xy
            return {
                **self.counters,
                "keyframes": len(self.shadow.keyframes),
                "mapped_until": self._pose_stamps[-1] if self._pose_stamps else -math.inf,
                "horizon": self._horizon,
                "gps_factors_predicted": sources.count("gps"),
                "pose_factor_factors_predicted": sources.count("pose_factor"),
                "pose_variance_x_m2": var_x,
                "pose_variance_y_m2": var_y,
                "covariance": "approximate: shadow graph with LIO-SAM's noise model",
                "last_rejection": self.last_rejection,
                "link": "ros1" if self.link is not None else "none (replay: nothing sent)",
            }

    def close(self) -> None:
        if self.link is not None:
            self.link.close()


def _validated_moments(factor: PoseFactor) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance of a pose factor; ``ValueError`` unless Λ is symmetric PD."""
    info = np.asarray(factor.information, dtype=np.float64)
    eta = np.asarray(factor.information_vector, dtype=np.float64)
    if not factor.stamps or info.shape != (factor.dim, factor.dim) or eta.shape != (factor.dim,):
        raise ValueError(f"pose factor shapes {info.shape}/{eta.shape} do not match its stamps")
    if not (np.all(np.isfinite(info)) and np.all(np.isfinite(eta))):
        raise ValueError("pose factor has non-finite values")
    if not np.allclose(info, info.T, atol=1e-9) or np.linalg.eigvalsh(info).min() <= 0.0:
        raise ValueError("pose factor information must be symmetric positive definite")
    cov = np.linalg.inv(info)
    return cov @ eta, 0.5 * (cov + cov.T)
