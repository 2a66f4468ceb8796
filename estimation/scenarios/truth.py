"""Seeded ground truth and measurements for a scenario (paper eqs. 8 and 9; ddf-math §9).

Truth is drawn from the same priors and models the estimators use, so the NEES of a
consistent estimator is χ²-distributed (ddf-math §11): initial targets from
N(0, 100 I₄), biases from N((5, 5), 10 I₂) (or fixed, e.g. the hardware truth (3, 4)),
targets moved by eq. 8 with u = 0 and w ~ N(0, Q).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimation.gaussian import FloatArray
from estimation.models import TARGET_DIM, TARGET_POSITION
from estimation.scenarios.definitions import (
    BIAS_PRIOR_COV,
    BIAS_PRIOR_MEAN,
    TARGET_PRIOR_COV,
    Scenario,
)


@dataclass(frozen=True)
class Truth:
    """targets[name] has shape (steps, 4); biases[name] shape (2,)."""

    targets: dict[str, FloatArray]
    biases: dict[str, FloatArray]

    def value(self, name: str, k: int) -> FloatArray:
        if name in self.targets:
            return self.targets[name][k]
        return self.biases[name]


def generate_truth(
    scenario: Scenario,
    steps: int,
    rng: np.random.Generator,
    *,
    fixed_bias: tuple[float, float] | None = None,
) -> Truth:
    model = scenario.model
    targets: dict[str, FloatArray] = {}
    chol_q = np.linalg.cholesky(model.Q)
    for t in scenario.targets:
        x = np.empty((steps, TARGET_DIM))
        x[0] = rng.normal(size=TARGET_DIM) * np.sqrt(TARGET_PRIOR_COV)
        for k in range(1, steps):
            step = chol_q @ rng.normal(size=TARGET_DIM)
            x[k] = model.F @ x[k - 1] + step if scenario.dynamic else x[k - 1]
        targets[t] = x
    biases = {
        b: (np.array(fixed_bias, dtype=float) if fixed_bias is not None
            else np.array(BIAS_PRIOR_MEAN) + np.sqrt(BIAS_PRIOR_COV) * rng.normal(size=2))
        for b in scenario.biases
    }
    return Truth(targets, biases)


def target_measurement(
    scenario: Scenario, robot: str, target: str, truth: Truth, k: int, rng: np.random.Generator
) -> FloatArray:
    """z = [X + s_E, Y + s_N] + v (biased) or [X, Y] + v (position)."""
    spec = scenario.robot(robot)
    z = TARGET_POSITION @ truth.targets[target][k]
    bias = spec.bias_of(target)
    if spec.measurement == "biased" and bias:
        z = z + truth.biases[bias]
    return np.asarray(z + np.linalg.cholesky(spec.target_R) @ rng.normal(size=2))


def bias_measurement(
    scenario: Scenario, robot: str, bias: str, truth: Truth, rng: np.random.Generator
) -> FloatArray:
    """A direct measurement z = s + v of the robot's bias ``bias``."""
    spec = scenario.robot(robot)
    noise = np.linalg.cholesky(spec.bias_R) @ rng.normal(size=2)
    return np.asarray(truth.biases[bias] + noise)
