"""Accuracy and consistency metrics (ddf-math §11 table, §12 check 16)."""

import numpy as np
import pytest

from estimation.metrics import chi2_bounds, fraction_outside, nees, nis, rmse

#: ddf-math §11: (M, n) -> two-sided 95 % bounds on the M-run averaged NEES
SECTION_11 = {
    (50, 2): (1.484, 2.591),
    (50, 4): (3.255, 4.821),
    (50, 6): (5.078, 6.997),
    (50, 10): (8.799, 11.277),
    (50, 14): (12.572, 15.504),
    (100, 6): (5.340, 6.698),
}


@pytest.mark.parametrize(("runs", "dim"), sorted(SECTION_11))
def test_chi2_bounds_reproduce_the_section_11_table(runs, dim) -> None:
    lo, hi = chi2_bounds(runs, dim, 0.95)
    assert (round(lo, 3), round(hi, 3)) == SECTION_11[(runs, dim)]


def test_chi2_bounds_reject_bad_arguments() -> None:
    for args in ((0, 6, 0.95), (50, 0, 0.95), (50, 6, 1.0), (50, 6, 0.0)):
        with pytest.raises(ValueError):
            chi2_bounds(*args)


def test_fraction_outside_counts_steps_strictly_outside() -> None:
    lo, hi = chi2_bounds(50, 6)
    series = np.array([lo - 0.01, lo, 6.0, hi, hi + 0.01, hi + 1.0])
    above, below = fraction_outside(series, 50, 6)
    assert above == pytest.approx(2 / 6)
    assert below == pytest.approx(1 / 6)


def test_nees_in_information_form_equals_covariance_form() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(5, 6, 6))
    P = a @ np.swapaxes(a, 1, 2) + 0.5 * np.eye(6)
    e = rng.normal(size=(5, 6))
    by_cov = np.array([e[i] @ np.linalg.solve(P[i], e[i]) for i in range(5)])
    assert np.max(np.abs(nees(e, np.linalg.inv(P)) - by_cov)) <= 1e-9 * by_cov.max()
    assert float(nees([1.0, 2.0], np.diag([2.0, 0.5]))) == pytest.approx(2.0 + 2.0)


def test_nees_of_a_consistent_gaussian_averages_to_the_dimension() -> None:
    rng = np.random.default_rng(4)
    P = np.array([[2.0, 0.3, 0.0], [0.3, 1.0, 0.2], [0.0, 0.2, 0.5]])
    e = rng.multivariate_normal(np.zeros(3), P, size=20000)
    assert float(np.mean(nees(e, np.linalg.inv(P)))) == pytest.approx(3.0, abs=0.05)


def test_rmse_by_hand() -> None:
    errors = np.array([[[3.0, 4.0], [0.0, 0.0]], [[1.0, 0.0], [0.0, 1.0]]])  # [M=2, K=2, d=2]
    assert float(rmse(errors)) == pytest.approx(np.sqrt((25 + 0 + 1 + 1) / 4))
    assert np.allclose(rmse(errors, axis=0), [np.sqrt(13.0), np.sqrt(0.5)])
    assert np.allclose(rmse(errors, axis=1), [np.sqrt(12.5), 1.0])
    assert float(rmse([[0.0, 0.0]])) == 0.0


def test_nis_by_hand_and_against_the_inverse() -> None:
    S = np.array([[4.0, 0.0], [0.0, 0.25]])
    assert float(nis([2.0, 1.0], S)) == pytest.approx(1.0 + 4.0)
    rng = np.random.default_rng(5)
    a = rng.normal(size=(3, 3))
    S3 = a @ a.T + np.eye(3)
    r = rng.normal(size=(7, 3))
    expect = np.einsum("ki,ij,kj->k", r, np.linalg.inv(S3), r)
    assert np.allclose(nis(r, np.broadcast_to(S3, (7, 3, 3))), expect, rtol=1e-10)
