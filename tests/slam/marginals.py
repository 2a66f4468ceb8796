"""Comparing two SLAM engines' pose marginals (tests helper)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from estimation.slam.base import SlamEngine


def assert_marginals_agree(
    a: SlamEngine, b: SlamEngine, stamps: Sequence[float], cov_rel: float, mean_atol: float
) -> None:
    """``pose_marginal(stamps)`` of ``a`` and ``b``: covariances within ``cov_rel`` of
    the largest entry of ``a``'s, means within ``mean_atol`` (m)."""
    fa, fb = a.pose_marginal(stamps), b.pose_marginal(stamps)
    cov_a, cov_b = np.linalg.inv(fa.information), np.linalg.inv(fb.information)
    assert np.abs(cov_a - cov_b).max() < cov_rel * np.abs(cov_a).max()
    np.testing.assert_allclose(
        np.linalg.solve(fa.information, fa.information_vector),
        np.linalg.solve(fb.information, fb.information_vector),
        atol=mean_atol,
    )
