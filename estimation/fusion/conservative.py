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
2. deflate: Λ_new = D Λ_s D with a scalar per block, chosen so that Λ_t − Λ_new ⪰ 0;
   η_new = Λ_new μ_t keeps the mean.

Two policies for the deflation:

- ``"uniform"`` (the authors' semantics, §6 step 4): one λ = λ_min(Λ_s^{-1/2} Λ_t
  Λ_s^{-1/2}) from ``scipy.linalg.eigh(Λt, Λs)`` on every block; λ ∈ [1/b, 1] for b
  blocks. The robot's channel filters are deflated by the same λ.
- ``"split"`` (ours): local block by a, common block by b, on the feasibility frontier
  a_max(b) = λ_min(Λ_LL − Λ_LC (Λ_CC − bΛ̃_C)⁻¹ Λ_CL, Λ̄_L), with b chosen to maximise
  ``common_weight``·n_C log b + n_L log a (a weighted log-det of the kept information).
  Only the common block crosses a link, so only b is applied to the channel filters.
  The search runs only where a_max(b) > 0 (found by ``brentq``), so every cost it
  evaluates is finite.

Measured (anchor, M = 50, N = 100, seed 1; tr P_ddf / tr P_cent at k = 59, targets T /
biases S; 0 % of steps above the NEES bound in every case):

==================  ======  ======  =========
policy              T       S       mean NEES
==================  ======  ======  =========
uniform             2.99    —       3.90
split, weight 0.3   3.33    4.38    3.78
split, weight 1     2.65    11.5    3.96
split, weight 3     2.03    24.2    4.40
split, weight 10    1.49    36.6    5.03
==================  ======  ======  =========

The weight only moves the deflation between targets and biases: with static biases
the deflation makes their information a fading memory (I = a(I + r) has the fixed
point ar/(1 − a)). No setting reaches tr ratio ≤ 1.5 on targets and biases at once;
on 5T_3A, where local targets share the local block, larger weights are worse
(weight 10: T 37-129). Each robot's own filter without any fusion has ratio 1.27
(anchor): conservative filtering pays more for consistency than fusion gains here.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg
from scipy.optimize import brentq, minimize_scalar

from estimation.fusion.prediction import add_prediction_factors
from estimation.gaussian import FloatArray, InfoGaussian
from estimation.models import ConstantVelocityModel

DeflationPolicy = Literal["uniform", "split"]


@dataclass(frozen=True)
class ConservativeStep:
    """The result of one conservative prediction of a robot's joint."""

    state: InfoGaussian  #: Λ_new, η_new over the robot's current variables
    cf_scale: float  #: the factor every channel filter of this robot must be deflated by
    lam_local: float  #: factor applied to the local block (== cf_scale for "uniform")
    true_state: InfoGaussian  #: Λ_t, the exactly filtered joint
    approximation: InfoGaussian  #: Λ_s, the decoupled (undeflated) joint


def _block_support(g: InfoGaussian, names: Sequence[str]) -> np.ndarray:
    """Boolean matrix: does the information block (a, b) have a nonzero entry?"""
    idx = g.indices(names)
    nz = (g.information[np.ix_(idx, idx)] != 0.0).astype(np.int64)
    starts = np.cumsum([0] + [g.dim_of(n) for n in names])[:-1]
    rows = np.add.reduceat(nz, starts, axis=0)
    return np.add.reduceat(rows, starts, axis=1) > 0


def _decoupled(
    true_state: InfoGaussian, local: list[str], common: list[str], adjacent: np.ndarray
) -> InfoGaussian:
    """Λ_s = blkdiag(Λ̄_L, Λ̃_C) in ``true_state``'s variable order.

    ``adjacent[a, b]`` tells whether the past states of commons a and b shared
    information; cross blocks of non-adjacent commons are deleted (§6 step 3).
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
            dims = [true_state.dim_of(n) for n in common]
            keep = np.repeat(np.repeat(adjacent, dims, axis=0), dims, axis=1)
            block[~keep] = 0.0
        lam[np.ix_(idx, idx)] = block
        eta[idx] = m.information_vector
    return InfoGaussian(true_state.blocks, lam, eta)


def min_generalized_eigenvalue(lam_t: FloatArray, lam_s: FloatArray) -> float:
    """λ_min of Λ_t v = λ Λ_s v (``scipy.linalg.eigh(Λt, Λs, eigvals_only=True).min()``)."""
    return float(scipy.linalg.eigh(lam_t, lam_s, eigvals_only=True).min())


def _split_factors(
    lam_t: FloatArray, lam_s: FloatArray, li: np.ndarray, ci: np.ndarray, common_weight: float
) -> tuple[float, float]:
    L_LL = lam_t[np.ix_(li, li)]
    L_LC = lam_t[np.ix_(li, ci)]
    L_CC = lam_t[np.ix_(ci, ci)]
    S_L = lam_s[np.ix_(li, li)]
    S_C = lam_s[np.ix_(ci, ci)]
    b_max = min(1.0, min_generalized_eigenvalue(L_CC, S_C))

    def a_max(b: float) -> float:
        D = L_CC - b * S_C
        schur = L_LL - L_LC @ np.linalg.solve(D, L_LC.T)
        return min(1.0, min_generalized_eigenvalue(0.5 * (schur + schur.T), S_L))

    # a_max(0) = 1 and a_max decreases in b: search only where a_max(b) > 0, so that every
    # cost evaluation is finite (an infinite cost breaks the bounded search's parabola step)
    b_hi = b_max * (1 - 1e-9)
    if a_max(b_hi) <= 0.0:
        b_hi = float(brentq(a_max, 0.0, b_hi, xtol=1e-12 * b_max)) * (1 - 1e-6)

    def cost(b: float) -> float:
        return -(common_weight * ci.size * np.log(b) + li.size * np.log(a_max(b)))

    res = minimize_scalar(
        cost,
        bounds=(1e-3 * b_hi, b_hi),
        method="bounded",
        options={"xatol": 1e-6},
    )
    b = float(res.x)
    # stay strictly inside the feasible set despite the search's rounding
    a = a_max(b) * (1 - 1e-9)
    return a, b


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
    names = list(true_state.names)
    local = [n for n in names if n not in set(common)]
    commons = [n for n in names if n in set(common)]
    adjacent = _block_support(joint, commons) if commons else np.zeros((0, 0), bool)
    approx = _decoupled(true_state, local, commons, adjacent)
    lam_t, lam_s = true_state.information, approx.information
    if not local or not commons:
        a = b = 1.0
        if commons and len(commons) > 1:
            a = b = min(1.0, min_generalized_eigenvalue(lam_t, lam_s))
    elif policy == "uniform":
        a = b = min(1.0, min_generalized_eigenvalue(lam_t, lam_s))
    elif policy == "split":
        a, b = _split_factors(
            lam_t, lam_s, true_state.indices(local), true_state.indices(commons), common_weight
        )
    else:
        raise ValueError(f"unknown deflation policy {policy!r}")
    scale = np.ones(true_state.dim)
    scale[true_state.indices(local)] = a
    scale[true_state.indices(commons)] = b
    root = np.sqrt(scale)
    lam_new = root[:, None] * lam_s * root[None, :]
    eta_new = lam_new @ true_state.mean()
    state = InfoGaussian(true_state.blocks, lam_new, eta_new)
    return ConservativeStep(state, b, a, true_state, approx)
