"""Shared GTSAM machinery of the iSAM2 SLAM engines (wheel-GPS, lidar-inertial).

What lives here, and the facts it relies on (reference/platform-notes.md §2,
reference/style-anchors.md "GTSAM Python examples", reference/ddf-math.md §2):

- :class:`IsamGraph` wraps one ``gtsam.ISAM2``. Factors reach it only through
  :class:`UpdateBatch`, and each batch is passed to exactly one ``ISAM2.update`` and
  then cleared, so no factor is ever added twice; it counts factors added/removed.
  Factors may carry a *tag* so that they can be removed later by tag.
- :class:`PoseChain` keeps a stamp-indexed registry of pose nodes (stamp → key) and
  one motion ("odometry") factor per pair of consecutive nodes. A node requested at a
  stamp between two nodes is created by *splitting* the motion between them: the old
  factor is removed and two factors re-integrated from the motion source
  (:class:`RelativeMotion`) are added; nothing is snapped to a nearby keyframe.
- World-position information (a ``PoseFactor``: Λ, η over planar world positions) on
  Pose2/Pose3 keys is a ``gtsam.CustomFactor`` with an exact Jacobian
  (:func:`position_information_factor`). Choice: a custom factor, not a
  ``LinearContainerFactor``, because position is nonlinear in the pose tangent
  (the translation perturbation is rotated by R), so a linear factor frozen at one
  linearization point would be wrong after relinearization.
- Marginals: iSAM2's (joint) tangent-space marginal covariance converted to the
  world-frame position covariance. GTSAM's pose tangent is body-frame: a Pose2
  tangent is (v_x, v_y, ω) and a Pose3 tangent (ω, v), with the world translation
  perturbed by R·v, so the world position Jacobian is [R, 0] (Pose2) and [0, R]
  (Pose3; its first two rows for the planar position).
"""

from __future__ import annotations

import bisect
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import gtsam
import numpy as np
import numpy.typing as npt

from estimation.slam.base import SlamError
from estimation.types import POSITION_DIM, PoseFactor

FloatArray = npt.NDArray[np.float64]
PoseKind = Literal["pose2", "pose3"]
Pose = gtsam.Pose2 | gtsam.Pose3

TANGENT_DIM: dict[str, int] = {"pose2": 3, "pose3": 6}


class InvalidPoseFactorError(SlamError):
    """A ``PoseFactor`` that cannot become a graph factor (shape, NaN, indefinite Λ)."""


def default_isam2_params() -> gtsam.ISAM2Params:
    """The parameters measured in platform-notes §2 (threshold 0.1, relinearize every step)."""
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(0.1)
    params.relinearizeSkip = 1
    return params


# --------------------------------------------------------------------------- graph ledger
@dataclass
class UpdateBatch:
    """New factors, new values and tagged removals for one ``ISAM2.update``."""

    factors: list[gtsam.NonlinearFactor] = field(default_factory=list)
    tags: list[Hashable | None] = field(default_factory=list)
    values: gtsam.Values = field(default_factory=gtsam.Values)
    remove_tags: list[Hashable] = field(default_factory=list)

    def add(self, factor: gtsam.NonlinearFactor, tag: Hashable | None = None) -> None:
        self.factors.append(factor)
        self.tags.append(tag)

    def drop(self, tag: Hashable) -> bool:
        """Withdraw a not yet committed factor by tag; ``False`` if it is not pending."""
        if tag in self.tags:
            i = self.tags.index(tag)
            del self.factors[i]
            del self.tags[i]
            return True
        return False

    @property
    def empty(self) -> bool:
        return not self.factors and not self.remove_tags and self.values.size() == 0


class IsamGraph:
    """One iSAM2 instance fed only by :class:`UpdateBatch` es (each factor passed once)."""

    def __init__(self, params: gtsam.ISAM2Params | None = None) -> None:
        self.isam = gtsam.ISAM2(params if params is not None else default_isam2_params())
        self._index_of_tag: dict[Hashable, int] = {}
        self.factors_added = 0
        self.factors_removed = 0
        self.updates = 0

    def commit(self, batch: UpdateBatch) -> None:
        """Run one ``ISAM2.update`` with the batch's content, then clear the batch."""
        if batch.empty:
            return
        graph = gtsam.NonlinearFactorGraph()
        for factor in batch.factors:
            graph.add(factor)
        remove = [self._index_of_tag.pop(tag) for tag in batch.remove_tags]
        result = self.isam.update(graph, batch.values, remove)
        for tag, index in zip(batch.tags, result.getNewFactorsIndices(), strict=True):
            if tag is not None:
                self._index_of_tag[tag] = int(index)
        self.factors_added += len(batch.factors)
        self.factors_removed += len(remove)
        self.updates += 1
        batch.factors.clear()
        batch.tags.clear()
        batch.remove_tags.clear()
        batch.values = gtsam.Values()

    def has_tag(self, tag: Hashable) -> bool:
        return tag in self._index_of_tag

    @property
    def active_factors(self) -> int:
        """Factors added minus factors removed, by this ledger's count."""
        return self.factors_added - self.factors_removed

    def graph_factor_count(self) -> int:
        """Non-null factors iSAM2 itself holds (should equal :attr:`active_factors`)."""
        return int(self.isam.getFactorsUnsafe().nrFactors())

    def pose(self, key: int, kind: PoseKind, batch: UpdateBatch | None = None) -> Pose:
        """Current estimate of a pose key (looking into an uncommitted batch first)."""
        if batch is not None and batch.values.exists(key):
            return batch.values.atPose2(key) if kind == "pose2" else batch.values.atPose3(key)
        if kind == "pose2":
            return self.isam.calculateEstimatePose2(key)
        return self.isam.calculateEstimatePose3(key)


# --------------------------------------------------------------------------- pose chain
class RelativeMotion(Protocol):
    """A motion source (integrated odometry, IMU) that a :class:`PoseChain` splits."""

    def covers(self, stamp: float) -> bool:
        """Whether motion is known up to ``stamp``."""
        ...

    def relative(self, t0: float, t1: float) -> tuple[Pose, FloatArray]:
        """Motion from ``t0`` to ``t1`` as a pose in the ``t0`` body frame, and its
        covariance in GTSAM's tangent convention for that pose type."""
        ...


class PoseNodeRegistry:
    """Sorted stamps of pose nodes and their GTSAM keys (``symbol(char, index)``)."""

    def __init__(self, symbol_char: str = "x", stamp_tolerance: float = 1e-6) -> None:
        self._char = symbol_char
        self.stamp_tolerance = stamp_tolerance
        self._stamps: list[float] = []
        self._keys: list[int] = []
        self._next_index = 0

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def stamps(self) -> tuple[float, ...]:
        return tuple(self._stamps)

    @property
    def keys(self) -> tuple[int, ...]:
        return tuple(self._keys)

    def find(self, stamp: float) -> tuple[float, int] | None:
        """The node (stamp, key) within ``stamp_tolerance`` of ``stamp``, if any."""
        i = bisect.bisect_left(self._stamps, stamp - self.stamp_tolerance)
        if i < len(self._stamps) and abs(self._stamps[i] - stamp) <= self.stamp_tolerance:
            return self._stamps[i], self._keys[i]
        return None

    def bracket(self, stamp: float) -> tuple[float | None, float | None]:
        """Stamps of the nodes just before and just after ``stamp``."""
        i = bisect.bisect_left(self._stamps, stamp)
        before = self._stamps[i - 1] if i > 0 else None
        after = self._stamps[i] if i < len(self._stamps) else None
        return before, after

    def key(self, stamp: float) -> int:
        found = self.find(stamp)
        if found is None:
            raise SlamError(f"no pose node at stamp {stamp}")
        return found[1]

    def add(self, stamp: float) -> int:
        if self.find(stamp) is not None:
            raise SlamError(f"a pose node already exists at stamp {stamp}")
        key = int(gtsam.symbol(self._char, self._next_index))
        self._next_index += 1
        i = bisect.bisect_left(self._stamps, stamp)
        self._stamps.insert(i, stamp)
        self._keys.insert(i, key)
        return key


def _edge_tag(t0: float, t1: float) -> tuple[str, float, float]:
    return ("motion", t0, t1)


class PoseChain:
    """Pose nodes at stamps, linked by one motion factor per consecutive pair."""

    def __init__(
        self,
        graph: IsamGraph,
        kind: PoseKind,
        motion: RelativeMotion,
        symbol_char: str = "x",
        stamp_tolerance: float = 1e-6,
    ) -> None:
        self.graph = graph
        self.kind: PoseKind = kind
        self.motion = motion
        self.registry = PoseNodeRegistry(symbol_char, stamp_tolerance)
        self.splits = 0

    def start(
        self, stamp: float, pose: Pose, covariance: npt.ArrayLike, batch: UpdateBatch
    ) -> int:
        """Create the first node with a prior (covariance in the tangent convention)."""
        if len(self.registry):
            raise SlamError("the pose chain has already started")
        key = self.registry.add(stamp)
        noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(covariance, dtype=np.float64))
        prior = (
            gtsam.PriorFactorPose2(key, pose, noise)
            if isinstance(pose, gtsam.Pose2)
            else gtsam.PriorFactorPose3(key, pose, noise)
        )
        batch.add(prior, ("prior", stamp))
        batch.values.insert(key, pose)
        return key

    def _motion_factor(self, k0: int, k1: int, t0: float, t1: float) -> gtsam.NonlinearFactor:
        delta, cov = self.motion.relative(t0, t1)
        noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov, dtype=np.float64))
        if isinstance(delta, gtsam.Pose2):
            return gtsam.BetweenFactorPose2(k0, k1, delta, noise)
        return gtsam.BetweenFactorPose3(k0, k1, delta, noise)

    def ensure_node(self, stamp: float, batch: UpdateBatch) -> int:
        """Key of the node at ``stamp``, creating it (appended or split in) if needed."""
        found = self.registry.find(stamp)
        if found is not None:
            return found[1]
        if not len(self.registry):
            raise SlamError("no pose node exists yet")
        if stamp < self.registry.stamps[0]:
            raise SlamError(f"stamp {stamp} is before the first pose ({self.registry.stamps[0]})")
        if not self.motion.covers(stamp):
            raise SlamError(f"no motion data up to stamp {stamp}")
        before, after = self.registry.bracket(stamp)
        assert before is not None
        k0 = self.registry.key(before)
        key = self.registry.add(stamp)
        batch.add(self._motion_factor(k0, key, before, stamp), _edge_tag(before, stamp))
        if after is not None:
            k1 = self.registry.key(after)
            old = _edge_tag(before, after)
            if not batch.drop(old):
                batch.remove_tags.append(old)
            batch.add(self._motion_factor(key, k1, stamp, after), _edge_tag(stamp, after))
            self.splits += 1
        delta, _ = self.motion.relative(before, stamp)
        start = self.graph.pose(k0, self.kind, batch)
        batch.values.insert(key, start.compose(delta))  # type: ignore[arg-type]
        return key


# --------------------------------------------------------------------------- factors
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
) -> gtsam.CustomFactor:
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
    key_list = [int(k) for k in keys]

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> FloatArray:
        p = np.empty(n)
        jac = []
        for i, key in enumerate(key_list):
            p[2 * i : 2 * i + 2], J = _position(values, key, kind)
            jac.append(J)
        if H is not None:
            for i, J in enumerate(jac):
                H[i] = W[:, 2 * i : 2 * i + 2] @ J
        return np.asarray(W @ p - c)

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(int(keep.sum())), key_list, error)


def position_measurement_factor(
    key: int, kind: PoseKind, position: npt.ArrayLike, covariance: npt.ArrayLike
) -> gtsam.CustomFactor:
    """A world XY position measurement z ~ N(p, R) of one pose (GPS in ENU)."""
    R = np.asarray(covariance, dtype=np.float64)
    z = np.asarray(position, dtype=np.float64).reshape(-1)
    try:
        lam = np.linalg.inv(np.linalg.cholesky(R))
    except np.linalg.LinAlgError as exc:
        raise InvalidPoseFactorError("position covariance is not positive definite") from exc
    info = lam.T @ lam
    return position_information_factor([key], kind, info, info @ z)


def yaw_factor(key: int, yaw: float, sigma: float) -> gtsam.CustomFactor:
    """An absolute heading measurement of a Pose2 key (error wrapped to (−π, π])."""
    if not sigma > 0:
        raise InvalidPoseFactorError(f"yaw sigma must be positive, got {sigma}")

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> FloatArray:
        theta = values.atPose2(this.keys()[0]).theta()
        if H is not None:
            H[0] = np.array([[0.0, 0.0, 1.0 / sigma]])
        return np.array([np.arctan2(np.sin(theta - yaw), np.cos(theta - yaw)) / sigma])

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(1), [int(key)], error)


# --------------------------------------------------------------------------- marginals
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
