"""Centralized estimator vs an independent covariance-form Kalman filter; metrics table."""

import numpy as np
import pytest

from estimation.centralized import CentralizedEstimator
from estimation.gaussian import InfoGaussian
from estimation.metrics import chi2_bounds, nees
from estimation.models import ConstantVelocityModel, target_position_factor


def test_centralized_matches_covariance_kalman_filter() -> None:
    model = ConstantVelocityModel()
    rng = np.random.default_rng(0)
    x = np.zeros(6)  # [T1 (4), S1 (2)]
    P = np.diag([100.0] * 4 + [10.0] * 2)
    x[4:] = 5.0
    c = CentralizedEstimator()
    c.add_factor(InfoGaussian.from_moments([("T1", 4), ("S1", 2)], x, P))
    H = np.array([[1, 0, 0, 0, 1, 0], [0, 0, 1, 0, 0, 1.0]])
    R = np.diag([1.0, 10.0])
    F = np.eye(6)
    F[:4, :4] = model.F
    Q = np.zeros((6, 6))
    Q[:4, :4] = model.Q
    for k in range(20):
        if k:
            x, P = F @ x, F @ P @ F.T + Q
            c.predict(["T1"], model)
        z = rng.normal(size=2)
        K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
        x, P = x + K @ (z - H @ x), (np.eye(6) - K @ H) @ P
        c.add_factor(target_position_factor("T1", "S1", z, R))
        mean, cov = c.moments(["T1", "S1"])
        assert np.max(np.abs(cov - P)) <= 1e-9
        assert np.max(np.abs(mean - x)) <= 1e-9


@pytest.mark.parametrize(("m", "n", "lo", "hi"), [
    (50, 2, 1.484, 2.591), (50, 4, 3.255, 4.821), (50, 6, 5.078, 6.997),
    (50, 10, 8.799, 11.277), (50, 14, 12.572, 15.504), (100, 6, 5.340, 6.698)])
def test_chi2_bounds_reproduce_the_table(m, n, lo, hi) -> None:
    assert chi2_bounds(m, n) == pytest.approx((lo, hi), abs=1e-3)


def test_nees_in_information_form() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(3, 3))
    P = a @ a.T + np.eye(3)
    e = rng.normal(size=3)
    assert float(nees(e, np.linalg.inv(P))) == pytest.approx(e @ np.linalg.solve(P, e))
