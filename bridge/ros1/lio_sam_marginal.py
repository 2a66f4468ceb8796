"""Pose marginals at arbitrary stamps from LIO-SAM keyframes (ros-zenoh-integration.md §2.5).

Marginals exist only at keyframes (~1 m / 0.2 rad apart). A stamp between keyframes i
and j is the linear interpolation ``x(s) = (1 - a) x_i + a x_j`` of their world positions,
so its covariance comes from their *joint* marginal, ``A Σ_ij Aᵀ``. Each stamp also gets
one between-factor translation variance (1e-4 m², §2.4) of independent interpolation
noise, which keeps the joint over stamps that share keyframes positive definite. A stamp
after the last keyframe (up to ``max_extrapolation_s``) uses that keyframe's marginal and
LIO-SAM's latest keyframe position. Means are LIO-SAM's own keyframe positions.
"""

from __future__ import annotations

import numpy as np

from bridge.ros1.lio_sam_shadow import BETWEEN_VARIANCES, LioSamShadowGraph
from estimation.slam.base import SlamError
from estimation.types import PoseEstimate, PoseFactor

APPROXIMATION_NOTE = (
    "approximate: LIO-SAM publishes no covariance; joint marginal of a shadow GTSAM graph "
    "with LIO-SAM's constant prior/between noise and its replayed GPS gate; loop closures "
    "and scan-matching quality not modelled"
)


def _bracket(
    stamps: np.ndarray, stamp: float, max_extrapolation_s: float
) -> tuple[int, int, float]:
    if stamp < stamps[0] - 1e-6:
        raise SlamError(f"t={stamp:.3f} is before LIO-SAM's first keyframe t={stamps[0]:.3f}")
    if stamp >= stamps[-1]:
        if stamp - stamps[-1] > max_extrapolation_s:
            raise SlamError(
                f"t={stamp:.3f} is {stamp - stamps[-1]:.2f} s after LIO-SAM's last keyframe "
                f"(limit {max_extrapolation_s} s)"
            )
        last = len(stamps) - 1
        return last, last, 0.0
    j = int(np.searchsorted(stamps, stamp, side="right"))
    i = j - 1
    return i, j, float((stamp - stamps[i]) / (stamps[j] - stamps[i]))


def interpolated_factor(
    shadow: LioSamShadowGraph,
    keyframes: list[PoseEstimate],
    stamps: list[float],
    max_extrapolation_s: float,
) -> PoseFactor:
    """The joint marginal over planar positions at ``stamps`` in information form."""
    count = min(len(keyframes), len(shadow.keyframes))
    if count == 0:
        raise SlamError("LIO-SAM has published no keyframe yet")
    if not stamps:
        raise SlamError("pose_marginal needs at least one stamp")
    kf_stamps = np.array([k.stamp for k in keyframes[:count]])
    brackets = [_bracket(kf_stamps, s, max_extrapolation_s) for s in stamps]
    used = sorted({i for i, j, _ in brackets} | {j for i, j, _ in brackets})
    column = {k: n for n, k in enumerate(used)}
    sigma_keys = shadow.world_position_covariance(used)
    A = np.zeros((2 * len(stamps), 2 * len(used)))
    mean = np.zeros(2 * len(stamps))
    for row, (i, j, a) in enumerate(brackets):
        for k, weight in ((i, 1.0 - a), (j, a)):
            A[2 * row : 2 * row + 2, 2 * column[k] : 2 * column[k] + 2] += weight * np.eye(2)
            mean[2 * row : 2 * row + 2] += weight * keyframes[k].position[:2]
    sigma = A @ sigma_keys @ A.T + float(BETWEEN_VARIANCES[3]) * np.eye(2 * len(stamps))
    information = np.linalg.inv(0.5 * (sigma + sigma.T))
    information = 0.5 * (information + information.T)
    return PoseFactor(
        stamps=tuple(stamps),
        information=information,
        information_vector=information @ mean,
        metadata={
            "engine": "lio_sam",
            "covariance": APPROXIMATION_NOTE,
            "keyframes": ",".join(str(k) for k in used),
            "gps_factors": str(len(shadow.gps_factors)),
        },
    )
