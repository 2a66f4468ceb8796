"""World-position factors on pose keys and world-frame position marginals.

- World-position information (a ``PoseFactor``: Λ, η over planar world positions) on
  Pose2/Pose3 keys is a ``gtsam.CustomFactor`` with an exact Jacobian
  (:func:`position_information_factor`). Choice: a custom factor, not a
  ``LinearContainerFactor``, because position is nonlinear in the pose tangent
  (the translation perturbation is rotated by R), so a linear factor frozen at one
  linearization point would be wrong after relinearization. Its cost: inside iSAM2
  every call of a Python factor gets a copy of the whole ``Values`` (the binding
  cannot reference the C++ object), O(variables) per relinearization.
- GPS fixes and headings, which touch one pose, are native GTSAM factors
  (:func:`position_measurement_factor`, :func:`yaw_factor`) for that reason.
- Marginals: iSAM2's (joint) tangent-space marginal covariance converted to the
  world-frame position covariance. GTSAM's pose tangent is body-frame: a Pose2
  tangent is (v_x, v_y, ω) and a Pose3 tangent (ω, v), with the world translation
  perturbed by R·v, so the world position Jacobian is [R, 0] (Pose2) and [0, R]
  (Pose3; its first two rows for the planar position). reference/ddf-math.md §2 for
  the canonical form.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gtsam
import numpy as np
import numpy.typing as npt

from estimation.slam.base import SlamError
from estimation.slam.gtsam_support import (
    FloatArray,
    InvalidPoseFactorError,
    IsamGraph,
    Pose,
    PoseKind,
)
from estimation.types import POSITION_DIM, GpsFix, PoseFactor

VERTICAL_SIGMA_SCALE = 1e4  # a GPS factor's height sigma / its horizontal one

ErrorFn = Callable[[gtsam.CustomFactor, gtsam.Values, "list | None"], FloatArray]
ErrorMaker = Callable[[list[int]], ErrorFn]


def position_jacobian(pose: Pose) -> FloatArray:
    """d(world XY)/d(tangent) at ``pose``: [R, 0] for Pose2, [0, R][:2] for Pose3."""
    if isinstance(pose, gtsam.Pose2):
        return np.hstack([pose.rotation().matrix(), np.zeros((2, 1))])
    return np.hstack([np.zeros((3, 3)), pose.rotation().matrix()])[:POSITION_DIM]


def _position(values: gtsam.Values, key: int, kind: PoseKind) -> tuple[FloatArray, FloatArray]:
    pose = values.atPose2(key) if kind == "pose2" else values.atPose3(key)
    return np.asarray(pose.translation())[:POSITION_DIM], position_jacobian(pose)


def position_information_factor(
    keys: Sequence[int],
    kind: PoseKind,
    information: npt.ArrayLike,
    information_vector: npt.ArrayLike,
    rank_rtol: float = 1e-10,
) -> RekeyableFactor:
    """A factor ∝ exp(−½ pᵀΛp + ηᵀp) over the stacked world XY positions p of ``keys``.

    With Λ = V S Vᵀ (eigenvalues below ``rank_rtol``·max dropped, so a PSD, rank
    deficient Λ is fine), the whitened error is r = S^½ Vᵀ p − S^-½ Vᵀ η, whose
    squared norm equals pᵀΛp − 2ηᵀp up to a constant. The component of η outside
    the range of Λ carries no information and is ignored.
    """
    lam = np.asarray(information, dtype=np.float64)
    eta = np.asarray(information_vector, dtype=np.float64).reshape(-1)
    n = POSITION_DIM * len(keys)
    if lam.shape != (n, n) or eta.shape != (n,):
        raise InvalidPoseFactorError(f"information {lam.shape}/{eta.shape} do not match {n}")
    if not (np.all(np.isfinite(lam)) and np.all(np.isfinite(eta))):
        raise InvalidPoseFactorError("pose factor has non-finite entries")
    if not np.allclose(lam, lam.T, atol=1e-9 * max(1.0, float(np.abs(lam).max()))):
        raise InvalidPoseFactorError("pose factor information is not symmetric")
    if len(set(keys)) != len(keys):
        raise InvalidPoseFactorError("pose factor names a pose twice")
    s, v = np.linalg.eigh(0.5 * (lam + lam.T))
    top = max(float(s.max()), 0.0)
    if s.min() < -rank_rtol * max(top, 1.0):
        raise InvalidPoseFactorError(f"pose factor information is indefinite ({s.min():.3e})")
    keep = s > rank_rtol * top if top > 0 else np.zeros_like(s, dtype=bool)
    if not np.any(keep):
        raise InvalidPoseFactorError("pose factor carries no information")
    root = np.sqrt(s[keep])
    W = root[:, None] * v[:, keep].T
    c = (v[:, keep].T @ eta) / root
    return RekeyableFactor(
        [int(k) for k in keys], lambda ks: _position_error(ks, kind, W, c), int(keep.sum())
    )


class RekeyableFactor(gtsam.CustomFactor):
    """A ``CustomFactor`` that can be rebuilt on other keys (GTSAM cannot clone a
    CustomFactor, so ``rekey`` fails on it); the centralized reference
    (estimation/slam/reference.py) moves every robot's factors into one graph with it.

    ``make_error(keys)`` returns the error callback for a key list; the noise model is
    unit (the callback returns whitened errors).
    """

    def __init__(self, keys: Sequence[int], make_error: ErrorMaker, dim: int) -> None:
        self._make_error, self._dim = make_error, dim
        super().__init__(gtsam.noiseModel.Unit.Create(dim), list(keys), make_error(list(keys)))

    def rekeyed(self, keys: Sequence[int]) -> RekeyableFactor:
        return RekeyableFactor(keys, self._make_error, self._dim)


def _position_error(keys: list[int], kind: PoseKind, W: FloatArray, c: FloatArray) -> ErrorFn:
    n = POSITION_DIM * len(keys)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> FloatArray:
        p = np.empty(n)
        jac = []
        for i, key in enumerate(keys):
            p[2 * i : 2 * i + 2], J = _position(values, key, kind)
            jac.append(J)
        if H is not None:
            for i, J in enumerate(jac):
                H[i] = W[:, 2 * i : 2 * i + 2] @ J
        return np.asarray(W @ p - c)

    return error


def position_measurement_factor(
    key: int, kind: PoseKind, position: npt.ArrayLike, covariance: npt.ArrayLike
) -> gtsam.NonlinearFactor:
    """A world XY position measurement z ~ N(p, R) of one pose (GPS in ENU).

    A native ``PoseTranslationPrior2D/3D`` (error: world translation − z, Jacobian
    [R, 0] / [0, R] as in :func:`position_jacobian`), not a ``CustomFactor``: inside
    iSAM2 every call of a Python factor copies the whole ``Values`` (the binding cannot
    reference the C++ object), so a custom GPS factor costs O(variables) per
    relinearization. On a Pose3 the height gets a standard deviation
    ``VERTICAL_SIGMA_SCALE`` times the largest horizontal one: no usable information.
    """
    R = np.asarray(covariance, dtype=np.float64)
    z = np.asarray(position, dtype=np.float64).reshape(-1)
    if R.shape != (POSITION_DIM, POSITION_DIM) or z.shape != (POSITION_DIM,):
        raise InvalidPoseFactorError(f"position {z.shape} / covariance {R.shape} are not 2-D")
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(z))):
        raise InvalidPoseFactorError("position measurement has non-finite entries")
    try:
        np.linalg.cholesky(R)
    except np.linalg.LinAlgError as exc:
        raise InvalidPoseFactorError("position covariance is not positive definite") from exc
    if kind == "pose2":
        return gtsam.PoseTranslationPrior2D(
            int(key), z, gtsam.noiseModel.Gaussian.Covariance(0.5 * (R + R.T)))
    vertical = VERTICAL_SIGMA_SCALE**2 * float(np.linalg.eigvalsh(R).max())
    R3 = np.zeros((3, 3))
    R3[:2, :2], R3[2, 2] = 0.5 * (R + R.T), vertical
    return gtsam.PoseTranslationPrior3D(
        int(key), np.array([z[0], z[1], 0.0]), gtsam.noiseModel.Gaussian.Covariance(R3))


def yaw_factor(key: int, yaw: float, sigma: float) -> gtsam.NonlinearFactor:
    """An absolute heading measurement of a Pose2 key: a native ``PoseRotationPrior2D``
    (error: the heading difference wrapped to (−π, π], over ``sigma``)."""
    if not sigma > 0:
        raise InvalidPoseFactorError(f"yaw sigma must be positive, got {sigma}")
    return gtsam.PoseRotationPrior2D(
        int(key), gtsam.Rot2(float(yaw)), gtsam.noiseModel.Isotropic.Sigma(1, float(sigma)))


def position_covariance(pose: Pose, tangent_covariance: npt.ArrayLike) -> FloatArray:
    """World XY covariance J Σ Jᵀ of one pose from its tangent-space covariance."""
    J = position_jacobian(pose)
    return np.asarray(J @ np.asarray(tangent_covariance, dtype=np.float64) @ J.T)


def joint_position_marginal(
    graph: IsamGraph, keys: Sequence[int], kind: PoseKind
) -> tuple[FloatArray, FloatArray]:
    """Mean (2n) and joint covariance (2n x 2n) of the world XY positions at ``keys``.

    One key uses ``ISAM2.marginalCovariance``; several keys use
    ``ISAM2.jointMarginalCovariance`` and read its blocks by key (the order of its
    full matrix is not relied upon).
    """
    keys = [int(k) for k in keys]
    if len(set(keys)) != len(keys):
        raise SlamError("joint marginal requested over a repeated pose")
    n = len(keys)
    poses = [graph.pose(k, kind) for k in keys]
    jacobians = [position_jacobian(p) for p in poses]
    cov = np.zeros((POSITION_DIM * n, POSITION_DIM * n))
    if n == 1:
        blocks = {(0, 0): graph.isam.marginalCovariance(keys[0])}
    else:
        joint = graph.isam.jointMarginalCovariance(keys)
        blocks = {(i, j): joint.at(keys[i], keys[j]) for i in range(n) for j in range(i, n)}
    for (i, j), block in blocks.items():
        c = jacobians[i] @ np.asarray(block) @ jacobians[j].T
        cov[2 * i : 2 * i + 2, 2 * j : 2 * j + 2] = c
        cov[2 * j : 2 * j + 2, 2 * i : 2 * i + 2] = c.T
    mean = np.concatenate([np.asarray(p.translation())[:POSITION_DIM] for p in poses])
    return mean, 0.5 * (cov + cov.T)


def pose_factor_from_moments(
    stamps: Sequence[float],
    mean: npt.ArrayLike,
    covariance: npt.ArrayLike,
    metadata: dict[str, str] | None = None,
) -> PoseFactor:
    """Λ = P⁻¹, η = Λ μ over positions at ``stamps`` (ddf-math.md §2 canonical form)."""
    P = np.asarray(covariance, dtype=np.float64)
    try:
        inv_chol = np.linalg.inv(np.linalg.cholesky(P))
    except np.linalg.LinAlgError as exc:
        raise SlamError("position marginal covariance is not positive definite") from exc
    lam = inv_chol.T @ inv_chol
    lam = 0.5 * (lam + lam.T)
    eta = lam @ np.asarray(mean, dtype=np.float64)
    lam.setflags(write=False)
    eta.setflags(write=False)
    return PoseFactor(tuple(float(s) for s in stamps), lam, eta, dict(metadata or {}))


#: What ``pose_marginal``'s covariance is, for ``PoseFactor.metadata["covariance"]``.
MARGINAL_DESCRIPTION = (
    "iSAM2 joint marginal of world XY, linearized at the estimate; the engine's own factors "
    "with covariances x noise_inflation, pose factors at face value; not scaled afterwards"
)


def marginal_metadata(engine: str, noise_inflation: float) -> dict[str, str]:
    """``PoseFactor.metadata`` of an engine's ``pose_marginal`` reply (what it holds)."""
    return {
        "engine": engine,
        "covariance": MARGINAL_DESCRIPTION,
        "noise_inflation": f"{noise_inflation:g}",
    }


def gps_horizontal_covariance(fix: GpsFix) -> FloatArray | None:
    """The 2x2 ENU horizontal covariance of a 3-D fix with finite values and a PD
    horizontal block (symmetrized), else ``None`` (the fix is unusable)."""
    R = np.asarray(fix.position_covariance, dtype=float)
    geo = [fix.latitude_deg, fix.longitude_deg, fix.altitude_m, fix.stamp]
    if fix.fix_type < 3 or R.shape != (3, 3) or not np.all(np.isfinite(geo)):
        return None
    Rh = 0.5 * (R[:2, :2] + R[:2, :2].T)
    if not np.all(np.isfinite(Rh)) or np.linalg.eigvalsh(Rh).min() <= 0.0:
        return None
    return Rh
