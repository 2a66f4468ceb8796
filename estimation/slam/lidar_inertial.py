"""Lidar-inertial SLAM on iSAM2 (the LIO-SAM role), behind ``SlamEngine``.

Structure after LIO-SAM (ros-zenoh-integration.md section 2): states Pose3 ``X(i)``,
velocity ``V(i)`` and IMU bias ``B(j)``; an ``ImuFactor`` between consecutive nodes
(estimation/slam/imu_chain.py) and a bias random walk between keyframes. A scan
becomes a keyframe when the IMU-predicted pose at its stamp moved more than
``keyframe_distance`` / ``keyframe_angle`` from the last keyframe (LIO-SAM's 1 m /
0.2 rad) or ``keyframe_interval`` passed (lidar_scans.py: decided before, not after,
registration); such a scan's node is added at once at the IMU-predicted pose, and a
``KeyframeJob`` (keyframe_mapper.py) deskews it with the IMU-predicted motion
(deskew.py) and registers it to a local map of recent keyframes (lidar_registration.py):
inline, or later by whoever takes the jobs (``defer_registration``: ``take_jobs``,
``job_runner``, ``finish_job``). The registration enters the graph as a
``BetweenFactorPose3`` from the previous keyframe whose noise is derived from the GICP
fit (not LIO-SAM's constants, section 2.4); a failed one leaves the keyframe on its
IMU edge (counted). Optional: wheel odometry on every edge, GPS fixes (ENU,
estimation/geodesy.py, gated).

Start (estimation/slam/start_position.py): the first keyframe is at the configured
``initial_position`` unless the GPS fix nearest to it rejects that position (a robot
restarted away from its start), in which case it is at the fix, with the fix's
covariance; with a datum the start waits up to ``start_gps_wait`` for a fix. The
attitude comes from the IMU orientation when it reports one (``use_imu_orientation``),
else levelled from the accelerometer with the configured ``initial_yaw``.

Late scans: a scan is stamped at its sweep start and arrives after the sweep, when
the tracking module may already have asked for poses up to the sweep end. A scan
after the newest keyframe is registered as usual even if query nodes lie beyond its
stamp; as a keyframe it takes the node at its stamp or splits the edge there
(``InertialGraph.add_keyframe``, counted in ``keyframes_late``). Only scans at or
before the newest keyframe are ``scans_out_of_order``.

GPS gate (replacing LIO-SAM's covariance thresholds, section 2.3): a fix is used if
it is a 3-D fix, its horizontal covariance is finite, PD and below
``gps_max_variance``, it is at least ``gps_min_interval`` after the last used fix,
and the squared Mahalanobis distance of its horizontal innovation,
``r^T (P/k + R)^-1 r`` with ``P`` the engine's marginal at the fix stamp (``P/k``: the
marginal in the units of k = 1, so noise_inflation leaves the decisions unchanged), is below
``gps_gate_chi2`` (chi-square, 2 dof, 0.999); after ``gps_reacquire_after`` rejections
in a row the next fix is taken with R scaled to the gate (gps_gate.py). Counted.

Noise inflation (``noise_inflation`` k, measured in tests/slam/test_emulated_engines.py):
the covariance of every factor built from the engine's own data -- start priors, IMU
preintegration and bias random walk, wheel, registration, GPS -- is multiplied by k,
and ``pose_marginal`` / ``pose`` return iSAM2's marginal as it is. The tracking
module's pose factors keep full weight. For a linear-Gaussian graph the marginal is
then exactly own/k + tracking (marginalization commutes with scaling), the estimate
without pose factors is the one of k = 1, and what the tracking module gets back is
what it sent, so its channel filter (estimation/tracking.py) stays exact (scaling the
*reply* returned the tracking information as δ/k). The GPS gate keeps its k = 1 meaning.

Degraded input never raises: scans with too few points, failed registrations, IMU
gaps (edges fall back to a constant-velocity prediction with inflated noise) and
malformed measurements are counted in ``health()``. Every ``ISAM2.update`` gets only
new factors and values (gtsam_support.UpdateBatch / IsamGraph).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X

from estimation.slam import gtsam_support as gs
from estimation.slam import position_factors as pf
from estimation.slam.base import SlamEngine, SlamError
from estimation.slam.deskew import Sweep
from estimation.slam.gps_gate import GateOutcome, GpsGate
from estimation.slam.imu_chain import ImuBuffer, Node, WheelBuffer
from estimation.slam.inertial_graph import Bias, InertialGraph
from estimation.slam.keyframe_mapper import KeyframeJob, KeyframeMapper, KeyframeOutcome
from estimation.slam.lidar_inertial_config import COUNTERS, LioConfig
from estimation.slam.lidar_keyframes import KeyframeJobs
from estimation.slam.lidar_registration import RegistrationError
from estimation.slam.lidar_scans import keyframe_due, scan_points
from estimation.slam.pose_covariance import pose3_estimate, pose3_world_covariance
from estimation.slam.pose_factors import PoseFactorLedger, check_pose_factor
from estimation.slam.start_position import StartFix, choose_start, start_pose_covariance
from estimation.types import GpsFix, ImuSample, LidarScan, PoseEstimate, PoseFactor, WheelOdometry

__all__ = ["LidarInertialEngine", "LioConfig"]


class LidarInertialEngine(SlamEngine):
    """LIO-SAM-style lidar-inertial odometry and mapping with pose marginals."""

    name = "lidar_inertial"

    def __init__(self, config: LioConfig | None = None) -> None:
        self.config = cfg = config or LioConfig()
        if not cfg.noise_inflation >= 1.0:
            raise SlamError(f"noise_inflation must be >= 1, got {cfg.noise_inflation}")
        k = cfg.noise_inflation
        wheel = WheelBuffer(cfg.wheel) if cfg.use_wheel else None
        window = None if cfg.window_s is None else (cfg.window_s, cfg.window_step_s)
        self.states = InertialGraph(ImuBuffer(cfg.imu, k), wheel, k, window)
        self._keyframes = KeyframeJobs(cfg, self.states)
        self.states.pinned = self._keyframes.oldest_pinned
        self._ledger = PoseFactorLedger(by_content=True)
        self._T_bl = np.asarray(cfg.T_body_lidar, dtype=float)
        self._last_keyframe: Node | None = None
        self._orientation: np.ndarray | None = None
        self._last_gps_stamp = -np.inf
        self._start_fixes: deque[StartFix] = deque(maxlen=20)  # fixes before the first pose
        self._first_scan = -np.inf
        self._latest_stamp = -np.inf
        self._counts = dict.fromkeys(COUNTERS, 0)
        self._gate = GpsGate(cfg.gps_gate_chi2, cfg.gps_reacquire_after)
        self._flags: dict[str, str] = {"lidar": "ok", "gps": "none", "start": "not started"}

    @property
    def graph(self) -> gs.IsamGraph:
        return self.states.graph

    # ------------------------------------------------------------------ ingest
    def ingest(self, measurement: Any) -> bool:
        """Consume one measurement in stamp order (see module docstring for what is used)."""
        try:
            if isinstance(measurement, ImuSample):
                used = self.states.imu.add(measurement)
                self._counts["imu_samples" if used else "imu_rejected"] += 1
                if used and measurement.orientation_xyzw is not None:
                    self._orientation = np.asarray(measurement.orientation_xyzw, dtype=float)
            elif isinstance(measurement, LidarScan):
                used = self._ingest_scan(measurement)
            elif isinstance(measurement, WheelOdometry):
                wheel = self.states.wheel
                used = wheel is not None and wheel.add(measurement)
                self._counts["wheel_rejected"] += int(wheel is not None and not used)
            elif isinstance(measurement, GpsFix):
                used = self._ingest_gps(measurement)
            else:
                return False
        except (SlamError, RegistrationError, ValueError, RuntimeError) as exc:
            self._counts["rejected_measurements"] += 1
            self._flags["last_error"] = f"{type(measurement).__name__}: {exc}"[:200]
            return False
        if used:
            self._latest_stamp = max(self._latest_stamp, float(measurement.stamp))
        return used

    def _ingest_scan(self, scan: LidarScan) -> bool:
        """Start the graph, or add a keyframe if one is due (lidar_scans.py: decided on
        the IMU prediction; other scans are counted in ``scans_skipped``, not used)."""
        self._counts["scans"] += 1
        cfg, states, last = self.config, self.states, self._last_keyframe
        if len(scan.points) < cfg.min_scan_points or len(states.imu) == 0:
            return self._few_points(scan.points)
        stamp = float(scan.stamp)
        if last is not None and stamp <= last.stamp + 1e-9:
            self._counts["scans_out_of_order"] += 1
            return False
        if last is None:
            self._first_scan = stamp if self._first_scan == -np.inf else self._first_scan
            if cfg.datum is not None and not self._start_fixes and (
                stamp - self._first_scan < cfg.start_gps_wait
            ):
                self._counts["scans_before_gps"] += 1
                self._flags["lidar"] = "waiting for a gps fix to start"
                return False
            nav, bias = self._initial_state(stamp), Bias()
        else:
            nav, bias = states.predict(stamp)
            kf_pose = states.value("x", last.index)
            if not keyframe_due(kf_pose, nav.pose(), stamp - last.stamp, cfg):
                self._counts["scans_skipped"] += 1
                return False
        pts = scan_points(scan, self._T_bl, cfg)
        if pts.shape[0] < cfg.min_scan_points:
            return self._few_points(pts)
        st, gyro = states.imu.gyro_between(stamp, stamp + float(pts[:, 3].max()))
        sweep = Sweep(stamp, pts, st, gyro - bias.gyroscope())
        if last is None:
            node = self._start(stamp, nav)
            self._keyframe_job(node, None, nav, sweep)
            return True
        late = stamp <= states.chain.last.stamp + 1e-9
        node = states.add_keyframe(stamp, nav.pose(), nav.velocity())
        self._counts["keyframes_late"] += int(late)
        self._keyframe_job(node, last, nav, sweep)  # commits the node (with the factor inline)
        return True

    # ------------------------------------------------------------------ keyframe jobs
    def _keyframe_job(self, node: Node, previous: Node | None, nav: Any, sweep: Sweep) -> None:
        self._last_keyframe = node
        self._counts["keyframes"] += 1
        self._keyframes.submit(node, previous, nav, sweep)
        self.states.slide()  # the sliding window (LioConfig.window_s), at a keyframe

    def take_jobs(self) -> list[KeyframeJob]:
        return self._keyframes.take()  # deferred registrations (defer_registration)

    def job_runner(self) -> KeyframeMapper | None:
        """A fresh mapper for the deferred jobs (it must run every job, in order)."""
        return self._keyframes.new_mapper() if self.config.defer_registration else None

    def finish_job(self, outcome: Any) -> None:
        """Apply a deferred job's outcome (``SlamError`` if it is not one in flight)."""
        if not isinstance(outcome, KeyframeOutcome):
            raise SlamError(f"not a keyframe outcome: {type(outcome).__name__}")
        try:
            self._keyframes.finish(outcome)
        except KeyError as exc:
            raise SlamError(f"no keyframe job in flight: {exc}") from None

    def _few_points(self, points: np.ndarray) -> bool:
        """Count a scan with fewer than ``min_scan_points`` (or one before any IMU)."""
        waiting = len(self.states.imu) == 0
        self._counts["scans_few_points"] += int(len(points) < self.config.min_scan_points)
        self._flags["lidar"] = "waiting for imu" if waiting else "few points"
        return False

    def _initial_state(self, stamp: float) -> gtsam.NavState:
        """Attitude from the IMU's orientation if it gives one, else levelled from the
        mean specific force of the last 0.2 s with the configured yaw."""
        cfg = self.config
        if cfg.use_imu_orientation and self._orientation is not None:
            x, y, z, w = self._orientation
            R = gtsam.Rot3.Quaternion(w, x, y, z)
        else:
            f = self.states.imu.mean_specific_force(stamp - 0.2, stamp)
            roll, pitch = np.arctan2(f[1], f[2]), np.arctan2(-f[0], np.hypot(f[1], f[2]))
            R = gtsam.Rot3.Ypr(cfg.initial_yaw, pitch, roll)
        return gtsam.NavState(R, gtsam.Point3(*cfg.initial_position), np.zeros(3))

    def _start(self, stamp: float, nav: gtsam.NavState) -> Node:
        """First keyframe: the configured position, or the GPS fix when it rejects that
        one (start_position.py); attitude from ``_initial_state``."""
        cfg = self.config
        start = choose_start(nav.position(), cfg.initial_position_sigma**2,
                             list(self._start_fixes), stamp, cfg.gps_gate_chi2)
        p = np.array([*start.xy, nav.position()[2]])
        nav = gtsam.NavState(nav.attitude(), p, nav.velocity())
        pose_cov = start_pose_covariance(
            nav.attitude().matrix(), [cfg.initial_tilt_sigma] * 2 + [cfg.initial_yaw_sigma],
            start.covariance, cfg.initial_position_sigma,
        )
        bias_sigmas = [cfg.initial_accel_bias_sigma] * 3 + [cfg.initial_gyro_bias_sigma] * 3
        node = self.states.start(stamp, nav, pose_cov, cfg.initial_velocity_sigma, bias_sigmas)
        self._flags["start"], self._flags["lidar"] = start.source, "ok"
        if start.fix is not None:  # the prior is that fix: not used again
            self._last_gps_stamp = start.fix.stamp
            self._counts["gps_used"] += 1
        self._start_fixes.clear()
        self.states.commit()
        return node

    # ------------------------------------------------------------------ GPS
    def _ingest_gps(self, fix: GpsFix) -> bool:
        """Gate a fix (module docstring) and add it as an ENU XY position factor."""
        cfg = self.config
        if cfg.datum is None:
            return False
        Rh = pf.gps_horizontal_covariance(fix)
        if Rh is None or Rh.max() > cfg.gps_max_variance:
            self._counts["gps_rejected"] += 1
            return False
        started = bool(self.states.chain.nodes)
        if started and fix.stamp - self._last_gps_stamp < cfg.gps_min_interval:
            return False
        z = cfg.datum.to_enu(fix.latitude_deg, fix.longitude_deg, fix.altitude_m)[:2]
        if not started:  # held for the start position
            self._start_fixes.append(StartFix(float(fix.stamp), z, Rh))
            return False
        node = self._node_at(fix.stamp)
        self.states.commit()
        mean, P = pf.joint_position_marginal(self.graph, [X(node.index)], "pose3")
        k = cfg.noise_inflation
        outcome, Rh = self._gate.check(z - mean, P / k, Rh)
        if outcome is GateOutcome.REJECTED:
            self._counts["gps_gated_out"] += 1
            self._flags["gps"] = f"gated out ({self._gate.rejections_in_row} in a row)"
            return False
        self.states.batch.add(pf.position_measurement_factor(X(node.index), "pose3", z, k * Rh))
        self.states.commit()
        self._last_gps_stamp = fix.stamp
        self._counts["gps_used" if outcome is GateOutcome.ACCEPTED else "gps_reacquired"] += 1
        self._flags["gps"] = "ok"
        return True

    # ------------------------------------------------------------------ SlamEngine queries
    def _check_stamps(self, stamps: Sequence[float]) -> None:
        """Raise ``SlamError`` before any node is created if a stamp is out of range."""
        chain = self.states.chain
        newest = max(self._latest_stamp, self.states.imu.last_stamp) + self.config.max_extrapolation
        for s in stamps:
            if not np.isfinite(s):
                raise SlamError(f"stamp {s} is not finite")
            if not chain.nodes or s < chain.nodes[0].stamp - 1e-9:
                raise SlamError(f"stamp {s} is before the first pose")
            if s > newest:
                raise SlamError(f"stamp {s} is after the newest measurement")

    def horizon(self) -> float:
        """Newest stamp answerable from the data: the last IMU sample's stamp.

        ``_check_stamps`` also accepts up to ``max_extrapolation`` past the newest
        measurement, but a node there gets an IMU edge filled with a constant-velocity
        guess that stays degraded when the samples arrive later; at 200 Hz waiting costs
        at most 5 ms. ``-inf`` until the first keyframe exists and the IMU reaches it;
        query nodes do not move it; an IMU outage stalls it (``health()['imu']``)."""
        chain, last_imu = self.states.chain, self.states.imu.last_stamp
        if not chain.nodes or last_imu < chain.nodes[0].stamp - 1e-9:
            return -np.inf
        return last_imu

    def earliest(self) -> float:
        """The oldest node's stamp (the sliding window, ``LioConfig.window_s``)."""
        return self.states.chain.nodes[0].stamp if self.states.chain.nodes else -np.inf

    def _node_at(self, stamp: float) -> Node:
        self._check_stamps([stamp])
        return self.states.ensure_node(float(stamp))

    def pose_marginal(self, stamps: Sequence[float]) -> PoseFactor:
        """Joint marginal over world XY positions at ``stamps`` (nodes created if needed).
        A commit of new nodes moves these poses to the top of iSAM2's Bayes tree, so the
        marginal and the pose factor over them that follows touch only its top cliques."""
        if not stamps or len({round(float(s) * 1e9) for s in stamps}) != len(stamps):
            raise SlamError("pose_marginal needs distinct stamps")
        self._check_stamps(stamps)
        nodes = [self._node_at(s) for s in stamps]
        self.states.commit(root_nodes=nodes if len(nodes) > 1 else ())
        mean, cov = pf.joint_position_marginal(self.graph, [X(n.index) for n in nodes], "pose3")
        meta = pf.marginal_metadata(self.name, self.config.noise_inflation)
        return pf.pose_factor_from_moments(stamps, mean, cov, meta)

    def export_graph(self, stamps: Sequence[float] = ()) -> gs.SlamGraphExport:
        """The live factors and estimate, with pose nodes at ``stamps`` (reference.py)."""
        self._check_stamps(stamps)
        keys = {float(s): int(X(self._node_at(s).index)) for s in stamps}
        self.states.commit()
        kinds = {"x": "pose3", "v": "vector", "b": "bias"}
        return gs.SlamGraphExport(
            self.graph.live_factors(), self.graph.isam.calculateEstimate(), keys, "pose3", kinds
        )

    def add_pose_factor(self, factor: PoseFactor) -> None:
        """Add the tracking module's information once, as one factor over its stamps."""
        check_pose_factor(factor)
        self._ledger.check_new(factor)
        self._check_stamps(factor.stamps)
        keys = [X(self._node_at(s).index) for s in factor.stamps]
        self.states.batch.add(
            pf.position_information_factor(
                keys, "pose3", factor.information, factor.information_vector
            )
        )
        self.states.commit()
        self._ledger.record(factor)
        self._ledger.forget_before(self.earliest())
        self._counts["pose_factors"] += 1

    def pose(self, stamp: float) -> PoseEstimate:
        """Estimate at ``stamp``: the node's value, or the IMU prediction from the node
        before it; read-only (no node created, iSAM2 untouched). ``covariance``: the
        marginal of the pose node at or before ``stamp`` in the world frame, ROS order
        (estimation/slam/pose_covariance.py), without the prediction's growth since;
        ``None`` while that node is not in iSAM2."""
        self._check_stamps([stamp])
        pose = self.states.predict(float(stamp))[0].pose()
        return pose3_estimate(stamp, pose, self._node_covariance(float(stamp)))

    def _node_covariance(self, stamp: float) -> np.ndarray | None:
        before, _ = self.states.chain.bracket(stamp + 1e-9)
        isam = self.graph.isam
        if before is None or not isam.valueExists(X(before.index)):
            return None
        key = X(before.index)
        pose = isam.calculateEstimatePose3(key)
        return pose3_world_covariance(pose, isam.marginalCovariance(key))

    def trajectory(self) -> list[PoseEstimate]:
        nodes = self.states.chain.nodes
        return [pose3_estimate(n.stamp, self.states.value("x", n.index)) for n in nodes]

    def health(self) -> dict[str, float | int | str]:
        out: dict[str, float | int | str] = dict(self._counts)
        out.update(self._flags)
        s = self.states
        out["imu"] = "degraded (constant-velocity fill)" if s.last_edge_degraded else "ok"
        out["imu_degraded_edges"] = s.degraded_edges
        out["nodes_split"] = s.splits
        out["registration_pending"] = self._keyframes.pending
        out["registration_failures"] = self._keyframes.failures
        if self._keyframes.last_error:
            out["lidar"] = f"registration failed: {self._keyframes.last_error}"[:120]
        out["nodes"] = len(s.chain)
        out["factors"] = self.graph.active_factors
        out["isam_updates"] = self.graph.updates
        out["nodes_forgotten"] = s.forgotten
        reasons = [k for k in ("lidar", "imu") if out[k] != "ok"]
        reasons += ["gps"] if str(out["gps"]).startswith("gated") else []
        out["degradation"] = ",".join(reasons)
        out["state"] = "uninitialised" if not s.chain.nodes else ("degraded" if reasons else "ok")
        return out
