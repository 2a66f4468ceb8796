"""A shadow GTSAM graph with LIO-SAM's noise model (ros-zenoh-integration.md §2.4, §2.5 B).

LIO-SAM publishes no covariance (§1). This graph rebuilds, from what LIO-SAM does
publish, the factor graph its ``mapOptimization`` holds:

- a prior on keyframe 0 with variances ``[1e-2, 1e-2, π², 1e8, 1e8, 1e8]`` (roll, pitch,
  yaw, x, y, z in GTSAM's Pose3 tangent order);
- a between factor per new keyframe with the *constant* variances ``[1e-6 ×3, 1e-4 ×3]``,
  measured from the keyframe poses of ``lio_sam/mapping/path`` when the keyframe first
  appears;
- the GPS factors that LIO-SAM's gate (``lio_sam_gating``) admits from the samples the
  adapter sent on ``odometry/gps``.

Approximation, stated honestly: loop-closure factors are not rebuilt (their ICP noise
is not published), scan-matching quality never enters (LIO-SAM's own marginal ignores it
too), and the gate is replayed on our copy of the GPS stream, not read from LIO-SAM.
Solved with ISAM2 using QR factorisation: LIO-SAM's constants make Cholesky throw
``IndeterminantLinearSystem`` (§2.5 B). Pure GTSAM + numpy, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from bridge.ros1.lio_sam_gating import GateParams, GpsFactorSpec, GpsGate, GpsSample
from estimation.types import FloatArray

PRIOR_VARIANCES = np.array([1e-2, 1e-2, np.pi**2, 1e8, 1e8, 1e8])
BETWEEN_VARIANCES = np.array([1e-6, 1e-6, 1e-6, 1e-4, 1e-4, 1e-4])
_TRANSLATION = slice(3, 6)


def _key(index: int) -> int:
    return int(gtsam.symbol("x", index))


def pose3(position: FloatArray, orientation_xyzw: FloatArray) -> gtsam.Pose3:
    x, y, z, w = (float(v) for v in orientation_xyzw)
    return gtsam.Pose3(gtsam.Rot3.Quaternion(w, x, y, z), np.asarray(position, dtype=float))


@dataclass(frozen=True)
class ShadowKeyframe:
    stamp: float
    observed: gtsam.Pose3  # the pose LIO-SAM published when the keyframe appeared


class LioSamShadowGraph:
    """LIO-SAM's keyframe graph, rebuilt from its outputs, for marginals."""

    def __init__(self, params: GateParams | None = None) -> None:
        self.gate = GpsGate(params or GateParams())
        isam_params = gtsam.ISAM2Params()
        isam_params.setFactorization("QR")
        self._isam = gtsam.ISAM2(isam_params)
        self.keyframes: list[ShadowKeyframe] = []
        self.gps_factors: list[GpsFactorSpec] = []
        self._pose_variance_xy = (float(PRIOR_VARIANCES[3]), float(PRIOR_VARIANCES[4]))

    @property
    def pose_variance_xy(self) -> tuple[float, float]:
        """``poseCovariance(3,3)``, ``(4,4)`` of the latest keyframe (tangent, body axes)."""
        return self._pose_variance_xy

    def push_gps(self, sample: GpsSample) -> None:
        self.gate.push(sample)

    def add_keyframe(self, stamp: float, observed: gtsam.Pose3) -> GpsFactorSpec | None:
        """Add the next keyframe as LIO-SAM's ``saveKeyFramesAndFactor`` does; return its GPS
        factor when the gate admitted one."""
        index = len(self.keyframes)
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        if index == 0:
            noise = gtsam.noiseModel.Diagonal.Variances(PRIOR_VARIANCES)
            graph.add(gtsam.PriorFactorPose3(_key(0), observed, noise))
            initial = observed
        else:
            previous = self.keyframes[-1]
            between = previous.observed.between(observed)
            noise = gtsam.noiseModel.Diagonal.Variances(BETWEEN_VARIANCES)
            graph.add(gtsam.BetweenFactorPose3(_key(index - 1), _key(index), between, noise))
            latest = self._isam.calculateEstimate().atPose3(_key(index - 1))
            initial = latest.compose(between)
        first = self.keyframes[0].observed.translation() if self.keyframes else None
        last = self.keyframes[-1].observed.translation() if self.keyframes else None
        factor = self.gate.at_keyframe(
            stamp, first, last, self._pose_variance_xy, float(initial.translation()[2])
        )
        if factor is not None:
            noise = gtsam.noiseModel.Diagonal.Variances(factor.variances)
            graph.add(gtsam.GPSFactor(_key(index), gtsam.Point3(*factor.position), noise))
            self.gps_factors.append(factor)
        values.insert(_key(index), initial)
        self._isam.update(graph, values)
        if factor is not None:  # LIO-SAM's aLoopIsClosed: extra relinearisation passes
            for _ in range(5):
                self._isam.update()
        self.keyframes.append(ShadowKeyframe(stamp, observed))
        covariance = self._isam.marginalCovariance(_key(index))
        self._pose_variance_xy = (float(covariance[3, 3]), float(covariance[4, 4]))
        return factor

    def estimate(self, index: int) -> gtsam.Pose3:
        return self._isam.calculateEstimate().atPose3(_key(index))

    def world_position_covariance(self, indices: list[int]) -> FloatArray:
        """Joint covariance of the world-frame planar positions of keyframes ``indices``.

        GTSAM's Pose3 tangent translation is in body axes, so each block is rotated:
        ``Σ_ij(world) = R_i Σ_ij(tangent) R_jᵀ``; x, y rows and columns are kept.
        """
        keys = [_key(i) for i in indices]
        unique = list(dict.fromkeys(keys))
        joint = self._isam.jointMarginalCovariance(unique)
        estimate = self._isam.calculateEstimate()
        rotations = {k: estimate.atPose3(k).rotation().matrix() for k in unique}
        n = len(keys)
        out = np.zeros((2 * n, 2 * n))
        for a, ka in enumerate(keys):
            for b, kb in enumerate(keys):
                block = np.asarray(joint.at(ka, kb))[_TRANSLATION, _TRANSLATION]
                world = rotations[ka] @ block @ rotations[kb].T
                out[2 * a : 2 * a + 2, 2 * b : 2 * b + 2] = world[:2, :2]
        return 0.5 * (out + out.T)
