"""Conservative filtering for heterogeneous DDF (ddf-math §6; Dagan & Ahmed, IROS 2022).

Filtering the past target states out of a robot's joint creates fill-in between its
local variables χ_L (e.g. sensor biases) and the current common targets χ_C; the
heterogeneous rule (paper eq. 4) then wrongly assumes χ_L^i ⊥ χ_L^j | χ_C and becomes
overconfident (check 8). Conservative filtering replaces the true filtered joint Λ_t
by a decoupled, deflated approximation Λ_new ⪯ Λ_t with the true mean:

1. decouple: Λ_s = blkdiag(Λ̄_L, Λ̃_C), the marginals of the filtered joint over the
   local and the current common variables (marginalizing the past first and taking
   marginals of the augmented joint gives the same blocks); inside Λ̃_C the cross
   blocks of common targets whose past states were not adjacent (zero information
   block) are deleted, as ``distributeFactor`` does (§6 step 3);
2. deflate: a Λ_new with Λ_s's block structure and Λ_t − Λ_new ⪰ 0 (per policy, below);
   η_new = Λ_new μ_t keeps the mean.

Two policies for the deflation:

- ``"uniform"`` (the authors' semantics, §6 step 4): one λ = λ_min(Λ_s^{-1/2} Λ_t
  Λ_s^{-1/2}) from ``scipy.linalg.eigh(Λt, Λs)`` on every block; λ ∈ [1/b, 1] for b
  blocks. The robot's channel filters are deflated by the same λ.
- ``"split"`` (ours): the common block by a scalar b (only the common block crosses a
  link, so only b is applied to the channel filters) and the local block by the largest
  matrix b allows, S(b) = Λ_LL − Λ_LC (Λ_CC − bΛ̃_C)⁻¹ Λ_CL (the Schur complement
  condition for Λ_t − blkdiag(D_L, bΛ̃_C) ⪰ 0), instead of a second scalar a on Λ̄_L:
  S(b) ⪰ aΛ̄_L for every feasible a, and S(b) differs from Λ̄_L only in the at most n_C
  local directions coupled to the commons (range of Λ_LC): the other directions keep
  their information. A local target still loses some through a bias it shares with
  the commons. b maximises ``common_weight``·n_C log b + log det S(b),
  searched only where S(b) ≻ 0 (its end found by ``brentq``), so every cost it
  evaluates is finite. The local block is then not a scaled copy of Λ̄_L: a channel
  filter over local variables (the tracking module's SLAM-tracking CF) cannot follow
  it, so the robot node uses ``"uniform"``.

**Windowed (ours, ``hs_cf_window`` in estimation/scenarios/fleet.py).** Keep the past
states of the common targets for up to W − 1 steps (the augmented state of HS-CF: while
the past is kept, prediction creates no fill-in between local and common variables)
and every W steps marginalize them all at once with :func:`conservative_marginalize`
(steps 1 and 2 on the joint with the whole window's past removed). The deflation then
happens once per W steps instead of every step, so the fading memory loses less per
step, at the price of messages over up to W states of each common target. W = 1 is
per-step conservative filtering (equal to 1e-9, tests/estimation/test_fusion_window.py).
Like the authors' method (§6) it is not conservative at every step: Λ_new ⪯ Λ_t holds
against the robot's own joint, which after fusion is itself an approximation. In
conservative_policies.md the worst min eig(P_ddf − P_cent) over the robots' states is
−0.06 to −0.08 at k = 5 for W = 5, last negative at k = 19-24, and −0.04 to −0.05 at
k = 10 for W = 10, last negative at k = 39-53; per-step uniform −0.15 to −0.28 at
k = 1-2, last negative at k = 9-20. The NEES stays under its bound (0 % of steps above,
table below).

Measured (benchmarks/conservative_policies.py → benchmarks/results/conservative_policies.md,
M = 50, N = 100, seed 1): tr P_ddf / tr P_cent of the targets, mean over the last 10
steps and the targets / the worst of those steps and targets (the window's ratio
depends on its phase, worst right after a marginalization), and of the biases S at the
last step; 0 % of steps above the NEES bound in every row but ``no fusion``:

===================  ==================  ==================  ==================  =====
policy               anchor T / worst S  2T_2A T / worst S   5T_3A T / worst S   bytes
===================  ==================  ==================  ==================  =====
uniform (authors')   2.89 / 2.89  10.5   4.89 / 7.34  12.7   3.30 / 4.37  10.7    144
split, weight 1      2.21 / 2.21   9.8   1.81 / 2.50  12.2   2.03 / 3.35  11.3    144
split, weight 3      1.60 / 1.60  16.6   1.47 / 1.65  20.7   2.06 / 3.90  17.8    144
split, weight 10     1.29 / 1.29  23.3   1.33 / 1.42  33.8   2.33 / 4.87  30.9    144
window, W = 2        1.61 / 1.66   6.8   1.44 / 1.77   8.4   1.55 / 2.33   7.7    267
window, W = 5        1.22 / 1.29   3.6   1.19 / 1.35   4.5   1.19 / 1.48   4.2    894
window, W = 10       1.09 / 1.15   2.0   1.09 / 1.19   2.5   1.07 / 1.20   2.4   2791
no fusion            1.27 / 1.27   1.3   1.23 / 1.45   1.3   1.14 / 1.23   1.6    144
===================  ==================  ==================  ==================  =====

(``window`` uses the split policy, weight 1; ``bytes`` per message on average, one run;
``no fusion`` is ``ci_full``, which fuses nothing on these scenarios and is above the
bound at up to 11 % of steps, as an exact filter can be.) The weight only moves the
deflation between commons and biases: with static biases the deflation makes their
information a fading memory (I = a(I + r) has the fixed point ar/(1 − a)), so their
ratio to the centralized estimator, which keeps accumulating, grows with N in every
conservative row. The target maximum of split on 5T_3A (weight 1: 3.35) is the middle
robot's two commons, whose cross block the decoupling deletes (step 1), which bounds b
whatever the local block does. On these scenarios, where every robot measures each of
its targets at every step, no per-step policy beats each robot's own unfused filter:
per-step conservative filtering pays more for consistency than fusion gains. The window
beats it at W = 10 on all three, in the mean and at the worst step, and at W = 5 in the
mean on anchor and 2T_2A only (5T_3A: 1.19 vs 1.14), paying in bandwidth instead.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg
from scipy.optimize import brentq, minimize_scalar
from scipy.sparse.csgraph import connected_components

from estimation.fusion.prediction import add_prediction_factors
from estimation.gaussian import FloatArray, InfoGaussian
from estimation.models import ConstantVelocityModel

DeflationPolicy = Literal["uniform", "split"]


@dataclass(frozen=True)
class ConservativeStep:
    """The result of one conservative prediction of a robot's joint."""

    state: InfoGaussian  #: Λ_new, η_new over the robot's current variables
    cf_scale: float  #: the factor every channel filter of this robot must be deflated by
    #: the factor the local block was deflated by (== cf_scale for "uniform"); None for
    #: "split", whose local block S(b) is not a scaled copy of Λ̄_L, so no other channel
    #: filter over local variables (the SLAM-tracking one) can follow it
    lam_local: float | None
    true_state: InfoGaussian  #: Λ_t, the exactly filtered joint
    approximation: InfoGaussian  #: Λ_s, the decoupled (undeflated) joint


def _block_support(g: InfoGaussian, groups: Sequence[Sequence[str]]) -> np.ndarray:
    """Boolean matrix: does any information entry between groups a and b differ from 0?"""
    members = [list(group) for group in groups]
    idx = g.indices([n for group in members for n in group])
    nz = (g.information[np.ix_(idx, idx)] != 0.0).astype(np.int64)
    sizes = [sum(g.dim_of(n) for n in group) for group in members]
    starts = np.cumsum([0, *sizes])[:-1]
    rows = np.add.reduceat(nz, starts, axis=0)
    return np.add.reduceat(rows, starts, axis=1) > 0


def _decoupled(
    true_state: InfoGaussian, local: list[str], common: list[str], adjacent: np.ndarray
) -> InfoGaussian:
    """Λ_s = blkdiag(Λ̄_L, Λ̃_C) in ``true_state``'s variable order.

    ``adjacent[a, b]`` tells whether the past states of commons a and b shared
    information; cross blocks of non-adjacent commons are deleted (§6 step 3). With
    three or more commons and an adjacency that is not transitive (a-b and b-c, not
    a-c) the deletion can leave Λ̃_C indefinite; then the cross blocks are kept within
    each connected component of the adjacency graph instead (a block diagonal of
    principal blocks of the positive definite Λ̄_C is positive definite).
    """
    lam = np.zeros_like(true_state.information)
    eta = np.zeros(true_state.dim)
    for group in (local, common):
        if not group:
            continue
        m = true_state.marginal(group)
        idx = true_state.indices(group)
        block = m.information.copy()
        if group is common:
            block = _sparsified(block, [true_state.dim_of(n) for n in common], adjacent)
        lam[np.ix_(idx, idx)] = block
        eta[idx] = m.information_vector
    return InfoGaussian(true_state.blocks, lam, eta)


def _sparsified(block: FloatArray, dims: list[int], adjacent: np.ndarray) -> FloatArray:
    """Λ̄_C with the cross blocks of non-adjacent commons deleted (see :func:`_decoupled`)."""
    for pattern in (adjacent, _components(adjacent)):
        keep = np.repeat(np.repeat(pattern, dims, axis=0), dims, axis=1)
        out = np.where(keep, block, 0.0)
        try:
            np.linalg.cholesky(out)
        except np.linalg.LinAlgError:
            continue
        return out
    raise np.linalg.LinAlgError("the common marginal is not positive definite")


def _components(adjacent: np.ndarray) -> np.ndarray:
    """Whether two commons are in the same connected component of the adjacency graph."""
    _, labels = connected_components(adjacent, directed=False)
    return labels[:, None] == labels[None, :]


def min_generalized_eigenvalue(lam_t: FloatArray, lam_s: FloatArray) -> float:
    """λ_min of Λ_t v = λ Λ_s v (``scipy.linalg.eigh(Λt, Λs, eigvals_only=True).min()``)."""
    return float(scipy.linalg.eigh(lam_t, lam_s, eigvals_only=True).min())


def _split_blocks(
    lam_t: FloatArray, lam_s: FloatArray, li: np.ndarray, ci: np.ndarray, common_weight: float
) -> tuple[FloatArray, float]:
    """The ``"split"`` deflation: (local block S(b*), common factor b*).

    For a common factor b < b_max = λ_min(Λ_CC, Λ̃_C), Λ_t − blkdiag(D_L, bΛ̃_C) ⪰ 0 holds
    exactly when D_L ⪯ S(b) = Λ_LL − Λ_LC (Λ_CC − bΛ̃_C)⁻¹ Λ_CL (Schur complement of
    the positive definite block Λ_CC − bΛ̃_C), so S(b) is the largest local block that
    b allows in the Loewner order. S(0) = Λ̄_L, and S(b) − Λ̄_L is negative semidefinite
    of rank at most rank(Λ_LC): only the local directions coupled to the commons lose
    information. b* maximises ``common_weight``·n_C log b + log det S(b).
    """
    L_LL = lam_t[np.ix_(li, li)]
    L_LC = lam_t[np.ix_(li, ci)]
    L_CC = lam_t[np.ix_(ci, ci)]
    S_L = lam_s[np.ix_(li, li)]
    S_C = lam_s[np.ix_(ci, ci)]
    b_max = min(1.0, min_generalized_eigenvalue(L_CC, S_C))

    def local_block(b: float) -> FloatArray:
        schur = L_LL - L_LC @ np.linalg.solve(L_CC - b * S_C, L_LC.T)
        return 0.5 * (schur + schur.T)

    def a_max(b: float) -> float:
        """The largest a with aΛ̄_L ⪯ S(b): S(b) ≻ 0 exactly while it is positive."""
        return min_generalized_eigenvalue(local_block(b), S_L)

    # a_max(0) = 1 and a_max decreases in b: search only where S(b) ≻ 0, so that every
    # cost evaluation is finite (an infinite cost breaks the bounded search's parabola step)
    b_hi = b_max * (1 - 1e-9)
    if a_max(b_hi) <= 0.0:
        b_hi = float(brentq(a_max, 0.0, b_hi, xtol=1e-12 * b_max)) * (1 - 1e-6)

    def cost(b: float) -> float:
        return -(common_weight * ci.size * np.log(b) + np.linalg.slogdet(local_block(b))[1])

    res = minimize_scalar(
        cost,
        bounds=(1e-3 * b_hi, b_hi),
        method="bounded",
        options={"xatol": 1e-6},
    )
    b = float(res.x)
    # stay strictly inside the feasible set despite rounding: S(b) itself is on its edge
    return local_block(b) * (1 - 1e-9), b


def conservative_predict(
    joint: InfoGaussian,
    targets: Sequence[str],
    model: ConstantVelocityModel,
    common: Collection[str],
    *,
    policy: DeflationPolicy = "uniform",
    common_weight: float = 1.0,
) -> ConservativeStep:
    """Predict ``targets`` with conservative filtering (§6); ``joint`` is untouched.

    ``common`` are the robot's variables that some other robot also holds (derived from
    the variable sets, never hand-tagged, §13); all others are local.
    """
    augmented, scratch = add_prediction_factors(joint, targets, model)
    true_state = augmented.marginalize(list(targets)).rename({scratch[t]: t for t in targets})
    commons = [n for n in true_state.names if n in set(common)]
    adjacent = _block_support(joint, [[c] for c in commons])
    return _decouple_and_deflate(true_state, commons, adjacent, policy, common_weight)


def conservative_marginalize(
    joint: InfoGaussian,
    history: Mapping[str, str],
    common: Collection[str],
    *,
    policy: DeflationPolicy = "uniform",
    common_weight: float = 1.0,
) -> ConservativeStep:
    """Marginalize the past states ``history`` (past name → the current variable it is
    a past state of) out of ``joint`` conservatively: the windowed mode's step (module
    docstring). Two commons are adjacent when any of their states, past or current,
    share an information entry. With only the newest past state of each target this is
    exactly :func:`conservative_predict` on the joint before that prediction.
    """
    true_state = joint.marginalize(list(history))
    commons = [n for n in true_state.names if n in set(common)]
    groups = [[c, *(p for p, now in history.items() if now == c)] for c in commons]
    adjacent = _block_support(joint, groups)
    return _decouple_and_deflate(true_state, commons, adjacent, policy, common_weight)


def _decouple_and_deflate(
    true_state: InfoGaussian,
    commons: list[str],
    adjacent: np.ndarray,
    policy: DeflationPolicy,
    common_weight: float,
) -> ConservativeStep:
    """Steps 1 and 2 of the module docstring on the exactly filtered joint Λ_t."""
    local = [n for n in true_state.names if n not in set(commons)]
    approx = _decoupled(true_state, local, commons, adjacent)
    lam_t, lam_s = true_state.information, approx.information
    li, ci = true_state.indices(local), true_state.indices(commons)
    lam_new = lam_s.copy()
    local_factor: float | None
    if not local or not commons:
        b = 1.0
        if commons and len(commons) > 1:
            b = min(1.0, min_generalized_eigenvalue(lam_t, lam_s))
        lam_new *= b
        local_factor = b
    elif policy == "uniform":
        b = min(1.0, min_generalized_eigenvalue(lam_t, lam_s))
        lam_new *= b
        local_factor = b
    elif policy == "split":
        local_block, b = _split_blocks(lam_t, lam_s, li, ci, common_weight)
        lam_new[np.ix_(li, li)] = local_block
        lam_new[np.ix_(ci, ci)] *= b
        local_factor = None
    else:
        raise ValueError(f"unknown deflation policy {policy!r}")
    eta_new = lam_new @ true_state.mean()
    state = InfoGaussian(true_state.blocks, lam_new, eta_new)
    return ConservativeStep(state, b, local_factor, true_state, approx)
