"""Information-form primitives (ddf-math §12 checks 1 and 15)."""

import numpy as np
import pytest

from estimation.gaussian import (
    DimensionMismatchError,
    InfoGaussian,
    NonFiniteError,
    NotPositiveDefiniteError,
    NotSymmetricError,
    UnknownVariableError,
)
from estimation.models import ConstantVelocityModel, predict, relative_position_factor


def random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return a @ a.T + n * np.eye(n)


BLOCKS = [("T1", 4), ("S1", 2), ("T10", 4)]


@pytest.fixture
def gauss() -> InfoGaussian:
    rng = np.random.default_rng(3)
    return InfoGaussian(BLOCKS, random_spd(rng, 10), rng.normal(size=10))


def test_schur_marginal_equals_covariance_form(gauss: InfoGaussian) -> None:
    P = np.linalg.inv(gauss.information)
    mu = P @ gauss.information_vector
    m = gauss.marginal(["T10", "S1"])
    idx = np.r_[6:10, 4:6]
    assert np.max(np.abs(m.information - np.linalg.inv(P[np.ix_(idx, idx)]))) < 1e-10
    assert np.max(np.abs(m.mean() - mu[idx])) < 1e-10
    assert np.array_equal(m.information, m.information.T)


def test_prediction_equals_covariance_form() -> None:
    rng = np.random.default_rng(4)
    model = ConstantVelocityModel(dt=0.1, q=0.08)
    P = random_spd(rng, 4)
    mu = rng.normal(size=4)
    g = InfoGaussian.from_moments([("T1", 4)], mu, P)
    u = np.array([0.3, -0.2])
    pred = predict(g, "T1", model, u=u)
    P_pred = model.F @ P @ model.F.T + model.Q
    mu_pred = model.F @ mu + model.G @ u
    assert np.max(np.abs(pred.information - np.linalg.inv(P_pred))) < 1e-10
    assert np.max(np.abs(pred.mean() - mu_pred)) < 1e-10


def test_augmented_prediction_keeps_past() -> None:
    model = ConstantVelocityModel()
    g = InfoGaussian.from_moments([("T1", 4)], np.zeros(4), np.eye(4))
    aug = predict(g, "T1", model, keep_past_as="T1@0")
    assert set(aug.names) == {"T1", "T1@0"}
    assert np.allclose(aug.marginal(["T1"]).information, predict(g, "T1", model).information)


def test_names_match_exactly(gauss: InfoGaussian) -> None:
    assert gauss.dim_of("T1") == 4
    assert gauss.marginal(["T1"]).names == ("T1",)
    with pytest.raises(UnknownVariableError):
        gauss.marginal(["T"])
    with pytest.raises(UnknownVariableError):
        gauss.marginal(["T100"])


def test_results_invariant_to_variable_order(gauss: InfoGaussian) -> None:
    shuffled = gauss.reorder(["T10", "T1", "S1"])
    a = gauss.marginal(["T1", "S1"])
    b = shuffled.marginal(["T1", "S1"])
    assert a.max_abs_difference(b) < 1e-10
    factor = relative_position_factor("S1", "T10", [1.0, 2.0], np.diag([1.0, 10.0]))
    fa = gauss.add(factor).marginal(["T10"])
    fb = shuffled.add(factor).marginal(["T10"])
    assert fa.max_abs_difference(fb) < 1e-10


def test_add_subtract_round_trip(gauss: InfoGaussian) -> None:
    f = relative_position_factor("S1", "T1", [0.5, -1.0], np.diag([1.0, 10.0]))
    assert gauss.add(f).subtract(f).max_abs_difference(gauss) < 1e-12
    grown = gauss.add(relative_position_factor("x@1", "T1", [0, 0], np.eye(2)))
    assert grown.names == ("T1", "S1", "T10", "x@1")


def test_condition_matches_covariance_form(gauss: InfoGaussian) -> None:
    P = gauss.covariance()
    mu = gauss.mean()
    xb = np.array([0.3, -0.4])
    c = gauss.condition({"S1": xb})
    a, b = np.r_[0:4, 6:10], np.r_[4:6]
    mu_c = mu[a] + P[np.ix_(a, b)] @ np.linalg.solve(P[np.ix_(b, b)], xb - mu[b])
    assert np.max(np.abs(c.mean() - mu_c)) < 1e-10


def test_moments_round_trip() -> None:
    rng = np.random.default_rng(5)
    P, mu = random_spd(rng, 6), rng.normal(size=6)
    g = InfoGaussian.from_moments([("a", 2), ("b", 4)], mu, P)
    mean, cov = g.to_moments()
    assert np.allclose(mean, mu, atol=1e-12) and np.allclose(cov, P, atol=1e-10)


@pytest.mark.parametrize(
    ("lam", "eta", "error"),
    [
        (np.eye(3), np.zeros(2), DimensionMismatchError),
        (np.eye(2), np.zeros(3), DimensionMismatchError),
        (np.array([[1.0, np.nan], [np.nan, 1.0]]), np.zeros(2), NonFiniteError),
        (np.eye(2), np.array([np.inf, 0.0]), NonFiniteError),
        (np.array([[1.0, 0.5], [0.0, 1.0]]), np.zeros(2), NotSymmetricError),
    ],
)
def test_malformed_inputs_raise_typed_errors(lam, eta, error) -> None:
    with pytest.raises(error):
        InfoGaussian([("x", 2)], lam, eta)


def test_psd_checks() -> None:
    indefinite = InfoGaussian([("x", 2)], np.diag([1.0, -1.0]), np.zeros(2))
    with pytest.raises(NotPositiveDefiniteError):
        indefinite.require_psd()
    with pytest.raises(NotPositiveDefiniteError):
        InfoGaussian.zeros([("x", 2)]).require_pd()
    InfoGaussian.zeros([("x", 2)]).require_psd()
    with pytest.raises(NotPositiveDefiniteError):
        InfoGaussian.from_moments([("x", 2)], np.zeros(2), np.diag([1.0, -1.0]))
    with pytest.raises(NotPositiveDefiniteError):
        InfoGaussian([("x", 2), ("y", 2)], np.diag([1.0, 1.0, 0.0, 0.0]), np.zeros(4)).marginal(
            ["x"]
        )


def test_instances_are_immutable(gauss: InfoGaussian) -> None:
    with pytest.raises(ValueError):
        gauss.information[0, 0] = 5.0
    before = gauss.information.copy()
    gauss.add(relative_position_factor("S1", "T1", [0, 0], np.eye(2)))
    assert np.array_equal(before, gauss.information)
