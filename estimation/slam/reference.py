"""The centralized nonlinear reference: one batch GTSAM problem over the whole fleet.

The yardstick for the field runs (issue 4; DESIGN.md §4 names ``estimation/
centralized.py`` as the linear yardstick, this is its nonlinear counterpart). One
``NonlinearFactorGraph`` holds

- every robot's SLAM factors as its engine holds them (``export_graph``: IMU,
  registration, wheel, GPS, prior and pose factors), each robot's keys moved to its
  own namespace (key + (robot index + 1)·2⁴⁸; GTSAM factors by ``rekey``, custom
  ones by ``RekeyableFactor.rekeyed``);
- targets as constant-velocity states [X, Ẋ, Y, Ẏ] on the tracking grid k·dt
  (paper eq. 8): a prediction factor x_{k+1} = F x_k + w, w ~ N(0, q I₄) per step and a
  weak prior on the first state (mean from the first detection);
- every detection (paper eq. 9) z = p_r(t) − H F(τ) x_k + v, v ~ N(0, R), against the
  robot's planar world position p_r at the detection stamp t (a pose node there,
  created by the engine by splitting, not snapped) and the target state at the grid
  point k ≤ t, propagated noise-free over τ = t − k·dt.

It is solved by Gauss-Newton from the engines' estimates (:func:`gauss_newton`), and
``SparseMarginals`` gives target and robot-position covariances (world frame, via
``position_factors.position_covariance``). Factors enter as the engine holds them,
i.e. with its ``noise_inflation`` applied to its own factors (pose factors at face value).

How field runs compare against it: after a run, each robot's engine state is exported
at its detection stamps and solved here with all detections; the decentralized
(DDF) target estimates of every robot are then scored against this solution (RMSE of
position, NEES with this covariance as the reference spread) as well as against
truth in emulation, where truth exists.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from estimation.slam.base import SlamError
from estimation.slam.gtsam_support import FloatArray, PoseKind, SlamGraphExport
from estimation.slam.position_factors import (
    RekeyableFactor,
    position_covariance,
    position_jacobian,
)
from estimation.types import TargetDetection

ROBOT_KEY_SHIFT = 48
H_POS = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class TargetModel:
    """Paper eq. 8 on a grid of ``dt`` with process noise ``q I₄``, and the first-state prior."""

    dt: float = 1.0
    q: float = 0.08
    prior_position_sigma: float = 10.0
    prior_velocity_sigma: float = 1.0

    def transition(self, tau: float) -> FloatArray:
        return np.array([[1, tau, 0, 0], [0, 1, 0, 0], [0, 0, 1, tau], [0, 0, 0, 1]], float)


@dataclass(frozen=True)
class RobotInput:
    """One robot: its engine's exported graph (nodes at the detection stamps) and detections."""

    robot_id: str
    graph: SlamGraphExport
    detections: Sequence[TargetDetection]


@dataclass(frozen=True)
class ReferenceSolution:
    """Target states on the grid (mean, covariance) and robot positions at detection stamps."""

    target_times: dict[str, FloatArray]
    target_means: dict[str, FloatArray]  # (K, 4)
    target_covariances: dict[str, FloatArray]  # (K, 4, 4)
    robot_positions: dict[str, dict[float, tuple[FloatArray, FloatArray]]]
    initial_error: float
    final_error: float


def _copy_value(src: gtsam.Values, key: int, kind: str, dst: gtsam.Values, new: int) -> None:
    getter: Callable[[int], Any] = {
        "pose2": src.atPose2, "pose3": src.atPose3, "vector": src.atVector,
        "bias": src.atConstantBias,
    }[kind]  # fmt: skip
    dst.insert(new, getter(key))


def _planar(values: gtsam.Values, key: int, kind: PoseKind) -> tuple[FloatArray, FloatArray]:
    """World XY of a pose key and its Jacobian wrt the pose tangent."""
    pose = values.atPose2(key) if kind == "pose2" else values.atPose3(key)
    return np.asarray(pose.translation())[:2], position_jacobian(pose)


def detection_factor(
    pose_key: int, kind: PoseKind, target_key: int, detection: TargetDetection, F_tau: FloatArray
) -> gtsam.CustomFactor:
    """Paper eq. 9 against the robot pose and the target state at the grid point before."""
    W = np.linalg.inv(np.linalg.cholesky(np.asarray(detection.covariance, float)))
    z = np.asarray(detection.relative_position, float)
    HF = H_POS @ F_tau

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> FloatArray:
        p, J = _planar(values, pose_key, kind)
        x = values.atVector(target_key)
        if H is not None:
            H[0] = W @ J
            H[1] = -W @ HF
        return np.asarray(W @ (p - HF @ x - z))

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(2), [pose_key, target_key], error)


def prediction_factor(k0: int, k1: int, model: TargetModel) -> gtsam.CustomFactor:
    """Paper eq. 8 without input (absorbed by Q): x_{k+1} − F x_k ~ N(0, q I₄)."""
    F = model.transition(model.dt)
    s = 1.0 / math.sqrt(model.q)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> FloatArray:
        if H is not None:
            H[0] = -s * F
            H[1] = s * np.eye(4)
        return np.asarray(s * (values.atVector(k1) - F @ values.atVector(k0)))

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(4), [k0, k1], error)


def gauss_newton(
    graph: gtsam.NonlinearFactorGraph,
    initial: gtsam.Values,
    max_iterations: int = 50,
    rtol: float = 1e-9,
) -> gtsam.Values:
    """Gauss-Newton steps (QR) driven from Python; should a step raise the error, the
    linear system be indeterminate or ``max_iterations`` pass without convergence,
    Levenberg-Marquardt (QR) from the last good point.

    Why not GTSAM's optimizers directly: they call every ``CustomFactor`` (the
    reference's detection and prediction factors) with a *copy* of the whole
    ``Values``, since the Python binding cannot reference the optimizer's C++ object;
    one LM iteration over a 120 s run then takes seconds. ``NonlinearFactorGraph
    .linearize`` called from Python passes the Python-owned ``Values`` by reference
    (0.1 s). In the reference the target part is linear given the poses, so the first
    step solves it and the rest converges in two or three steps."""
    values, error = gtsam.Values(initial), float(graph.error(initial))
    for _ in range(max_iterations):
        try:
            step = values.retract(graph.linearize(values).optimize(gtsam.EliminateQR))
        except RuntimeError:  # indeterminate: LM's damping copes with it
            break
        new_error = float(graph.error(step))
        if not new_error <= error:
            break
        converged = error - new_error <= rtol * max(error, 1.0)
        values, error = step, new_error
        if converged:
            return values
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setLinearSolverType("MULTIFRONTAL_QR")  # see SparseMarginals on Cholesky
    return gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()


class SparseMarginals:
    """Marginal covariances of chosen keys from the sparse information at a solution.

    ``gtsam.Marginals`` factorizes with Cholesky, which reports an indeterminate system
    for lidar-inertial graphs (a split node held by IMU factors only; the engine's
    iSAM2 runs QR for the same reason, inertial_graph.py). Here the whitened Jacobian A
    of the linearized graph gives the sparse information Λ = AᵀA, factorized once by
    sparse LU (SuperLU with partial pivoting) and solved for the columns of the wanted
    keys only: exact, and cheap for the ~10³ variables of a short fleet run. A is read
    as sparse triplets (``GaussianFactorGraph.sparseJacobian_``: 1-based, columns in
    key order, the right-hand side b as the last column), never as a dense matrix.
    """

    def __init__(
        self, graph: gtsam.NonlinearFactorGraph, solution: gtsam.Values, wanted: Sequence[int]
    ) -> None:
        zero = solution.zeroVectors()
        cols: dict[int, slice] = {}
        start = 0
        stored = solution.keys()  # a gtsam KeyVector
        for key in sorted(int(k) for k in stored):
            dim = int(zero.at(key).shape[0])
            cols[key] = slice(start, start + dim)
            start += dim
        rows, columns, values = graph.linearize(solution).sparseJacobian_()
        r, c = rows.astype(np.int64) - 1, columns.astype(np.int64) - 1
        a = c < start  # the last column is b
        As = scipy.sparse.csc_matrix((values[a], (r[a], c[a])), shape=(int(r.max()) + 1, start))
        try:
            lu = scipy.sparse.linalg.splu((As.T @ As).tocsc())
        except RuntimeError as exc:
            raise SlamError(f"the reference problem is rank deficient: {exc}") from exc
        index = np.concatenate([np.arange(start, dtype=int)[cols[int(k)]] for k in wanted])
        rhs = np.zeros((start, index.size))
        rhs[index, np.arange(index.size)] = 1.0
        sol = lu.solve(rhs)
        self._blocks: dict[int, FloatArray] = {}
        offset = 0
        for key in wanted:
            dim = cols[int(key)].stop - cols[int(key)].start
            block = sol[cols[int(key)], offset : offset + dim]
            self._blocks[int(key)] = 0.5 * (block + block.T)
            offset += dim

    def covariance(self, key: int) -> FloatArray:
        return self._blocks[int(key)]


class CentralizedReference:
    """Builds and solves the fleet-wide batch problem (module docstring)."""

    def __init__(self, robots: Sequence[RobotInput], model: TargetModel) -> None:
        if not robots:
            raise SlamError("the reference needs at least one robot")
        self.model = model
        self.graph = gtsam.NonlinearFactorGraph()
        self.initial = gtsam.Values()
        self._robots = list(robots)
        self._pose_kind: dict[str, PoseKind] = {}
        self._pose_key: dict[str, dict[float, int]] = {}
        for index, robot in enumerate(self._robots):
            self._add_robot(index, robot)
        self._grid: dict[str, tuple[int, int]] = {}
        self._target_ids = sorted({d.target_id for r in robots for d in r.detections})
        for t_index, tid in enumerate(self._target_ids):
            self._add_target(t_index, tid)

    def _add_robot(self, index: int, robot: RobotInput) -> None:
        shift = (index + 1) << ROBOT_KEY_SHIFT
        g = robot.graph
        for factor in g.factors:
            old = factor.keys()
            keys = [int(k) + shift for k in old]
            moved = factor.rekeyed(keys) if isinstance(factor, RekeyableFactor) else (
                factor.rekey(keys))
            self.graph.add(moved)
        stored = g.values.keys()
        for key in stored:
            kind = g.value_kinds[chr(gtsam.Symbol(key).chr())]
            _copy_value(g.values, key, kind, self.initial, int(key) + shift)
        self._pose_kind[robot.robot_id] = g.pose_kind
        self._pose_key[robot.robot_id] = {s: k + shift for s, k in g.pose_keys.items()}

    def _target_key(self, t_index: int, k: int) -> int:
        return int(gtsam.symbol("t", t_index * 1_000_000 + k))

    def _add_target(self, t_index: int, tid: str) -> None:
        m = self.model
        seen = sorted(
            ((d, r.robot_id) for r in self._robots for d in r.detections if d.target_id == tid),
            key=lambda item: item[0].stamp,
        )
        grid = [math.floor(d.stamp / m.dt + 1e-9) for d, _ in seen]
        k0, k1 = min(grid), max(grid)
        self._grid[tid] = (k0, k1)
        first, rid = seen[0]
        p_robot, _ = _planar(self.initial, self._key_at(rid, first.stamp), self._pose_kind[rid])
        guess = p_robot - np.asarray(first.relative_position)
        x0 = np.array([guess[0], 0.0, guess[1], 0.0])
        for k in range(k0, k1 + 1):
            self.initial.insert(self._target_key(t_index, k), x0)
            if k > k0:
                self.graph.add(prediction_factor(
                    self._target_key(t_index, k - 1), self._target_key(t_index, k), m))
        sp, sv = m.prior_position_sigma, m.prior_velocity_sigma
        self.graph.add(gtsam.PriorFactorVector(
            self._target_key(t_index, k0), x0, gtsam.noiseModel.Diagonal.Sigmas([sp, sv, sp, sv])))
        for (d, robot_id), k in zip(seen, grid, strict=True):
            self.graph.add(detection_factor(
                self._key_at(robot_id, d.stamp), self._pose_kind[robot_id],
                self._target_key(t_index, k), d, m.transition(d.stamp - k * m.dt)))

    def _key_at(self, robot_id: str, stamp: float) -> int:
        try:
            return self._pose_key[robot_id][float(stamp)]
        except KeyError:
            raise SlamError(f"{robot_id} exported no pose node at stamp {stamp}") from None

    def solve(self, max_iterations: int = 50, *, covariances: bool = True) -> ReferenceSolution:
        """Gauss-Newton from the engines' estimates (:func:`gauss_newton`), then marginals; without
        ``covariances`` (field summaries score means only) every covariance is NaN and
        the marginals, the costly part of a long run, are not computed."""
        result = gauss_newton(self.graph, self.initial, max_iterations)
        wanted = [self._target_key(i, k) for i, tid in enumerate(self._target_ids)
                  for k in range(self._grid[tid][0], self._grid[tid][1] + 1)]
        wanted += [key for by_stamp in self._pose_key.values() for key in by_stamp.values()]
        marginals = SparseMarginals(self.graph, result, wanted) if covariances else None
        times: dict[str, FloatArray] = {}
        means: dict[str, FloatArray] = {}
        covs: dict[str, FloatArray] = {}
        for t_index, tid in enumerate(self._target_ids):
            k0, k1 = self._grid[tid]
            keys = [self._target_key(t_index, k) for k in range(k0, k1 + 1)]
            times[tid] = np.arange(k0, k1 + 1, dtype=np.float64) * float(self.model.dt)
            means[tid] = np.array([result.atVector(k) for k in keys])
            covs[tid] = (
                np.array([marginals.covariance(k) for k in keys])
                if marginals
                else np.full((len(keys), 4, 4), np.nan)
            )
        robots: dict[str, dict[float, tuple[FloatArray, FloatArray]]] = {}
        for rid, by_stamp in self._pose_key.items():
            kind = self._pose_kind[rid]
            robots[rid] = {}
            for stamp, key in by_stamp.items():
                pose = result.atPose2(key) if kind == "pose2" else result.atPose3(key)
                cov = (
                    position_covariance(pose, marginals.covariance(key))
                    if marginals
                    else np.full((2, 2), np.nan)
                )
                robots[rid][stamp] = (np.asarray(pose.translation())[:2], cov)
        return ReferenceSolution(
            times, means, covs, robots, float(self.graph.error(self.initial)),
            float(self.graph.error(result)),
        )
