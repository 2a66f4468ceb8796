"""Full-joint covariance intersection with a neighbour's common marginal ("ci_full").

A provably consistent variant of HS-CI (ddf-math §7). The message is the same plain
marginal (Λ̄_C^j, η̄_C^j) that HS-CI sends (:func:`~estimation.fusion.hs_ci.prepare_ci_message`,
wire kind ``HS_CI``); only the receiver's rule differs. Robot i treats the message as an
estimate of its *whole* state χ^i that is uninformative about the local variables L,
i.e. the zero-padded information (E_C Λ̄_C^j E_Cᵀ, E_C η̄_C^j), and fuses it with its
full joint by covariance intersection:

    Λ_f = ω Λ_i + (1 − ω) E_C Λ̄_C^j E_Cᵀ,      η_f = ω η_i + (1 − ω) E_C η̄_C^j.

**Consistency.** Let e_i be robot i's error with E[e_i e_iᵀ] ⪯ Λ_i⁻¹, and e_j the
neighbour's error on C with E[e_j e_jᵀ] ⪯ (Λ̄_C^j)⁻¹, *with any cross-correlation*.
Write A = ωΛ_i, B = (1 − ω)E_C Λ̄_C^j E_Cᵀ. The fused error is Λ_f⁻¹(A e_i + B̃ e_j)
with B̃ = (1 − ω)E_C Λ̄_C^j, and for every ω ∈ (0, 1]

    E[(A e_i + B̃ e_j)(·)ᵀ] ⪯ A Λ_i⁻¹ A / ω + B̃ (Λ̄_C^j)⁻¹ B̃ᵀ / (1 − ω) = A + B = Λ_f

(the cross terms are bounded by Young's inequality XYᵀ + YXᵀ ⪯ XXᵀ/t + tYYᵀ with
t = (1 − ω)/ω), so E[e_f e_fᵀ] ⪯ Λ_f⁻¹: the fused estimate is consistent whatever the
hidden dependency between the neighbour's common marginal and robot i's local
variables. HS-CI (``p_i(L|C)·p_CI(C)``) lacks exactly this: it keeps Λ_LL and Λ_LC as
if the message were independent of L given C. Linear predictions and measurements
with fresh independent noise keep a consistent estimate consistent, so by induction
every robot stays consistent at every step, on trees, cycles and with dropouts.

**Structure.** With Λ̄_C^i the receiver's own Schur marginal,

    Λ_f,LL = ωΛ_LL,  Λ_f,LC = ωΛ_LC,  marginal_C(Λ_f) = ωΛ̄_C^i + (1 − ω)Λ̄_C^j,

i.e. the HS-CI common marginal, with the local conditional p_i(L|C) kept in its mean
and deflated by ω in its information: p_f = p_i(L|C)^ω · p_CI(C).

**Weight.** ω* maximises log det Λ_f (the determinant criterion of §7 on the fused
joint). Since log det Λ_f = n_L log ω + log det Λ_LL + log det(ωΛ̄_C^i + (1 − ω)Λ̄_C^j),
it is found on the n_C-dimensional marginals; the n_L log ω term is the price of
deflating the local variables. The search is bounded on [0, 1] with the §7 tolerance
and the end point ω = 1 (ignore the message) is compared explicitly.

**When it fuses at all.** f(ω) = log det Λ_f is concave, and
f'(1) = n_L + n_C − tr((Λ̄_C^i)⁻¹ Λ̄_C^j), so ω* < 1 exactly when
tr((Λ̄_C^i)⁻¹ Λ̄_C^j) > n = n_L + n_C: the neighbour must hold much more information
about C than the receiver does. Robots with comparable sensors never pass this test:
on the anchor, 3-robot cycle, 5T_3A and 2T_2A scenarios (seed 0, 100 steps) and the
100-target team (50 steps) ω* = 1 at every exchange, so this rule reduces to each
robot's own filter there: consistent (NEES ≈ n, the 2.5 % per-step chance excursions of
an exact filter included) but with no fusion gain (benchmarks/results/ci_consistency.md).
Any other ω ∈ (0, 1] is as consistent; ω = 1 is just what the determinant criterion
prefers.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.optimize import minimize_scalar

from estimation.fusion.hs_ci import OMEGA_XATOL, validated_marginals
from estimation.fusion.messages import FusionMessage, require_fused_pd
from estimation.gaussian import FloatArray, InfoGaussian


def _joint_logdet(omega: float, lam_i: FloatArray, lam_j: FloatArray, n_local: int) -> float:
    """log det Λ_f − log det Λ_LL as a function of ω (finite for ω ∈ (0, 1])."""
    sign, logdet = np.linalg.slogdet(omega * lam_i + (1.0 - omega) * lam_j)
    if sign <= 0:
        return -np.inf
    return float(n_local * np.log(omega) + logdet)


def ci_full_weight(lam_i: FloatArray, lam_j: FloatArray, n_local: int) -> float:
    """ω* ∈ (0, 1] maximising log det of the fused joint (see the module docstring).

    ``lam_i``, ``lam_j`` are the two common marginals, ``n_local`` the number of the
    receiver's local dimensions. The search runs on [ε, 1] with ε = 1e-6 so that every
    evaluation is finite (ω = 0 would discard the receiver's local variables).
    """
    lower = 1e-6
    result = minimize_scalar(
        lambda w: -_joint_logdet(w, lam_i, lam_j, n_local),
        bounds=(lower, 1.0),
        method="bounded",
        options={"xatol": OMEGA_XATOL},
    )
    omega = float(np.clip(result.x, lower, 1.0))
    if _joint_logdet(1.0, lam_i, lam_j, n_local) >= _joint_logdet(omega, lam_i, lam_j, n_local):
        return 1.0
    return omega


def fuse_ci_full_message(
    joint: InfoGaussian,
    message: FusionMessage,
    common: Sequence[str],
    *,
    receiver: str,
    sender: str | None = None,
) -> tuple[InfoGaussian, float]:
    """Full-joint CI of ``joint`` with the zero-padded marginal ``message``: (new joint, ω*).

    Validates the message exactly as HS-CI does (kind ``HS_CI``, routing, the link's
    common variables, PSD); ``joint`` is untouched and nothing changes on error.
    """
    mine, theirs = validated_marginals(joint, message, common, receiver, sender)
    n_local = joint.dim - mine.dim
    omega = ci_full_weight(mine.information, theirs.information, n_local)
    fused = joint.scaled(omega).add(theirs.scaled(1.0 - omega))
    require_fused_pd(fused, "full-joint CI fused joint")
    return fused, omega
