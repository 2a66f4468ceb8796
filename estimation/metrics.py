"""Accuracy and consistency metrics (ddf-math §11, §12 check 16).

- RMSE over runs and/or steps;
- NEES ε = eᵀΛe with e = x̂ − x, evaluated directly in information form (no inverse);
- NIS  ν = rᵀS⁻¹r for an innovation r with covariance S;
- two-sided chi-square bounds for the run average: with M runs of an n-dimensional
  state, M·ε̄ ~ χ²(M·n), so ε̄ ∈ [χ²_{α/2}(Mn)/M, χ²_{1−α/2}(Mn)/M] with probability 1−α.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.stats import chi2

from estimation.gaussian import FloatArray


def rmse(errors: npt.ArrayLike, axis: int | tuple[int, ...] | None = None) -> FloatArray:
    """√mean(‖e‖²): ``errors`` has the vector dimension last; mean over ``axis`` (all if None)."""
    e = np.asarray(errors, dtype=np.float64)
    sq = np.sum(e * e, axis=-1)
    return np.sqrt(np.mean(sq, axis=axis))


def nees(error: npt.ArrayLike, information: npt.ArrayLike) -> FloatArray:
    """ε = eᵀΛe; broadcasts over leading axes (``error`` [..., n], Λ [..., n, n])."""
    e = np.asarray(error, dtype=np.float64)
    lam = np.asarray(information, dtype=np.float64)
    return np.asarray(np.einsum("...i,...ij,...j->...", e, lam, e))


def nis(innovation: npt.ArrayLike, covariance: npt.ArrayLike) -> FloatArray:
    """ν = rᵀS⁻¹r (S the innovation covariance)."""
    r = np.asarray(innovation, dtype=np.float64)
    S = np.asarray(covariance, dtype=np.float64)
    sol = np.linalg.solve(S, r[..., None])[..., 0]
    return np.asarray(np.einsum("...i,...i->...", r, sol))


def chi2_bounds(runs: int, dim: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided bounds on the M-run average of a χ²(n) statistic (§11 table)."""
    if runs < 1 or dim < 1 or not 0.0 < confidence < 1.0:
        raise ValueError(f"need runs ≥ 1, dim ≥ 1, 0 < confidence < 1 (got {runs}, {dim})")
    alpha = 1.0 - confidence
    dof = runs * dim
    return float(chi2.ppf(alpha / 2, dof) / runs), float(chi2.ppf(1 - alpha / 2, dof) / runs)


def fraction_outside(
    mean_statistic: npt.ArrayLike, runs: int, dim: int, confidence: float = 0.95
) -> tuple[float, float]:
    """Fractions of steps whose run-averaged statistic is above / below the bounds."""
    lo, hi = chi2_bounds(runs, dim, confidence)
    x = np.asarray(mean_statistic, dtype=np.float64)
    return float(np.mean(x > hi)), float(np.mean(x < lo))
