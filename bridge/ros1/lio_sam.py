"""``SlamEngine`` adapter for an external LIO-SAM over ROS 1 (ros-zenoh-integration.md §2).

Data flow (topic names relative to ``namespace``, LIO-SAM ``config/params.yaml`` keys):

- ``LidarScan`` -> ``points_raw`` (``pointCloudTopic``): sensor_msgs/PointCloud2, velodyne
  XYZIRT, point_step 22, ``is_dense`` true (hardware-protocols.md §8);
- ``ImuSample`` -> ``imu_correct`` (``imuTopic``): sensor_msgs/Imu with orientation
  (9-axis); samples without orientation are counted and not used;
- ``GpsFix`` -> ``odometry/gps`` (``gpsTopic``): nav_msgs/Odometry, ENU about ``datum``;
- consumed: ``lio_sam/mapping/odometry`` (poses) and ``lio_sam/mapping/path`` (keyframes).

``pose_marginal`` is **approximate**: LIO-SAM publishes no covariance (§1), so it is served
from ``LioSamShadowGraph`` (LIO-SAM's constant noise model, §2.4) and every returned
``PoseFactor.metadata`` says so. ``add_pose_factor`` sends the information back as
``odometry/gps`` samples, the only input LIO-SAM accepts; see its docstring for what passes.

Frames: LIO-SAM's map/odometry frame is taken to be the stack's ENU world. That holds once
GPS factors have anchored it (before the first one its x/y variance is ~1e8 m², which the
marginal reports) and requires ``useImuHeadingInitialization: true``.

rospy callbacks only append to queues; all graph work happens in the caller's thread.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import rospy
from nav_msgs.msg import Odometry, Path
from sensor_msgs.msg import Imu, PointCloud2

from bridge.ros1 import messages
from bridge.ros1.lio_sam_gating import STAMP_WINDOW_S, GateParams, GpsSample, sample_rejection
from bridge.ros1.lio_sam_marginal import interpolated_factor
from bridge.ros1.lio_sam_shadow import LioSamShadowGraph, pose3
from estimation.geodesy import LocalTangentPlane
from estimation.slam.base import SlamEngine, SlamError
from estimation.types import GpsFix, ImuSample, LidarScan, PoseEstimate, PoseFactor


class PoseFactorRejectedError(SlamError):
    """No stamp of a pose factor can pass LIO-SAM's GPS gate; ``reasons`` maps stamp -> why."""

    def __init__(self, reasons: dict[float, str]) -> None:
        self.reasons = reasons
        text = "; ".join(f"t={s:.3f}: {r}" for s, r in reasons.items())
        super().__init__(f"LIO-SAM would not use this pose factor: {text}")


@dataclass(frozen=True)
class LioSamTopics:
    """Topic names (relative to the adapter's namespace) as in LIO-SAM's params.yaml."""

    points: str = "points_raw"
    imu: str = "imu_correct"
    gps: str = "odometry/gps"
    odometry: str = "lio_sam/mapping/odometry"
    path: str = "lio_sam/mapping/path"


@dataclass(frozen=True)
class LioSamFrames:
    odometry: str = "odom"  # odometryFrame
    lidar: str = "velodyne"
    imu: str = "imu_link"
    gps: str = "gps"


def _name(namespace: str, topic: str) -> str:
    ns = namespace.strip("/")
    return f"/{ns}/{topic}" if ns else f"/{topic}"


class LioSamEngine(SlamEngine):
    """LIO-SAM as a ``SlamEngine``; needs ``rospy.init_node`` done in this process."""

    name = "lio_sam"

    def __init__(
        self,
        datum: LocalTangentPlane,
        namespace: str = "",
        gate: GateParams | None = None,
        topics: LioSamTopics | None = None,
        frames: LioSamFrames | None = None,
        max_extrapolation_s: float = 1.0,
        queue_size: int = 50,
    ) -> None:
        self.datum = datum
        self.topics = topics or LioSamTopics()
        self.frames = frames or LioSamFrames()
        self.gate = gate or GateParams()
        self.max_extrapolation_s = max_extrapolation_s
        self.shadow = LioSamShadowGraph(self.gate)
        self._odometry: queue.SimpleQueue[Odometry] = queue.SimpleQueue()
        self._paths: queue.SimpleQueue[Path] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._poses: list[PoseEstimate] = []
        self._keyframes: list[PoseEstimate] = []
        self.counters: dict[str, int] = dict.fromkeys(
            (
                "scans_sent", "points_dropped_nonfinite", "imu_sent", "imu_rejected_no_orientation",
                "gps_sent", "gps_rejected", "pose_factors", "pose_factor_samples_sent",
                "pose_factor_samples_rejected", "odometry_received", "paths_received",
            ),
            0,
        )  # fmt: skip
        self.last_rejection = ""
        ns = namespace
        self._pub_points = rospy.Publisher(
            _name(ns, self.topics.points), PointCloud2, queue_size=queue_size
        )
        self._pub_imu = rospy.Publisher(_name(ns, self.topics.imu), Imu, queue_size=queue_size * 4)
        self._pub_gps = rospy.Publisher(_name(ns, self.topics.gps), Odometry, queue_size=queue_size)
        self._subs = [
            rospy.Subscriber(_name(ns, self.topics.odometry), Odometry, self._odometry.put),
            rospy.Subscriber(_name(ns, self.topics.path), Path, self._paths.put),
        ]

    # -- inputs -----------------------------------------------------------------------
    def connected(self) -> bool:
        """True when LIO-SAM subscribes to the cloud, IMU and GPS topics."""
        pubs = (self._pub_points, self._pub_imu, self._pub_gps)
        return all(p.get_num_connections() > 0 for p in pubs)

    def ingest(self, measurement: Any) -> bool:
        if isinstance(measurement, LidarScan):
            cloud, dropped = messages.cloud_from_scan(measurement, self.frames.lidar)
            self._pub_points.publish(cloud)
            self.counters["scans_sent"] += 1
            self.counters["points_dropped_nonfinite"] += dropped
            return True
        if isinstance(measurement, ImuSample):
            if measurement.orientation_xyzw is None:
                self.counters["imu_rejected_no_orientation"] += 1
                return False
            self._pub_imu.publish(messages.imu_message(measurement, self.frames.imu))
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
        """Publish on ``odometry/gps`` and queue in the shadow gate with the stamp exactly as
        LIO-SAM reads it (nanosecond ``ros::Time``), so the ±0.2 s window edges agree."""
        self._sync()
        wire_stamp = messages.ros_time(sample.stamp).to_sec()
        sample = GpsSample(wire_stamp, sample.position, sample.variances, sample.source)
        self._pub_gps.publish(
            messages.gps_odometry(
                sample.stamp, sample.position, covariance, self.frames.odometry, self.frames.gps
            )
        )
        self.shadow.push_gps(sample)

    # -- outputs of LIO-SAM -------------------------------------------------------------
    def _sync(self) -> None:
        """Drain the rospy queues (caller's thread) and grow the shadow graph."""
        with self._lock:
            while True:
                try:
                    odom = self._odometry.get_nowait()
                except queue.Empty:
                    break
                self._poses.append(messages.pose_from_odometry(odom))
                self.counters["odometry_received"] += 1
            latest: Path | None = None
            while True:
                try:
                    latest = self._paths.get_nowait()
                except queue.Empty:
                    break
                self.counters["paths_received"] += 1
            if latest is None:
                return
            keyframes = messages.keyframes_from_path(latest)
            for kf in keyframes[len(self.shadow.keyframes) :]:
                self.shadow.add_keyframe(kf.stamp, pose3(kf.position, kf.orientation_xyzw))
            self._keyframes = keyframes

    def pose(self, stamp: float) -> PoseEstimate:
        """LIO-SAM's mapped pose at ``stamp``: position interpolated between the bracketing
        ``mapping/odometry`` messages, orientation of the nearer one."""
        self._sync()
        poses = self._poses
        if not poses or stamp < poses[0].stamp - 1e-6:
            raise SlamError(f"LIO-SAM has no pose at t={stamp:.3f} yet")
        if stamp > poses[-1].stamp + 1e-6:
            raise SlamError(
                f"LIO-SAM has mapped up to t={poses[-1].stamp:.3f}, not t={stamp:.3f} yet"
            )
        stamps = np.array([p.stamp for p in poses])
        j = int(np.clip(np.searchsorted(stamps, stamp), 1, len(poses) - 1)) if len(poses) > 1 else 0
        i = max(j - 1, 0)
        span = stamps[j] - stamps[i]
        a = 0.0 if span <= 0 else float(np.clip((stamp - stamps[i]) / span, 0.0, 1.0))
        position = (1 - a) * poses[i].position + a * poses[j].position
        nearer = poses[j] if a >= 0.5 else poses[i]
        return PoseEstimate(float(stamp), position, nearer.orientation_xyzw)

    def trajectory(self) -> list[PoseEstimate]:
        self._sync()
        return list(self._keyframes)

    def pose_marginal(self, stamps: Sequence[float]) -> PoseFactor:
        self._sync()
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
        self._sync()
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
                stamp, position, np.array([variance, variance, messages.UNKNOWN_VARIANCE]),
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
            cov3 = np.diag([variance, variance, messages.UNKNOWN_VARIANCE])
            self._send_sample(sample, cov3)
            self.counters["pose_factor_samples_sent"] += 1
        self.counters["pose_factor_samples_rejected"] += len(reasons)
        if reasons:
            self.last_rejection = str(PoseFactorRejectedError(reasons))
        if len(reasons) == n:
            raise PoseFactorRejectedError(reasons)

    def health(self) -> dict[str, float | int | str]:
        self._sync()
        sources = [f.source for f in self.shadow.gps_factors]
        var_x, var_y = self.shadow.pose_variance_xy
        return {
            **self.counters,
            "keyframes": len(self.shadow.keyframes),
            "gps_factors_predicted": sources.count("gps"),
            "pose_factor_factors_predicted": sources.count("pose_factor"),
            "pose_variance_x_m2": var_x,
            "pose_variance_y_m2": var_y,
            "covariance": "approximate: shadow graph with LIO-SAM's noise model",
            "last_rejection": self.last_rejection,
        }

    def close(self) -> None:
        for sub in self._subs:
            sub.unregister()
        for pub in (self._pub_points, self._pub_imu, self._pub_gps):
            pub.unregister()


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
