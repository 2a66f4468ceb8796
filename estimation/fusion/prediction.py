"""Batch prediction of many targets at once (ddf-math §2, paper eq. 8).

Equivalent to calling :func:`estimation.models.predict` once per target, but one
prediction factor over all (past, current) pairs is added and all past states are
removed by a single Schur complement (the factor is built once as a block-diagonal
arrangement of :meth:`ConstantVelocityModel.prediction_factor`), so a robot with many
targets pays one factorisation per step instead of one per target.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from estimation.gaussian import InfoGaussian
from estimation.models import ConstantVelocityModel

_SCRATCH = "\x00next"


def add_prediction_factors(
    joint: InfoGaussian, targets: Sequence[str], model: ConstantVelocityModel
) -> tuple[InfoGaussian, dict[str, str]]:
    """The augmented joint right after ``add_Prediction``: current states under scratch names.

    Returns the joint (targets still hold the past, ``name + "\\x00next"`` the new state)
    and the mapping target → scratch name.
    """
    scratch = {t: t + _SCRATCH for t in targets}
    if not targets:
        return joint, scratch
    # one factor over [past₁ … past_m, next₁ … next_m]: the pair factor of every target
    # placed on the block diagonal of the (past, past), (past, next), (next, next) blocks
    pair = model.prediction_factor("past", "next")
    d = pair.dim // 2
    eye = np.eye(len(targets))
    lam = np.block(
        [
            [np.kron(eye, pair.information[:d, :d]), np.kron(eye, pair.information[:d, d:])],
            [np.kron(eye, pair.information[d:, :d]), np.kron(eye, pair.information[d:, d:])],
        ]
    )
    eta = np.concatenate(
        [
            np.tile(pair.information_vector[:d], len(targets)),
            np.tile(pair.information_vector[d:], len(targets)),
        ]
    )
    blocks = [(t, d) for t in targets] + [(scratch[t], d) for t in targets]
    out = joint.add(InfoGaussian(blocks, lam, eta))
    return out, scratch


def predict_targets(
    joint: InfoGaussian,
    targets: Sequence[str],
    model: ConstantVelocityModel,
    *,
    keep_past_as: Mapping[str, str] | None = None,
) -> InfoGaussian:
    """Predict every target one step with u = 0; filter the past or keep it (augmented)."""
    if not targets:
        return joint
    augmented, scratch = add_prediction_factors(joint, targets, model)
    if keep_past_as is None:
        filtered = augmented.marginalize(list(targets))
        return filtered.rename({scratch[t]: t for t in targets})
    renames = {t: keep_past_as[t] for t in targets}
    renames.update({scratch[t]: t for t in targets})
    return augmented.rename(renames)
