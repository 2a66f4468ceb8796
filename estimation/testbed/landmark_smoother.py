"""A batch information smoother over all positions and landmarks (linear testbed).

One of the two linear reference engines (DESIGN.md §4). It keeps every factor it
was given — start prior, odometry edges, landmark observations (landmark minus
robot position), pose factors from the tracking module — and solves the whole
graph in information form: the joint is the sum of the factors (ddf-math §2) and
``pose_marginal`` is its Schur marginal over the requested positions. Nothing is
ever marginalized, so every answer is the exact smoothing posterior. GPS-like
fixes are not used (``ingest`` returns ``False``): that is the other engine's job.

Pose variables are ``"x@<ns>"`` (integer nanoseconds), landmarks ``"m/<id>"``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from estimation.gaussian import FloatArray, InfoGaussian, NotPositiveDefiniteError
from estimation.models import POSITION_DIM, linear_measurement_factor, position_fix_factor
from estimation.slam.base import SlamEngine, SlamError
from estimation.slam.pose_covariance import planar_position_covariance
from estimation.slam.pose_factors import (
    PoseFactorLedger,
    check_pose_factor,
    from_gaussian,
    pose_name,
    stamp_ns,
    to_gaussian,
    unique_stamps,
)
from estimation.testbed.measurements import LandmarkObservation, OdometryStep, PositionFix
from estimation.testbed.odometry import (
    OdometryChain,
    OdometryEdge,
    position_covariance_at,
    seconds,
)
from estimation.types import PoseEstimate, PoseFactor

IDENTITY_XYZW = np.array([0.0, 0.0, 0.0, 1.0])


def landmark_name(landmark_id: str) -> str:
    return f"m/{landmark_id}"


def make_estimate(
    stamp: float, xy: FloatArray, position_covariance: FloatArray | None = None
) -> PoseEstimate:
    """A planar testbed position as a ``PoseEstimate`` (z = 0, identity orientation);
    the covariance has the 2x2 position block, everything else unobserved
    (``pose_covariance.planar_position_covariance``)."""
    position = np.array([xy[0], xy[1], 0.0])
    position.setflags(write=False)
    cov = None if position_covariance is None else planar_position_covariance(position_covariance)
    return PoseEstimate(stamp, position, IDENTITY_XYZW.copy(), cov)


class LandmarkSmoother(SlamEngine):
    """Full-history linear smoother: odometry + landmarks + tracking pose factors."""

    name = "landmark_smoother"

    def __init__(self, prior: PositionFix) -> None:
        first = stamp_ns(prior.stamp)
        self._chain = OdometryChain(first)
        self._factors: dict[int, InfoGaussian] = {}
        self._edge_factor: dict[int, int] = {}  # edge start ns -> factor id
        self._next_id = 0
        self._landmarks: set[str] = set()
        self._ledger = PoseFactorLedger()
        self._joint: InfoGaussian | None = None
        self._mean: dict[str, FloatArray] | None = None
        self._add(position_fix_factor(pose_name("", first), prior.position, prior.covariance))

    # ------------------------------------------------------------------ graph edits
    def _add(self, factor: InfoGaussian) -> int:
        fid = self._next_id
        self._next_id += 1
        self._factors[fid] = factor
        self._joint = None
        self._mean = None
        return fid

    def _add_edge(self, edge: OdometryEdge) -> None:
        self._edge_factor[edge.start_ns] = self._add(edge.factor())

    def _ensure_node(self, ns: int) -> str:
        inserted = self._chain.insert(ns)
        if inserted is not None:
            old, first, second = inserted
            del self._factors[self._edge_factor.pop(old.start_ns)]
            self._add_edge(first)
            self._add_edge(second)
        return pose_name("", ns)

    def _check_servable(self, keys: Sequence[int]) -> None:
        for ns in keys:
            self._chain.edge_around(ns)  # raises SlamError outside the chain

    # ------------------------------------------------------------------ SlamEngine
    def ingest(self, measurement: Any) -> bool:
        if isinstance(measurement, OdometryStep):
            edge = OdometryEdge.from_step(measurement)
            self._chain.append(edge)
            self._add_edge(edge)
            return True
        if isinstance(measurement, LandmarkObservation):
            ns = stamp_ns(measurement.stamp)
            self._check_servable([ns])
            x = self._ensure_node(ns)
            m = landmark_name(measurement.landmark_id)
            eye = np.eye(POSITION_DIM)
            self._add(
                linear_measurement_factor(
                    [(m, eye), (x, -eye)], measurement.relative_position, measurement.covariance
                )
            )
            self._landmarks.add(m)
            return True
        return False

    def pose_marginal(self, stamps: Sequence[float]) -> PoseFactor:
        keys = unique_stamps(stamps)
        self._check_servable(keys)
        names = [self._ensure_node(ns) for ns in keys]
        marginal = self._solve().marginal(names)
        return from_gaussian(marginal, names, stamps, {"engine": self.name})

    def add_pose_factor(self, factor: PoseFactor) -> None:
        self._ledger.check_new(factor)
        keys = check_pose_factor(factor)
        self._check_servable(keys)
        names = [self._ensure_node(ns) for ns in keys]
        self._add(to_gaussian(factor, names))
        self._ledger.record(factor)

    def horizon(self) -> float:
        """The newest odometry node (stamps past it are refused; it starts at the prior)."""
        return seconds(self._chain.last)

    def pose(self, stamp: float) -> PoseEstimate:
        """Posterior mean and covariance at ``stamp`` (read-only: no node is inserted;
        both equal what ``pose_marginal`` reports, odometry.position_covariance_at)."""
        ns = stamp_ns(stamp)
        bracket = self._chain.neighbours(ns)
        mean = self._means()
        cov = position_covariance_at(self._solve(), self._chain, ns)
        if bracket is None:
            return make_estimate(stamp, mean[pose_name("", ns)], cov)
        # A node at ns would hang on the two split edges only: its mean is the
        # linear interpolation of its neighbours' means (module doc of odometry.py).
        a, b = bracket
        alpha = (ns - a) / (b - a)
        xy = (1.0 - alpha) * mean[pose_name("", a)] + alpha * mean[pose_name("", b)]
        return make_estimate(stamp, xy, cov)

    def trajectory(self) -> list[PoseEstimate]:
        mean = self._means()
        return [make_estimate(seconds(ns), mean[pose_name("", ns)]) for ns in self._chain.nodes]

    def health(self) -> dict[str, float | int | str]:
        return {
            "engine": self.name,
            "pose_nodes": len(self._chain.nodes),
            "landmarks": len(self._landmarks),
            "factors": len(self._factors),
            "pose_factors": len(self._ledger),
        }

    # ------------------------------------------------------------------ solving
    def joint(self) -> InfoGaussian:
        """The full posterior over positions and landmarks (information form)."""
        return self._solve()

    def _solve(self) -> InfoGaussian:
        """Assemble Λ = Σ EΛ_fEᵀ, η = Σ Eη_f over all factors in one dense pass."""
        if self._joint is None:
            names = [pose_name("", ns) for ns in self._chain.nodes] + sorted(self._landmarks)
            offset = {n: POSITION_DIM * i for i, n in enumerate(names)}
            lam = np.zeros((len(offset) * POSITION_DIM,) * 2)
            eta = np.zeros(len(offset) * POSITION_DIM)
            for factor in self._factors.values():
                idx = np.concatenate(
                    [np.arange(offset[n], offset[n] + POSITION_DIM) for n in factor.names]
                )
                lam[np.ix_(idx, idx)] += factor.information
                eta[idx] += factor.information_vector
            self._joint = InfoGaussian([(n, POSITION_DIM) for n in names], lam, eta)
        return self._joint

    def _means(self) -> dict[str, FloatArray]:
        if self._mean is None:
            joint = self._solve()
            try:
                mu = joint.mean()
            except NotPositiveDefiniteError as exc:
                raise SlamError(f"{self.name}: the graph is not observable ({exc})") from exc
            self._mean = {n: mu[joint.indices([n])] for n in joint.names}
        return self._mean
