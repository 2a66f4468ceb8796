"""Heterogeneous covariance intersection, HS-CI (ddf-math §7; Loefgren et al. 2019).

No channel filter: the message j→i is the plain marginal (Λ̄_C^j, η̄_C^j). Robot i

1. recomputes its *current* marginal Λ̄_C^i (never a stale one, §13);
2. finds ω* = argmin_{ω∈[0,1]} det((ωΛ̄_C^i + (1−ω)Λ̄_C^j)⁻¹) with
   ``scipy.optimize.minimize_scalar(method="bounded", options={"xatol": 1e-4})``,
   and takes ω = ½ instead when ½ is within 0.1 % of the optimum in geometric-mean
   variance (:func:`ci_weight`: the determinant's flat zone, where it would otherwise
   keep or discard a marginal whole on a difference of 1e-4-1e-5 nats);
3. sets Λ_i ← Λ_i + E_C(ωΛ̄_C^i + (1−ω)Λ̄_C^j − Λ̄_C^i)E_Cᵀ (η likewise).

So p_f = p^i(χ_L | χ_C) · p_CI(χ_C): the local conditional is kept (Λ_LL and Λ_LC do not
change) and the common marginal becomes the CI combination, which is consistent for
any unknown correlation between the two inputs; it needs no tree (cycles, dropouts).

**Known limitation: the whole state is not provably consistent.** Keeping p^i(χ_L | χ_C)
assumes the neighbour's marginal is independent of the receiver's local variables
given χ_C. After a few rounds it is not: the receiver's own bias measurements reached
the neighbour's common marginal through earlier messages (a hidden dependency). For
some cross-correlations the claimed covariance is then smaller than the true error
covariance (tests/estimation/test_fusion_ci_full.py), and on 2T_2A it is even smaller
than the centralized (MMSE) covariance: min eig(P_ddf − P_cent) = −0.0034 (r0, k = 19),
a deterministic proof of overconfidence. Use :mod:`estimation.fusion.ci_full` when the
whole state must be provably consistent.

**Measured** (Monte Carlo, M = 50, N = 100, seeds 0-3, benchmarks/results/ci_consistency.md):
no robot is above the 95 % bound at any step on the anchor tree, the 3-robot cycle or
the 5T_3A chain, with mean NEES 4.6-4.95 (n = 6), 4.1-4.8 (n = 6) and 8.6-9.0 (n = 10),
11.7-12.1 (n = 14): conservative on average, while the centralized estimator is above
at 0-6 % of the steps. The flat-zone ½ is what gets there: with the bare determinant
the chain's end robots were above at 2-22 % of the steps (mean 10.26-10.68 for n = 10),
and the cycle's robots, whose marginals are exactly equally informative, were each
their own Kalman filter with its chance excursions (r1 at k = 1-3, seed 1). The price is
the hazard's reach: the chain's middle robot, which the bare criterion left as its own
filter, now blends too, and at k = 1 its covariance dips 1.0e-6 below the centralized
one (min eig(P_ddf − P_cent), against −3e-11 round-off elsewhere).

**Where the dependency comes from, and the state that removes it.** With the bare
determinant criterion the chain's end robots adopt the middle robot's marginal
(ω* = 0 at every exchange, the middle robot ω* = 1): HS-CI is then "replace my marginal
of C_k by the neighbour's". The receiver's conditional p(L | C_k) came from filtering:
marginalizing C_{k−1} folded the marginal it adopted at k − 1 into its local block (the
fill-in of check 8), and the neighbour's new marginal of C_k carries the same earlier
data, so that data counts twice through L. Blending with ½ keeps half of each robot's
own marginal, which dilutes the echo but does not remove it
(tests/estimation/test_fusion_ci_augmented.py).

Keeping the common targets' past states (``hs_ci_augmented`` in
estimation/scenarios/fleet.py, the augmented state of HS-CF) removes the fill-in, and a
robot then fuses each round's messages together over its whole shared set C
(:func:`fuse_ci_messages`: multi-input CI, a message over S ⊂ C zero-padded to C). In
a linear-Gaussian model whose noise models are right this is consistent on any
topology and with any dropouts:

1. Fusion adds only to the C block, predictions of the kept C only add C factors, and
   the local past states it marginalizes (a local target's) have factors with local
   variables only, so robot i's L rows of (Λ, η) are those of its own unfused filter:
   its conditional is the exact p(L | C_{0:k}, D_i) of its own data.
2. L ⊥ D_other | C_{0:k} for the data of all other robots together (they see L only
   through C), so the conditional error ε = L − E[L | C_{0:k}, D_i] is uncorrelated
   with every function of C_{0:k} and all robots' data: with every robot's estimate of
   C, whatever was exchanged.
3. The joint's covariance is [[P_ε + K P_C Kᵀ, K P_C], [P_C Kᵀ, P_C]] (K from the
   conditional), in truth and as claimed with the claimed P_C, so the joint is
   consistent exactly when its C marginal is; multi-input CI of consistent estimates
   of C is consistent for any correlation between them, and predictions and
   measurements with fresh noise keep it so (the measurement's pseudo-noise H_L ε + v
   is uncorrelated with the C error by 2).

Fusing message by message instead, over each link's S ⊂ C, keeps p(L, C∖S | S), whose
C∖S rows earlier fusions over other links changed; step 1 then fails for them. On the
5T_3A chain's middle robot (T2 shared with one end, T4 with the other) that pairwise
variant was above the bound at 10-20 % of steps (NEES 14.35 and 14.90 for n = 14,
seeds 0 and 1, N = 20; centralized 0 and 5 %; an ad hoc run of the ci_consistency
benchmark before this rule). The price is the augmented state's: a common target adds
4 dimensions to the state and the messages every step; marginalizing the past every W
steps (conservatively, as ``hs_cf_window`` does) breaks step 1 again.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.optimize import minimize, minimize_scalar

from estimation.fusion.messages import (
    FusionMessage,
    MessageKind,
    MessageRoutingError,
    MessageVariableError,
    require_fused_pd,
)
from estimation.gaussian import FloatArray, InfoGaussian

#: ω tolerance of the bounded scalar search (ddf-math §7).
OMEGA_XATOL = 1e-4
#: How close (nats of log det per dimension) ω = ½ must come to the determinant
#: optimum to be taken instead (:func:`ci_weight`): 0.1 % of the geometric-mean variance.
OMEGA_LOGDET_TOL = 1e-3


def prepare_ci_message(
    joint: InfoGaussian,
    common: Sequence[str],
    *,
    sender: str,
    recipient: str,
    seq: int,
    epoch: int = 0,
    stamp: float = 0.0,
) -> FusionMessage:
    """The HS-CI message: the Schur marginal of ``joint`` over ``common`` (sorted order)."""
    marginal = joint.marginal(sorted(common))
    return FusionMessage.from_gaussian(
        marginal,
        sender=sender,
        recipient=recipient,
        seq=seq,
        epoch=epoch,
        kind=MessageKind.HS_CI,
        stamp=stamp,
    )


def _neg_logdet(matrix: FloatArray) -> float:
    sign, logdet = np.linalg.slogdet(matrix)
    return float(-logdet) if sign > 0 else float("inf")


def _determinant_weight(lam_i: FloatArray, lam_j: FloatArray) -> float:
    """The §7 search: ω* maximising log det(ωΛ_i + (1−ω)Λ_j) on [0, 1]."""
    result = minimize_scalar(
        lambda w: _neg_logdet(w * lam_i + (1.0 - w) * lam_j),
        bounds=(0.0, 1.0),
        method="bounded",
        options={"xatol": OMEGA_XATOL},
    )
    omega = float(np.clip(result.x, 0.0, 1.0))
    # the bounded search never evaluates the end points themselves: compare them too
    candidates = {omega: _neg_logdet(omega * lam_i + (1 - omega) * lam_j)}
    candidates[1.0] = _neg_logdet(lam_i)
    candidates[0.0] = _neg_logdet(lam_j)
    return min(candidates, key=lambda w: candidates[w])


def ci_weight(lam_i: FloatArray, lam_j: FloatArray) -> float:
    """ω for two-input CI: the determinant criterion of §7, with ½ where it cannot tell.

    f(ω) = log det(ωΛ_i + (1−ω)Λ_j) is concave; its maximiser ω* is the §7 weight
    (:func:`_determinant_weight`). When f(½) ≥ f(ω*) − δ, δ = n·``OMEGA_LOGDET_TOL``
    (n = dim Λ), the inputs are equally informative to within δ and ω = ½ is returned;
    otherwise ω*.

    Why: when the two inputs carry nearly the same information (robots with comparable
    sensors), f is nearly constant and the determinant picks an end point on a
    difference of 1e-4-1e-5 nats (the 5T_3A chain's robots from k = 1 on; the
    3-robot cycle, where f is exactly constant). The robot then gains nothing: its
    marginal is its own or its neighbour's. Every ω is as consistent (CI), and ½ costs
    at most a factor e^(δ/n) in geometric-mean variance, but the means differ: with
    equal covariances P and any cross-covariance X of the two errors,
    [[P, X], [Xᵀ, P]] ⪰ 0 gives 2P − X − Xᵀ ⪰ 0, so the ½-blend's error covariance
    (2P + X + Xᵀ)/4 ⪯ P: never worse than either input, for every correlation, and
    better unless the two errors are the same.
    """
    omega = _determinant_weight(lam_i, lam_j)
    best = _neg_logdet(omega * lam_i + (1.0 - omega) * lam_j)
    if _neg_logdet(0.5 * (lam_i + lam_j)) <= best + OMEGA_LOGDET_TOL * lam_i.shape[0]:
        return 0.5
    return omega


def validated_marginals(
    joint: InfoGaussian,
    message: FusionMessage,
    common: Sequence[str],
    receiver: str,
    sender: str | None,
) -> tuple[InfoGaussian, InfoGaussian]:
    """Check a marginal (HS-CI kind) message against the receiver; return the receiver's
    current marginal over ``common`` and the message's, both in sorted order (§7)."""
    if message.kind is not MessageKind.HS_CI:
        raise MessageRoutingError(f"expected an HS-CI (marginal) message, got {message.kind}")
    names = sorted(common)
    for name in names:
        if name not in joint:
            raise MessageVariableError(f"receiver joint does not hold {name!r}")
    message.validate(
        recipient=receiver, sender=sender, variables={n: joint.dim_of(n) for n in names}
    )
    return joint.marginal(names), message.to_gaussian().reorder(names)


def fuse_ci_message(
    joint: InfoGaussian,
    message: FusionMessage,
    common: Sequence[str],
    *,
    receiver: str,
    sender: str | None = None,
) -> tuple[InfoGaussian, float]:
    """HS-CI fusion at the receiver: returns (new joint, ω*); ``joint`` is untouched.
    The one-message case of :func:`fuse_ci_messages` (ω* by the §7 scalar search)."""
    fused, weights = fuse_ci_messages(joint, [message], [common], receiver=receiver,
                                      senders=[sender])
    return fused, float(weights[0])

def ci_weights(matrices: Sequence[FloatArray]) -> FloatArray:
    """Weights ω on the simplex maximising log det Σ ωᵢ Λᵢ (multi-input CI, determinant
    criterion). The matrices are over one variable set; all but the first may be
    singular (a neighbour's marginal zero-padded to variables it does not hold), the
    first is the receiver's own marginal. The criterion is concave in ω, so the SLSQP
    search finds its maximum; the vertex ω = (1, 0, …) (ignore every message) is
    compared explicitly. Two inputs use the §7 scalar search (:func:`ci_weight`)."""
    if len(matrices) == 2:
        w = ci_weight(matrices[0], matrices[1])
        return np.array([w, 1.0 - w])

    stacked = np.stack(matrices)

    def cost(w: FloatArray) -> float:
        return _neg_logdet(np.tensordot(w, stacked, axes=1))

    n = len(matrices)
    result = minimize(
        cost,
        np.full(n, 1.0 / n),
        method="SLSQP",
        bounds=[(0.0, 1.0)] * n,
        constraints=({"type": "eq", "fun": lambda w: float(np.sum(w) - 1.0)},),
        options={"ftol": 1e-10, "maxiter": 200},
    )
    w = np.clip(np.asarray(result.x, dtype=float), 0.0, 1.0)
    w = w / w.sum()
    own = np.eye(n)[0]
    return own if cost(own) <= cost(w) else w


def fuse_ci_messages(
    joint: InfoGaussian,
    messages: Sequence[FusionMessage],
    commons: Sequence[Sequence[str]],
    *,
    receiver: str,
    senders: Sequence[str | None] | None = None,
) -> tuple[InfoGaussian, FloatArray]:
    """HS-CI of one round's messages together, over the receiver's whole shared set.

    C is the union of the messages' common sets; message m, over S_m ⊆ C, counts as an
    estimate of C with no information on C ∖ S_m (zero-padded), and the receiver's own
    marginal over C and the padded messages are combined by multi-input CI,
    ω₀Λ̄_C^i + Σ_m ω_m E_m Λ̄_{S_m}^m E_mᵀ with ω on the simplex (:func:`ci_weights`),
    consistent whatever their correlations (the Young-inequality bound of
    :mod:`estimation.fusion.ci_full`, one term per input). As in step 3 of §7 only the
    C block changes: Λ_i ← Λ_i + E_C(combined − Λ̄_C^i)E_Cᵀ. With one message this is
    :func:`fuse_ci_message`. ``senders``: who each message must come from (None: any).
    Returns (new joint, ω); ``joint`` is untouched and every message is validated before
    anything changes.
    """
    senders = list(senders) if senders is not None else [None] * len(messages)
    if len(messages) != len(commons) or len(messages) != len(senders) or not messages:
        raise ValueError("one common set and sender per message, and at least one message")
    theirs = [
        validated_marginals(joint, m, c, receiver, who)[1]
        for m, c, who in zip(messages, commons, senders, strict=True)
    ]
    union = sorted({n for c in commons for n in c})
    mine = joint.marginal(union)
    padded = [g.add(InfoGaussian.zeros(mine.blocks)).reorder(union) for g in theirs]
    weights = ci_weights([mine.information, *(g.information for g in padded)])
    combined = mine.scaled(float(weights[0]))
    for w, g in zip(weights[1:], padded, strict=True):
        combined = combined.add(g.scaled(float(w)))
    fused = joint.add(combined.subtract(mine))
    require_fused_pd(fused, "HS-CI fused joint")
    return fused, weights
