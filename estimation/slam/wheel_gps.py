"""Wheel-GPS SLAM engine: a planar Pose2 graph on iSAM2 for a robot without lidar.

Graph (issue 4; shared machinery in ``estimation.slam.gtsam_support``):
- pose nodes at accepted GPS fix stamps, at least every ``max_keyframe_gap_s`` (so
  GPS outages still produce a trajectory), and wherever the tracking module asks;
- one motion factor per consecutive node pair from wheel travel and gyro yaw rate
  (``wheel_gps_motion``); a node between two nodes splits that factor;
- GPS fixes (WGS-84 → ENU about ``datum`` with ``estimation.geodesy``) as world XY
  position factors, after a Mahalanobis gate: with ν = z − p̂ and S = P + R (P the
  iSAM2 marginal of the position at the fix, R the fix's horizontal covariance),
  the fix is used if νᵀS⁻¹ν ≤ ``gps_gate_chi2`` (default χ²₂(0.999) = 13.82). After
  ``gps_reacquire_after`` consecutive rejections (the estimate, not the GPS, is
  likely wrong) the next fix is used with R inflated by d²/gate so that it sits on
  the gate; ``health()['gps_reacquired']`` counts these;
- the first node: from ``initial_pose`` unless the GPS fix nearest to it rejects that
  position (a restart away from the start, start_position.py: then from the fix; the
  start waits up to ``start_gps_wait_s`` for one); without ``initial_pose`` from a fix;
- optional IMU attitude yaw factors (``use_imu_attitude``), at most one per
  ``attitude_interval_s`` since attitude errors are correlated in time;
- ``PoseFactor`` s from the tracking module, each as one factor, exactly once.

Noise inflation (``noise_inflation`` k, measured in tests/slam/test_emulated_engines.py):
the covariance of every factor built from the engine's own data -- start prior, motion,
GPS, IMU yaw -- is multiplied by k, pose factors keep full weight, and ``pose_marginal``
/ ``pose`` return iSAM2's marginal as it is: for a linear-Gaussian graph exactly
own/k + tracking (marginalization commutes with scaling), the estimate without pose
factors is that of k = 1, and the tracking module's channel filter stays exact
(estimation/tracking.py; scaling the reply instead returned its information as δ/k).
The GPS gate uses P/k, the marginal in the units of k = 1, so its decisions do not
depend on k. Only new factors are passed to each ``ISAM2.update`` (``IsamGraph``); a
GPS fix costs two updates (create the node, then add the fix after gating it). Nodes
older than ``window_s`` are marginalized out (a sliding window, ``PoseChain``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import gtsam
import numpy as np

from estimation.geodesy import GeodesyError
from estimation.slam.base import SlamEngine, SlamError
from estimation.slam.gps_gate import GateOutcome, GpsGate
from estimation.slam.gtsam_support import IsamGraph, SlamGraphExport, UpdateBatch, window_cutoff
from estimation.slam.pose_chain import PoseChain
from estimation.slam.pose_covariance import (
    compose_pose2_covariance,
    pose2_estimate,
    pose2_world_covariance,
    yaw_of_quaternion,
)
from estimation.slam.pose_factors import PoseFactorLedger
from estimation.slam.position_factors import (
    joint_position_marginal,
    marginal_metadata,
    pose_factor_from_moments,
    position_covariance,
    position_information_factor,
    position_measurement_factor,
    yaw_factor,
)
from estimation.slam.start_position import StartFix, choose_start
from estimation.slam.wheel_gps_config import WheelGpsConfig
from estimation.slam.wheel_gps_motion import PlanarMotionLog
from estimation.types import GpsFix, ImuSample, PoseEstimate, PoseFactor, WheelOdometry

__all__ = ["WheelGpsConfig", "WheelGpsEngine"]


class WheelGpsEngine(SlamEngine):
    """``SlamEngine`` on wheel odometry, IMU yaw rate (and attitude) and GPS."""

    name = "wheel_gps"

    def __init__(self, config: WheelGpsConfig) -> None:
        if not config.noise_inflation >= 1.0:
            raise SlamError(f"noise_inflation must be >= 1, got {config.noise_inflation}")
        self.config = config
        self._k = config.noise_inflation
        self.graph = IsamGraph()
        self.motion = PlanarMotionLog(config.noise, config.imu_gap_s, self._k)
        self.chain = PoseChain(self.graph, "pose2", self.motion, "x", config.stamp_tolerance)
        self._batch = UpdateBatch()
        self._pending_gps: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._pending_yaw: list[tuple[float, float, float]] = []
        self._last_attitude: tuple[float, float, float] | None = None
        self._last_yaw_factor = -math.inf
        self._last_stamp: dict[str, float] = {}
        self._ledger = PoseFactorLedger(by_content=True)
        self.forgotten = 0
        self._last_gps_accepted = -math.inf
        self._last_imu = -math.inf
        self._gate = GpsGate(self.config.gps_gate_chi2, self.config.gps_reacquire_after)
        self._start = "not started"
        self.counts: dict[str, int] = {
            k: 0 for k in (
                "odometry", "imu", "gps_accepted", "gps_rejected", "gps_invalid",
                "gps_reacquired", "yaw_factors", "pose_factors", "imu_gaps", "out_of_order",
                "invalid", "ignored", "errors",
            )
        }
        self._last_error = ""

    # ------------------------------------------------------------------ ingest
    def ingest(self, measurement: Any) -> bool:
        kind = type(measurement).__name__
        stamp = getattr(measurement, "stamp", None)
        if not isinstance(measurement, WheelOdometry | ImuSample | GpsFix):
            self.counts["ignored"] += 1
            return False
        if stamp is None or not math.isfinite(stamp):
            self.counts["invalid"] += 1
            return False
        if stamp < self._last_stamp.get(kind, -math.inf) + self.config.stamp_tolerance:
            self.counts["out_of_order"] += 1
            return False
        try:
            if isinstance(measurement, WheelOdometry):
                used = self._ingest_odometry(measurement)
            elif isinstance(measurement, ImuSample):
                used = self._ingest_imu(measurement)
            else:
                used = self._ingest_gps(measurement)
        except (SlamError, ValueError, RuntimeError) as exc:  # counted and reported
            self.counts["errors"] += 1
            self._last_error = f"{kind}@{stamp}: {exc}"
            self._batch = UpdateBatch()
            return False
        if used:
            self._last_stamp[kind] = stamp
        return used

    def _ingest_imu(self, imu: ImuSample) -> bool:
        w = np.asarray(imu.angular_velocity, dtype=np.float64)
        if w.shape != (3,) or not np.all(np.isfinite(w)):
            self.counts["invalid"] += 1
            return False
        if imu.stamp - self._last_imu > self.config.imu_gap_s and math.isfinite(self._last_imu):
            self.counts["imu_gaps"] += 1
        self._last_imu = imu.stamp
        self.motion.gyro.add(imu.stamp, float(w[2]))
        self.counts["imu"] += 1
        q = imu.orientation_xyzw
        if q is not None and np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-3:
            cov = imu.orientation_covariance
            sigma = (
                math.sqrt(float(cov[2, 2])) if cov is not None and cov[2, 2] > 0
                else self.config.default_attitude_sigma
            )
            self._last_attitude = (imu.stamp, yaw_of_quaternion(q), sigma)
            if (
                self.config.use_imu_attitude
                and imu.stamp - self._last_yaw_factor >= self.config.attitude_interval_s
            ):
                self._pending_yaw.append(self._last_attitude)
                self._last_yaw_factor = imu.stamp
        return True

    def _ingest_gps(self, fix: GpsFix) -> bool:
        cov = np.asarray(fix.position_covariance, dtype=np.float64)
        if fix.fix_type < self.config.gps_min_fix_type or cov.shape != (3, 3):
            self.counts["gps_invalid"] += 1
            return False
        try:
            enu = self.config.datum.to_enu(fix.latitude_deg, fix.longitude_deg, fix.altitude_m)
        except GeodesyError:
            self.counts["gps_invalid"] += 1
            return False
        R = 0.5 * (cov[:2, :2] + cov[:2, :2].T)
        if not np.all(np.isfinite(R)) or np.linalg.eigvalsh(R).min() <= 0:
            self.counts["gps_invalid"] += 1
            return False
        self._pending_gps.append((fix.stamp, enu[:2].copy(), R))
        if not len(self.chain.registry):
            self._try_start()
        return True

    def _ingest_odometry(self, odo: WheelOdometry) -> bool:
        values = (odo.left_travel_m, odo.right_travel_m, odo.v, odo.omega)
        if not all(math.isfinite(v) for v in values):
            self.counts["invalid"] += 1
            return False
        self.motion.add_odometry(odo)
        self.counts["odometry"] += 1
        if not len(self.chain.registry):
            self._try_start()
            return True
        self._process_pending(odo.stamp)
        last = self.chain.registry.stamps[-1]
        if odo.stamp - last >= self.config.max_keyframe_gap_s:
            self.chain.ensure_node(odo.stamp, self._batch)
        self.graph.commit(self._batch)
        self._slide()
        return True

    def _slide(self) -> None:
        """The sliding window (``WheelGpsConfig.window_s``), after odometry: data-driven,
        so a replay slides where live did."""
        cfg = self.config
        window = None if cfg.window_s is None else (cfg.window_s, cfg.window_step_s)
        if (cut := window_cutoff(*self.chain.registry.span, window)) is not None:
            self.forgotten += self.chain.forget_before(cut, self._batch)
            self.motion.drop_before(self.earliest())
            self._ledger.forget_before(self.earliest())

    # ------------------------------------------------------------------ graph building
    def _try_start(self) -> None:
        """First node once a position source exists. Without ``initial_pose``: at the
        newest odometry stamp, from the newest GPS fix. With it: at the first odometry
        stamp, from the configured pose unless the GPS fix nearest to that stamp rejects
        its position (a restart, start_position.py); the start waits up to
        ``start_gps_wait_s`` of odometry for a fix."""
        cfg, first, t_end = self.config, self.motion.start, self.motion.end
        if first is None or t_end is None:
            return
        sxy, syaw = cfg.initial_sigma
        if cfg.initial_pose is None:
            t0 = t_end
            fixes = [g for g in self._pending_gps if g[0] <= t0 + cfg.max_keyframe_gap_s]
            if not fixes:
                return
            stamp, xy, R = fixes[-1]
            self._pending_gps.remove(fixes[-1])  # used as the prior, exactly once
            self._pending_gps = [g for g in self._pending_gps if g[0] > t0]
            x, y = float(xy[0]), float(xy[1])
            sxy = math.sqrt(float(np.linalg.eigvalsh(R).max())) + 1.5 * abs(t0 - stamp)
            cov_xy = sxy**2 * np.eye(2)
            if self._last_attitude is not None:
                yaw, syaw = self._last_attitude[1], self._last_attitude[2]
            else:
                yaw, syaw = 0.0, cfg.unknown_yaw_sigma
            self._start = "gps"
        else:
            t0 = first
            candidates = [StartFix(*g) for g in self._pending_gps]
            if not candidates and t_end - t0 < cfg.start_gps_wait_s:
                return
            x, y, yaw = cfg.initial_pose
            start = choose_start(np.array([x, y]), sxy**2, candidates, t0, cfg.gps_gate_chi2)
            x, y, cov_xy = float(start.xy[0]), float(start.xy[1]), start.covariance
            self._start = start.source
            if start.fix is not None:  # used as the prior, exactly once
                self._pending_gps = [g for g in self._pending_gps if g[0] != start.fix.stamp]
                if cfg.use_imu_attitude and self._last_attitude is not None:
                    yaw, syaw = self._last_attitude[1], self._last_attitude[2]
        prior = np.zeros((3, 3))
        prior[:2, :2], prior[2, 2] = cov_xy, syaw**2
        self.chain.start(t0, gtsam.Pose2(x, y, yaw), self._k * prior, self._batch)
        self.graph.commit(self._batch)

    def _process_pending(self, covered_to: float) -> None:
        first = self.chain.registry.stamps[0]
        self._pending_yaw = [m for m in self._pending_yaw if m[0] >= first]
        self._pending_gps = [m for m in self._pending_gps if m[0] >= first]
        while self._pending_yaw and self._pending_yaw[0][0] <= covered_to:
            stamp, yaw, sigma = self._pending_yaw.pop(0)
            key = self.chain.ensure_node(stamp, self._batch)
            self._batch.add(yaw_factor(key, yaw, math.sqrt(self._k) * sigma))
            self.counts["yaw_factors"] += 1
        while self._pending_gps and self._pending_gps[0][0] <= covered_to:
            self._add_gps(*self._pending_gps.pop(0))

    def _add_gps(self, stamp: float, z: np.ndarray, R: np.ndarray) -> None:
        key = self.chain.ensure_node(stamp, self._batch)
        self.graph.commit(self._batch)
        pose = self.graph.pose(key, "pose2")
        P = position_covariance(pose, self.graph.isam.marginalCovariance(key))
        outcome, R = self._gate.check(z - np.array([pose.x(), pose.y()]), P / self._k, R)
        if outcome is GateOutcome.REJECTED:
            self.counts["gps_rejected"] += 1
            return
        self.counts["gps_accepted" if outcome is GateOutcome.ACCEPTED else "gps_reacquired"] += 1
        self._last_gps_accepted = stamp
        self._batch.add(position_measurement_factor(key, "pose2", z, self._k * R), ("gps", stamp))

    # ------------------------------------------------------------------ SlamEngine queries
    def horizon(self) -> float:
        """Newest stamp answerable from the data: the last wheel odometry stamp.

        Nodes need the wheel motion log to cover their stamp (``PoseChain.ensure_node``);
        IMU and GPS data alone do not extend it. ``-inf`` until the first node exists
        (the first odometry sample and, without ``initial_pose``, a GPS fix).
        """
        end = self.motion.end
        return end if end is not None and len(self.chain.registry) else -math.inf

    def earliest(self) -> float:
        """The oldest node's stamp (the sliding window, ``WheelGpsConfig.window_s``)."""
        return self.chain.registry.span[0] if len(self.chain.registry) else -math.inf

    def _keys_for(self, stamps: Sequence[float]) -> list[int]:
        if not len(self.chain.registry):
            raise SlamError("the engine has no pose yet")
        values = [float(s) for s in stamps]
        if not values or not all(math.isfinite(s) for s in values):
            raise SlamError(f"need at least one finite stamp, got {list(stamps)}")
        ordered = sorted(values)
        if any(b - a <= self.config.stamp_tolerance for a, b in itertools.pairwise(ordered)):
            raise SlamError(f"repeated stamps in {values}")
        keys = [self.chain.ensure_node(s, self._batch) for s in values]
        self.graph.commit(self._batch)
        return keys

    def pose_marginal(self, stamps: Sequence[float]) -> PoseFactor:
        keys = self._keys_for(stamps)
        mean, cov = joint_position_marginal(self.graph, keys, "pose2")
        return pose_factor_from_moments(
            stamps, mean, cov, marginal_metadata(self.name, self.config.noise_inflation)
        )

    def export_graph(self, stamps: Sequence[float] = ()) -> SlamGraphExport:
        """The live factors and estimate, with pose nodes at ``stamps`` (reference.py)."""
        keys = self._keys_for(stamps) if len(stamps) else []
        return SlamGraphExport(
            self.graph.live_factors(), self.graph.isam.calculateEstimate(),
            dict(zip((float(s) for s in stamps), keys, strict=True)), "pose2", {"x": "pose2"},
        )

    def add_pose_factor(self, factor: PoseFactor) -> None:
        self._ledger.check_new(factor)
        built_keys = self._keys_for(factor.stamps)
        self._batch.add(position_information_factor(
            built_keys, "pose2", factor.information, factor.information_vector
        ))
        self.graph.commit(self._batch)
        self._ledger.record(factor)
        self.counts["pose_factors"] += 1

    def pose(self, stamp: float) -> PoseEstimate:
        """Estimate at ``stamp``: the node's value, or the node before it composed with
        the wheel/gyro motion to ``stamp``. Read-only: no node is created, the graph and
        iSAM2 are untouched.

        ``covariance`` (world frame, ROS order, estimation/slam/pose_covariance.py) is
        the iSAM2 marginal (as ``pose_marginal`` reports it) of the node at or before
        ``stamp`` composed with the motion covariance from that node to ``stamp``
        (``compose_pose2_covariance``; both include ``noise_inflation``): what a node
        appended at ``stamp`` would get;
        between two nodes the later one's information is left out, so it is
        conservative there. x, y, yaw only; z, roll and pitch are not estimated and
        carry ``UNOBSERVED_VARIANCE``.
        """
        reg = self.chain.registry
        if not len(reg):
            raise SlamError("the engine has no pose yet")
        found = reg.find(stamp)
        before = found[0] if found is not None else reg.bracket(stamp)[0]
        if before is None or (found is None and not self.motion.covers(stamp)):
            raise SlamError(f"stamp {stamp} is outside the ingested motion")
        key, isam = reg.key(before), self.graph.isam
        if not isam.valueExists(key):
            raise SlamError(f"the pose at {before} is not in the graph yet")
        start = isam.calculateEstimatePose2(key)
        tangent = isam.marginalCovariance(key)
        pose = start
        if found is None:
            delta, delta_cov = self.motion.relative(before, stamp)
            pose = start.compose(delta)
            tangent = compose_pose2_covariance(tangent, delta, delta_cov)
        return pose2_estimate(stamp, pose, pose2_world_covariance(pose, tangent))

    def trajectory(self) -> list[PoseEstimate]:
        values = self.graph.isam.calculateEstimate()
        reg = self.chain.registry
        return [pose2_estimate(s, values.atPose2(k)) for s, k in zip(reg.stamps, reg.keys,
                                                                 strict=True)]

    def health(self) -> dict[str, float | int | str]:
        latest = max(self._last_stamp.values(), default=-math.inf)
        reasons = []
        started = bool(len(self.chain.registry))
        since_gps = latest - self._last_gps_accepted
        if started and since_gps > self.config.gps_outage_s:
            reasons.append("gps_outage")
        if started and not self.motion.last_step_used_gyro():
            reasons.append("imu_gap")
        if self._gate.rejections_in_row:
            reasons.append("gps_rejecting")
        state = "uninitialised" if not started else ("degraded" if reasons else "ok")
        report: dict[str, float | int | str] = {
            "state": state,
            "degradation": ",".join(reasons),
            "nodes": len(self.chain.registry),
            "nodes_forgotten": self.forgotten,
            "factors": self.graph.active_factors,
            "graph_factors": self.graph.graph_factor_count(),
            "updates": self.graph.updates,
            "splits": self.chain.splits,
            "seconds_since_gps": since_gps if math.isfinite(since_gps) else -1.0,
            "gyro_steps": self.motion.gyro_steps,
            "wheel_only_steps": self.motion.wheel_only_steps,
            "last_error": self._last_error,
            "start": self._start,
        }
        report.update(self.counts)
        return report
