"""The LIO-SAM test world: a fixed landmark set the double "scan matches" against."""

import numpy as np

_RNG = np.random.default_rng(7)
LANDMARKS = np.column_stack(
    [_RNG.uniform(-10, 30, 120), _RNG.uniform(-10, 15, 120), _RNG.uniform(0, 3, 120)]
)
CENTROID = LANDMARKS.mean(axis=0)
