"""Both GTSAM engines and the centralized reference on emulated sim_hw runs.

Runs (tests/slam/emulated.py): the default scenario's hall and robots, 8 s of sim
time, seeds 1-6; husky1 carries the VLP-16 (full 0.2 deg resolution, 10 Hz) and runs
the lidar-inertial engine, husky2 (no lidar) the wheel-GPS engine. Every measurement
comes from the device emulators' bytes through the real drivers (CAN base over a
python-can bus, MAVLink over UDP, Velodyne codec and assembler, detection codec).

Documented bounds (measured on these runs, 6 seeds, before this test was written):
- ATE (RMS over the engine's trajectory nodes): lidar-inertial 0.004-0.040 m (the
  same registering only keyframe scans, lidar_scans.py), bound 0.05 m; wheel-GPS on
  husky2 (GPS sigma 0.8 m) 0.08-0.19 m, bound 0.30 m.
- NEES of the joint 3-stamp marginal (dim 6), mean over runs, with
  ``noise_inflation = 1``: 14.4 (lidar-inertial; 14.1 when every scan was registered)
  and 13.5 (wheel-GPS), above the 95 % chi-square band [3.6, 9.1] for 6 runs: both
  engines are overconfident on this hardware (true wheel radius, track and slip differ
  from the drivers' nominal kinematics; constant IMU biases). ``INFLATION = 2`` (engine
  config ``noise_inflation``: every own factor's covariance x 2) brings both inside the
  band: 7.22 and 6.73. The former ``marginal_inflation = 2``, which scaled the reply
  instead, gave the same values (7.04 before the keyframe change, 6.73): the estimate
  does not depend on k and the marginal scales exactly by k. The test checks the
  inflated NEES and reports the raw one.
- Centralized reference (estimation/slam/reference.py, q = the scenario's 1e-4) on the
  engines' factors at face value (``noise_inflation = 1``): target-position NEES at
  each target's last grid state, 5 targets x 6 seeds, mean 1.44 against the band
  [1.35, 2.72] (slightly conservative; 1.33 with the k = 2 factors, which inflate the
  GPS too); its squared target error summed over seeds is below each robot's own
  solution on the same targets.
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest
from emulated import EmulatedRun, emulate, lidar_engine, lio_config, wheel_gps_engine

from estimation.metrics import chi2_bounds
from estimation.slam.base import SlamEngine
from estimation.slam.lidar_inertial import LidarInertialEngine
from estimation.slam.reference import CentralizedReference, RobotInput, TargetModel
from estimation.types import GpsFix, ImuSample, LidarScan

SEEDS = (1, 2, 3, 4, 5, 6)
DURATION = 8.0
INFLATION = 2.0
ATE_BOUND = {"lidar_inertial": 0.05, "wheel_gps": 0.30}
ROBOT_OF = {"lidar_inertial": "husky1", "wheel_gps": "husky2"}


def run_for(seed: int) -> EmulatedRun:
    return emulate(seed, DURATION, ("husky1", "husky2"), ("husky1",))


@lru_cache(maxsize=16)
def engines_for(seed: int, inflation: float = INFLATION) -> dict[str, SlamEngine]:
    run = run_for(seed)
    return {
        "lidar_inertial": lidar_engine(run, "husky1", inflation),
        "wheel_gps": wheel_gps_engine(run, "husky2", inflation),
    }


def ate(engine: SlamEngine, run: EmulatedRun, rid: str) -> float:
    traj = engine.trajectory()
    err = [p.position[:2] - run.robots[rid].truth_at(p.stamp)[:2] for p in traj]
    return float(np.sqrt(np.mean(np.sum(np.square(err), axis=1))))


def test_emulated_streams_come_through_the_drivers_at_full_rate() -> None:
    run = run_for(SEEDS[0])
    h1, h2 = run.robots["husky1"].counts, run.robots["husky2"].counts
    n = DURATION
    assert abs(h1["imu"] - 200 * n) <= 2 and abs(h1["can_odometry"] - 50 * n) <= 2
    assert abs(h1["gps"] - 10 * n) <= 2 and abs(h1["scans"] - 10 * n) <= 2
    assert h2["scans"] == 0 and h2["detections"] > 0 and h1["detections"] > 0
    scan = run.robots["husky1"].of_type(LidarScan)[3]
    assert 20_000 < len(scan.points) < 29_000  # a VLP-16 revolution in the hall
    assert 0.09 < float(scan.points["time"].max()) < 0.1


@pytest.mark.parametrize("name", sorted(ATE_BOUND))
def test_ate_within_documented_bound(name: str) -> None:
    errors = [ate(engines_for(s)[name], run_for(s), ROBOT_OF[name]) for s in SEEDS]
    assert max(errors) < ATE_BOUND[name], errors
    health = engines_for(SEEDS[0])[name].health()
    assert health["state"] == "ok", health


@pytest.mark.parametrize("name", sorted(ATE_BOUND))
def test_pose_marginals_are_consistent_over_seeds(name: str) -> None:
    """Joint marginal at 3 stamps (not node stamps: created by splitting) vs truth."""
    stamps = [0.4 * DURATION + 0.0123, 0.7 * DURATION + 0.0456, DURATION - 0.5]
    nees = []
    for seed in SEEDS:
        f = engines_for(seed)[name].pose_marginal(stamps)
        assert f.metadata["noise_inflation"] == f"{INFLATION:g}"
        mean = np.linalg.solve(f.information, f.information_vector)
        truth = np.concatenate([run_for(seed).robots[ROBOT_OF[name]].truth_at(s)[:2]
                                for s in stamps])
        e = mean - truth
        nees.append(float(e @ f.information @ e))
    lo, hi = chi2_bounds(len(SEEDS), 6)
    raw = INFLATION * float(np.mean(nees))  # information scales by 1 / inflation
    assert lo < np.mean(nees) < hi, (name, nees, "raw NEES", raw, (lo, hi))


def test_lidar_inertial_keeps_iSAM2_and_its_ledger_in_step() -> None:
    health = engines_for(SEEDS[0])["lidar_inertial"].health()
    engine = engines_for(SEEDS[0])["lidar_inertial"]
    assert isinstance(engine, LidarInertialEngine)
    assert health["factors"] == engine.graph.graph_factor_count()
    assert health["keyframes"] >= 5 and health["registration_failures"] == 0


def _degraded(measurements: list) -> list:
    """GPS outage 3-6 s, a 40-point scan at ~4 s, IMU silent 5.0-5.3 s."""
    out = []
    thinned = False
    for m in measurements:
        if isinstance(m, GpsFix) and 3.0 <= m.stamp < 6.0:
            continue
        if isinstance(m, ImuSample) and 5.0 <= m.stamp < 5.3:
            continue
        if isinstance(m, LidarScan) and m.stamp > 4.0 and not thinned:
            m = replace(m, points=m.points[:: max(1, len(m.points) // 40)][:40])
            thinned = True
        out.append(m)
    return out


def test_degraded_emulated_input_is_reported_not_raised() -> None:
    run = run_for(SEEDS[0])
    lio = LidarInertialEngine(lio_config(run, "husky1"))
    seen: set[str] = set()
    for m in _degraded(run.robots["husky1"].measurements):
        lio.ingest(m)
        seen.update(str(lio.health()["degradation"]).split(","))
    health = lio.health()
    assert health["scans_few_points"] == 1 and health["imu_degraded_edges"] >= 1
    assert {"lidar", "imu"} <= seen
    assert ate(lio, run, "husky1") < ATE_BOUND["lidar_inertial"]
    outage = wheel_gps_engine(replace(run, robots={
        "husky2": replace(run.robots["husky2"],
                          measurements=_degraded(run.robots["husky2"].measurements))}),
        "husky2")
    assert outage.health()["errors"] == 0 and outage.health()["imu_gaps"] >= 1
    assert ate(outage, run, "husky2") < ATE_BOUND["wheel_gps"]


# --------------------------------------------------------------------------- reference
def _solve(seed: int, robots: tuple[str, ...]) -> tuple[dict, dict]:
    run = run_for(seed)
    engines = engines_for(seed, 1.0)
    inputs = []
    for name, rid in ROBOT_OF.items():
        if rid not in robots:
            continue
        dets = [d for d in run.robots[rid].detections if 0.5 <= d.stamp <= DURATION - 0.1]
        export = engines[name].export_graph(sorted({d.stamp for d in dets}))
        inputs.append(RobotInput(rid, export, dets))
    # The emulated targets follow eq. 8 with the scenario's q (no scripted inputs).
    sol = CentralizedReference(inputs, TargetModel(dt=run.target_dt, q=1e-4)).solve()
    sq, nees = {}, {}
    for tid, means in sol.target_means.items():
        k = np.round(sol.target_times[tid] / run.target_dt).astype(int)
        e = (means - run.targets[tid][k])[:, [0, 2]]
        sq[tid] = float(np.sum(e**2))
        P = sol.target_covariances[tid][-1][np.ix_([0, 2], [0, 2])]
        nees[tid] = float(e[-1] @ np.linalg.solve(P, e[-1]))
    assert sol.final_error < sol.initial_error
    return sq, nees


def test_engine_exports_pickle_for_the_parallel_reference() -> None:
    """field.reference decodes each robot in its own process and sends the engine's
    export back: every factor an engine holds on its own (no tracking pose factors,
    which are Python CustomFactors and do not pickle) must pickle."""
    import pickle

    run = run_for(SEEDS[0])
    for name, engine in engines_for(SEEDS[0], 1.0).items():
        stamps = sorted({d.stamp for d in run.robots[ROBOT_OF[name]].detections
                         if 0.5 <= d.stamp <= DURATION - 0.1})[:5]  # fmt: skip
        export = engine.export_graph(stamps)
        copy = pickle.loads(pickle.dumps(export))
        assert len(copy.factors) == len(export.factors) > 0, name
        assert copy.values.size() == export.values.size(), name


def test_reference_beats_each_robot_alone_and_is_consistent() -> None:
    both_sq = {"husky1": 0.0, "husky2": 0.0}
    alone_sq = {"husky1": 0.0, "husky2": 0.0}
    nees: list[float] = []
    for seed in SEEDS:
        sq, n = _solve(seed, ("husky1", "husky2"))
        nees += list(n.values())
        for rid in alone_sq:
            sq_alone, _ = _solve(seed, (rid,))
            alone_sq[rid] += sum(sq_alone.values())
            both_sq[rid] += sum(sq[t] for t in sq_alone)  # the same targets
    for rid in alone_sq:
        assert both_sq[rid] <= alone_sq[rid], (rid, both_sq, alone_sq)
    lo, hi = chi2_bounds(len(nees), 2)
    assert lo < np.mean(nees) < hi, (nees, lo, hi)
