"""``noise_inflation`` k: the engines' own factors x k, pose factors and replies at face value.

Checks (lidar_inertial.py / wheel_gps.py "Noise inflation"): an ``ImuFactor``'s
preintegrated covariance scales exactly by k; on an emulated run (IMU, wheel, GPS,
lidar registration, priors) an engine with k = 2 has the estimate of k = 1, the same
GPS decisions and exactly k times its marginal and ``pose()`` covariance; a pose
factor added to it raises the reply's information by its full Λ (not Λ/k).
"""

from __future__ import annotations

from collections.abc import Callable

import gtsam
import numpy as np
import pytest
from emulated import emulate, lio_config, perturbed_start

from estimation.slam.base import SlamEngine, SlamError
from estimation.slam.imu_chain import ImuBuffer, ImuConfig
from estimation.slam.lidar_inertial import LidarInertialEngine, LioConfig
from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine
from estimation.types import ImuSample, PoseFactor

K = 2.0
STAMPS = (3.2123, 5.6456, 7.5)  # between nodes: created by splitting


def _run():
    return emulate(1, 8.0, ("husky1", "husky2"), ("husky1",))


def _lidar(k: float) -> SlamEngine:
    return LidarInertialEngine(lio_config(_run(), "husky1", k))


def _wheel(k: float) -> SlamEngine:
    run = _run()
    start = perturbed_start(run.robots["husky2"], run.seed, 0.1, 0.05)
    return WheelGpsEngine(WheelGpsConfig(datum=run.datum, initial_pose=start, noise_inflation=k,
                                         use_imu_attitude=True))  # yaw factors too


ENGINES: dict[str, tuple[Callable[[float], SlamEngine], str]] = {
    "lidar_inertial": (_lidar, "husky1"),
    "wheel_gps": (_wheel, "husky2"),
}
GPS_COUNTERS = ("gps_used", "gps_gated_out", "gps_rejected", "gps_accepted", "gps_reacquired")


def test_imu_factor_covariance_scales_exactly() -> None:
    rng = np.random.default_rng(3)
    buffers = [ImuBuffer(ImuConfig(), scale) for scale in (1.0, K)]
    for i in range(60):
        gap = 0.08 if i >= 30 else 0.0  # one gap: the degraded parameters too
        accel = np.array([0.0, 0.0, 9.81]) + rng.normal(0, 0.2, 3)
        sample = ImuSample(0.005 * i + gap, rng.normal(0, 0.1, 3), accel)
        assert all(b.add(sample) for b in buffers)
    bias, R = gtsam.imuBias.ConstantBias(), gtsam.Rot3.Yaw(0.3)
    for t0, t1, degraded in ((0.0, 0.1, False), (0.1, 0.25, True)):
        (p1, d1), (pk, dk) = (b.preintegrate(t0, t1, bias, R) for b in buffers)
        assert d1 == dk == degraded
        np.testing.assert_allclose(pk.preintMeasCov(), K * p1.preintMeasCov(), rtol=1e-12)


@pytest.fixture(scope="module", params=sorted(ENGINES))
def pair(request: pytest.FixtureRequest) -> tuple[str, SlamEngine, SlamEngine]:
    make, robot = ENGINES[request.param]
    engines = make(1.0), make(K)
    for m in _run().robots[robot].measurements:
        for engine in engines:
            engine.ingest(m)
    return request.param, *engines


def test_estimate_and_gps_decisions_do_not_depend_on_k(pair) -> None:
    _, plain, inflated = pair
    a, b = plain.trajectory(), inflated.trajectory()
    assert len(a) == len(b) > 10
    for p, q in zip(a, b, strict=True):
        assert p.stamp == q.stamp
        np.testing.assert_allclose(q.position, p.position, rtol=0, atol=1e-7)  # roundoff
    ha, hb = plain.health(), inflated.health()
    counters = [c for c in GPS_COUNTERS if c in ha]
    assert counters and all(ha[c] == hb[c] for c in counters), (ha, hb)
    assert sum(int(ha[c]) for c in ("gps_used", "gps_accepted") if c in ha) > 3
    assert ha.get("yaw_factors", 1) == hb.get("yaw_factors", 1) > 0


def test_marginal_and_pose_covariance_are_exactly_k_times(pair) -> None:
    name, plain, inflated = pair
    fa, fb = plain.pose_marginal(STAMPS), inflated.pose_marginal(STAMPS)
    assert fb.metadata["noise_inflation"] == f"{K:g}" and fb.metadata["engine"] == name
    assert "noise_inflation" in fb.metadata["covariance"]
    np.testing.assert_allclose(K * fb.information, fa.information, rtol=1e-6)
    np.testing.assert_allclose(
        np.linalg.solve(fb.information, fb.information_vector),
        np.linalg.solve(fa.information, fa.information_vector), rtol=0, atol=1e-7,
    )
    for s in STAMPS:
        ca, cb = plain.pose(s).covariance, inflated.pose(s).covariance
        assert ca is not None and cb is not None
        np.testing.assert_allclose(cb[:2, :2], K * ca[:2, :2], rtol=1e-6)


def test_pose_factor_enters_at_full_weight(pair) -> None:
    """Information about the current estimate (no pull): the reply's Λ grows by Λ_δ, to
    the engines' nonlinearity (measured 2e-4 relative; the former reply inflation gave
    Λ_δ / k, 50 % off)."""
    _, _, inflated = pair
    stamp = STAMPS[1]
    before = inflated.pose_marginal([stamp])
    mean = np.linalg.solve(before.information, before.information_vector)
    lam = np.array([[40.0, 5.0], [5.0, 20.0]])
    inflated.add_pose_factor(PoseFactor((stamp,), lam, lam @ mean, {"factor_id": "t/0"}))
    after = inflated.pose_marginal([stamp])
    np.testing.assert_allclose(after.information - before.information, lam, rtol=1e-3)


@pytest.mark.parametrize("config", [
    lambda: LioConfig(noise_inflation=0.5),
    lambda: WheelGpsConfig(datum=_run().datum, noise_inflation=0.0),
])
def test_inflation_below_one_is_refused(config) -> None:
    cfg = config()
    with pytest.raises(SlamError, match="noise_inflation"):
        (LidarInertialEngine if isinstance(cfg, LioConfig) else WheelGpsEngine)(cfg)
