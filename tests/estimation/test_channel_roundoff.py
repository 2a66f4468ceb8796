"""marginal − CF without the subtraction's roundoff (estimation/channel.py)."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.channel import ROUNDOFF_RTOL, ChannelFilter, without_roundoff
from estimation.gaussian import InfoGaussian, NotPositiveDefiniteError

BLOCKS = [("p0", 2), ("p1", 2), ("p2", 2)]


def _lidar_like_cf(rng: np.random.Generator) -> InfoGaussian:
    """Poses known to 1e7-1e8 relative to each other, 1e2 absolutely (as in field runs)."""
    a = rng.normal(size=(6, 6))
    q, _ = np.linalg.qr(a)
    lam = (q * np.array([5e1, 8e1, 3e6, 1e7, 4e7, 7e7])) @ q.T
    return InfoGaussian(BLOCKS, lam, lam @ rng.normal(size=6))


def _singular_gain(rng: np.random.Generator) -> InfoGaussian:
    """Detections inform only some directions: rank 2 of 6."""
    j = rng.normal(size=(2, 6))
    return InfoGaussian(BLOCKS, j.T @ j * 5.0, j.T @ rng.normal(size=2))


def test_singular_gain_over_large_cf_comes_back_psd() -> None:
    rng = np.random.default_rng(4)
    failures = 0
    for _ in range(50):
        cf_state, gain = _lidar_like_cf(rng), _singular_gain(rng)
        marginal = cf_state.add(gain)
        raw = marginal.subtract(cf_state)
        try:
            raw.require_psd("raw")
        except NotPositiveDefiniteError:
            failures += 1
        delta = ChannelFilter(cf_state).new_information(marginal)
        delta.require_psd("cleaned")
        # what was dropped is within the documented bound, 1e-9 of the operands' scale
        # (measured: 4e-9 absolute; the gain's eigenvalues are of order 1-50)
        assert delta.max_abs_difference(gain) <= ROUNDOFF_RTOL * 7e7
        assert np.linalg.matrix_rank(delta.information, tol=1e-6) == 2
    assert failures > 0, "the scenario must reproduce the roundoff it is about"


def test_genuinely_indefinite_difference_is_kept() -> None:
    rng = np.random.default_rng(5)
    cf_state = _lidar_like_cf(rng)
    less = cf_state.subtract(_singular_gain(rng).scaled(1e3))  # marginal knows LESS than CF
    delta = ChannelFilter(cf_state).new_information(less)
    with pytest.raises(NotPositiveDefiniteError):
        delta.require_psd("delta")


def test_well_conditioned_difference_is_returned_unchanged() -> None:
    lam = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    g = InfoGaussian(BLOCKS, lam, np.arange(6.0))
    assert without_roundoff(g, 10.0) is g


def test_information_vector_loses_only_the_dropped_directions() -> None:
    v = np.linalg.qr(np.random.default_rng(6).normal(size=(6, 6)))[0]
    w = np.array([-1e-3, 1e-4, 0.0, 2.0, 3.0, 4.0])
    eta = v @ np.array([5e-4, -2e-4, 1e-4, 1.0, 2.0, 3.0])
    g = InfoGaussian(BLOCKS, (v * w) @ v.T, eta)
    scale = 1.1e-3 / ROUNDOFF_RTOL  # tolerance just above the three small eigenvalues
    clean = without_roundoff(g, scale)
    np.testing.assert_allclose(clean.information, (v[:, 3:] * w[3:]) @ v[:, 3:].T, atol=1e-12)
    np.testing.assert_allclose(v.T @ clean.information_vector, [0, 0, 0, 1, 2, 3], atol=1e-12)
