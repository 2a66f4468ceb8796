"""The reference's Gauss-Newton driver reaches GTSAM's Levenberg-Marquardt optimum and
falls back to LM where a Gauss-Newton step cannot be taken."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from estimation.slam import reference
from estimation.slam.reference import gauss_newton
from tests.slam.test_sparse_marginals import _loop_graph


def _custom_prior(key: int, target: np.ndarray) -> gtsam.CustomFactor:
    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        if H is not None:
            H[0] = np.eye(2)
        return values.atVector(key) - target

    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(2, 0.5), [key], error)


class _LmSpy:
    """Counts the Levenberg-Marquardt optimizers ``gauss_newton`` builds."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.built = 0
        real = gtsam.LevenbergMarquardtOptimizer

        def build(*args: object) -> gtsam.LevenbergMarquardtOptimizer:
            self.built += 1
            return real(*args)

        monkeypatch.setattr(reference.gtsam, "LevenbergMarquardtOptimizer", build)
        self.real = real


def test_gauss_newton_reaches_the_levenberg_marquardt_optimum(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    graph, values = _loop_graph()
    graph.add(_custom_prior(100, np.array([0.5, -0.5])))
    spy = _LmSpy(monkeypatch)
    mine = gauss_newton(graph, values)
    assert spy.built == 0  # converged by Gauss-Newton alone
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-12)
    theirs = spy.real(graph, values, params).optimize()
    assert graph.error(mine) < 1e-2 * graph.error(values)
    assert abs(graph.error(mine) - graph.error(theirs)) <= 1e-9 * graph.error(theirs)
    for key in [0, 5, 11]:
        np.testing.assert_allclose(
            mine.atPose2(key).matrix(), theirs.atPose2(key).matrix(), atol=1e-6)
    np.testing.assert_allclose(mine.atVector(100), theirs.atVector(100), atol=1e-6)


def test_an_indeterminate_step_falls_back_to_levenberg_marquardt(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Key 1's heading is held by nothing: Gauss-Newton's QR step is indeterminate; LM's
    damping solves it, and the translation goes where its factor says."""
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(gtsam.PoseTranslationPrior2D(1, np.array([3.0, -1.0]),
                                           gtsam.noiseModel.Isotropic.Sigma(2, 0.1)))
    values.insert(1, gtsam.Pose2(0.0, 0.0, 0.4))
    spy = _LmSpy(monkeypatch)
    result = gauss_newton(graph, values)
    assert spy.built == 1
    np.testing.assert_allclose(result.atPose2(1).translation(), [3.0, -1.0], atol=1e-6)
