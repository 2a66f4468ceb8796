"""Test helpers: a fleet run on a scenario, and a joint whose targets share one bias."""

from collections.abc import Callable

import numpy as np

from estimation.gaussian import InfoGaussian
from estimation.models import target_position_factor
from estimation.scenarios.definitions import Scenario
from estimation.scenarios.fleet import Fleet
from estimation.scenarios.truth import generate_truth


def run_fleet(scenario: Scenario, mode, steps: int, seed: int = 0,
              each: Callable[[Fleet], None] | None = None, **options) -> Fleet:
    """``steps`` fleet steps on one truth drawn from ``seed``; ``each(fleet)`` after each;
    ``options`` go to :class:`Fleet` (e.g. ``window``)."""
    rng = np.random.default_rng(seed)
    truth = generate_truth(scenario, steps, rng)
    fleet = Fleet(scenario, mode, **options)
    for _ in range(steps):
        fleet.step(truth, rng)
        if each:
            each(fleet)
    return fleet


def biased_joint(seed: int, targets: tuple[str, ...] = ("T1", "T2")) -> InfoGaussian:
    """Targets (4-D, prior variance 50) and S1 (2-D, 10), one relative-position
    measurement of each target from S1 (R = diag(1, 5)): S1 couples every target."""
    rng = np.random.default_rng(seed)
    blocks = [(targets[0], 4), ("S1", 2), *((t, 4) for t in targets[1:])]
    dim = sum(d for _, d in blocks)
    variances = np.concatenate([np.full(d, 10.0 if n == "S1" else 50.0) for n, d in blocks])
    g = InfoGaussian.from_moments(blocks, rng.normal(size=dim), np.diag(variances))
    for target in targets:
        g = g.add(target_position_factor(target, "S1", rng.normal(size=2), np.diag([1.0, 5.0])))
    return g
