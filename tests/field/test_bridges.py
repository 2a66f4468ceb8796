"""The ROS bridges wired into a robot run (field/bridges.py) on real middleware.

- ROS 2: a robot process (sim_hw in-process for husky2, ``field.run.start_robot`` with
  ``bridge.ros2``) and an independent plain-rclpy probe process, FastRTPS on loopback
  (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, a domain id of this run); the probe checks
  the robot's SLAM Odometry, target estimates with covariance, ellipses and diagnostics,
  and drives the robot through ``cmd_vel``, then publishes detections of a target only it
  sees (``t9``) on ``detections``: the robot fuses them as device ``ros2_detections``, and
  ``field replay`` of its run directory gives the same estimates.
- ROS 1, on a real roscore: the same robot with ``bridge.ros1`` and an independent rospy
  probe that publishes detections of ``t9`` (device ``ros1_detections``: fused, replay
  exact, stamps are the header stamps); and a lidar robot run with ``slam.engine:
  lio_sam`` against the LIO-SAM double of tests/bridge, whose ``field replay`` (no ROS)
  reproduces the estimates and the engine's state exactly.
- Config errors: ROS 1 and ROS 2 in one process, missing master URI / datum / params.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from field.bridges import check_bridges, start_lio_sam
from field.config import BridgeConfig, ConfigError, RobotConfig, SlamConfig

HERE = Path(__file__).parent
ROOT = HERE.parent.parent
BRIDGE_TESTS = ROOT / "tests" / "bridge"
NS = f"/husky2_{os.getpid()}"  # unique: other runs may share the domain id


def _last_json(text: str) -> dict[str, Any]:
    return json.loads(text.strip().splitlines()[-1])  # type: ignore[no-any-return]


def _robot_with_probe(env: dict[str, str], run_dir: Path, ns: str, ros: str) -> tuple[dict, dict]:
    """The husky2 robot process with bridge ``ros`` and its probe: (probe, robot) summaries."""
    probe_script = "bridges_probe_proc.py" if ros == "ros2" else "bridges_ros1_probe_proc.py"
    robot = subprocess.Popen(
        [sys.executable, str(HERE / "bridges_robot_proc.py"), str(run_dir), ns, ros], env=env,
        cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        probe = subprocess.run(
            [sys.executable, str(HERE / probe_script), ns, "husky2"],
            env=env, capture_output=True, text=True, timeout=90,
        )  # fmt: skip
    finally:
        out, err = robot.communicate(input="", timeout=60)
    assert probe.returncode == 0, f"probe failed: {probe.stderr[-3000:]}"
    assert robot.returncode == 0, f"robot failed: {err[-3000:]}"
    summary = _last_json(out)
    summary["run_dir"] = str(run_dir / "husky2")
    return _last_json(probe.stdout), summary


@pytest.fixture(scope="module")
def ros2_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[dict, dict]]:
    env = dict(os.environ)
    env.update(
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(101 + os.getpid() % 100),
        PYTHONPATH=str(ROOT),
    )
    env.pop("ROS_LOCALHOST_ONLY", None)
    yield _robot_with_probe(env, tmp_path_factory.mktemp("bridges"), NS, "ros2")


def test_slam_pose_published_in_map_with_its_covariance(ros2_run: tuple) -> None:
    probe, robot = ros2_run
    first = probe["first_pose"]
    assert first is not None, "no slam/odometry received: DDS discovery failed on loopback"
    assert (first["frame"], first["child"]) == ("map", "husky2/base_link")
    stamps = np.array(probe["stamps"])
    assert len(stamps) >= 4 and np.all(np.diff(stamps) > 0)
    assert len(stamps) >= 0.7 * (stamps[-1] - stamps[0]) / 0.5  # ~one per round (0.5 s)
    # husky2 starts at (5, 0) in the scenario; wheel_gps anchors it there
    assert math.dist(first["xy"], [5.0, 0.0]) < 2.0
    cov = np.array(first["cov"]).reshape(6, 6)
    # wheel_gps's pose() gives its covariance (world ENU, ROS order): x/y GPS-anchored
    assert np.allclose(cov, cov.T) and 0.0 < cov[0, 0] < 100.0 and 0.0 < cov[1, 1] < 100.0, cov
    note = probe["diagnostics"][f"{NS}/pose_covariance"]
    assert note["level"] == 0 and "the engine's pose covariance" in note["message"], note
    assert robot["sink_errors"] == {} and robot["node_error"] is None


def test_target_estimates_arrive_with_covariance(ros2_run: tuple) -> None:
    probe, _ = ros2_run
    targets = probe["targets"]
    assert set(targets) == {"t1", "t2", "t4", "t5", "t9"}, sorted(targets)
    seen = 0
    for tid, t in targets.items():
        assert t["frame"] == "map"
        pos = np.array(t["pose_cov"]).reshape(6, 6)[:2, :2]
        vel = np.array(t["twist_cov"]).reshape(6, 6)[:2, :2]
        for block in (pos, vel):
            assert np.all(np.isfinite(block)) and np.allclose(block, block.T), tid
            assert np.linalg.eigvalsh(block).min() > 0.0, tid
        seen += int(np.trace(pos) < 2 * 100.0)  # detections shrank it below the prior
    assert seen >= 2, targets  # t1, t2, t5 start inside husky2's detector range
    assert len(probe["markers"]) == 5, probe["markers"]


def test_diagnostics_carry_the_run_health(ros2_run: tuple) -> None:
    probe, _ = ros2_run
    diag = probe["diagnostics"]
    assert diag[f"{NS}/slam"]["values"]  # the engine's own health counters
    assert float(diag[f"{NS}/tracking"]["values"]["tracking_time"]) > 0.0
    assert any(name.startswith(f"{NS}/device/") for name in diag)
    bridge_status = diag[f"{NS}/ros2_bridge"]
    assert bridge_status["level"] == 0 and "/tf_static" in bridge_status["values"]["tf"]


def test_cmd_vel_drives_the_base(ros2_run: tuple) -> None:
    probe, robot = ros2_run
    assert robot["forwarded"]["forwarded"] >= 30  # 10 Hz for 4 s
    assert set(robot["forwarded"]) == {"forwarded"}  # no failures, stopped once
    before, after = probe["pose_before_drive"], probe["pose_after_drive"]
    moved = math.dist(before["xy"], after["xy"])
    assert 1.0 < moved < 3.5, moved  # 0.5 m/s for 4 s, from the SLAM pose
    cmd = probe["diagnostics"][f"{NS}/cmd_vel"]
    assert cmd["message"] == "forwarded to the base"


def test_ros2_detections_are_fused(ros2_run: tuple) -> None:
    probe, robot = ros2_run
    sent = probe["detections_sent"]
    assert sent >= 15, probe  # 4 Hz for 5 s
    # every valid one was recorded and injected; the wrong-frame one never reached the node
    assert robot["detections"] == {"injected": sent}, robot["detections"]
    bridge = probe["diagnostics"][f"{NS}/ros2_bridge"]["values"]
    assert bridge["rejected detections: frame 'map' is not 'husky2/base_link_enu'"] == "1"
    track = probe["t9_track"]
    before, after = track[probe["t9_before"] - 1], track[-1]
    assert before[2] > 50.0  # still the prior (variance 100 per axis by default)
    assert math.dist(after[:2], probe["target_world"]) < 0.5, (after, probe["target_world"])
    # fused ~20 times at R = 0.04 per axis: what is left is mostly the robot's own pose
    # uncertainty (GPS-anchored wheel odometry) and the conservative model's process noise
    assert after[2] < min(5.0, 0.05 * before[2]), (before, after)


def test_replay_of_the_ros2_run_is_exact(ros2_run: tuple) -> None:
    from field.recorder import read_log
    from field.replay import replay

    _, robot = ros2_run
    run_dir = Path(robot["run_dir"])
    raw = [m for m in read_log(run_dir / "run.mcap", {"/husky2/raw/ros2_detections/detections"})]
    assert len(raw) == robot["detections"]["injected"]
    result = replay(run_dir)
    assert result.diverged == []
    assert len(result.estimates) > 0 and result.max_difference() == 0.0
    assert any(tid == "t9" and np.trace(c[::2, ::2]) < 5.0 for _, tid, _, c in result.estimates)


# ---------------------------------------------------------------------------- ROS 1
@pytest.fixture(scope="module")
def ros1_env(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    sys.path.insert(0, str(BRIDGE_TESTS))
    try:
        from ros1_master import roscore
    finally:
        sys.path.remove(str(BRIDGE_TESTS))
    with roscore(tmp_path_factory.mktemp("ros_home")) as env:
        yield env


NS1 = "/husky2"  # this roscore is private to this module


@pytest.fixture(scope="module")
def ros1_run(ros1_env: dict[str, str], tmp_path_factory: pytest.TempPathFactory) -> Iterator:
    env = {**ros1_env, "PYTHONPATH": f"{ROOT}:{BRIDGE_TESTS}"}
    yield _robot_with_probe(env, tmp_path_factory.mktemp("bridges_ros1"), NS1, "ros1")


def test_ros1_detections_are_fused(ros1_run: tuple) -> None:
    probe, robot = ros1_run
    assert probe["connected"] and probe["first_pose"]["frame"] == "map", probe
    sent = len(probe["sent_stamps"])
    assert sent >= 15, probe  # 4 Hz for 5 s
    # the wall-clock stamped one passed the mapping but is not on the robot's (sim) clock
    assert robot["detections"] == {"injected": sent, "rejected: stamp not on the robot clock": 1}
    bridge = probe["diagnostics"]["husky2/ros1_bridge"]
    assert bridge["accepted detections"] == str(sent + 1), bridge
    assert bridge["rejected detections: frame 'map' is not 'husky2/base_link_enu'"] == "1"
    assert bridge["rejected detections: detection values must be finite"] == "1"
    assert probe["diagnostics"]["husky2/ros1_detections"]["injected"] == str(sent)
    track = probe["t9_track"]
    assert probe["t9_before"] >= 1, probe
    before, after = track[probe["t9_before"] - 1], track[-1]
    assert before[2] > 50.0  # still the prior (variance 100 per axis by default)
    assert math.dist(after[:2], probe["target_world"]) < 0.5, (after, probe["target_world"])
    assert after[2] < min(5.0, 0.05 * before[2]), (before, after)
    assert robot["sink_errors"] == {} and robot["node_error"] is None


def test_replay_of_the_ros1_run_is_exact_with_the_header_stamps(ros1_run: tuple) -> None:
    from drivers.detections import decode
    from field.recorder import read_log
    from field.replay import replay

    probe, robot = ros1_run
    run_dir = Path(robot["run_dir"])
    raw = list(read_log(run_dir / "run.mcap", {"/husky2/raw/ros1_detections/detections"}))
    assert len(raw) == robot["detections"]["injected"]
    stamps = [decode(bytes(m.message.data))[1].stamp for m in raw]
    np.testing.assert_allclose(stamps, probe["sent_stamps"], rtol=0.0, atol=1e-9)
    receipt = [float(m.message.stamp_s) for m in raw]  # the raw frame: node clock at receipt
    assert all(r < s for r, s in zip(receipt, stamps, strict=True))  # sent 1 s ahead
    result = replay(run_dir)
    assert result.diverged == []
    assert len(result.estimates) > 0 and result.max_difference() == 0.0
    assert any(tid == "t9" and np.trace(c[::2, ::2]) < 5.0 for _, tid, _, c in result.estimates)


@pytest.fixture(scope="module")
def lio_sam_run(ros1_env: dict[str, str], tmp_path_factory: pytest.TempPathFactory) -> dict:
    env = {**ros1_env, "PYTHONPATH": f"{ROOT}:{BRIDGE_TESTS}"}
    run_dir = tmp_path_factory.mktemp("lio_sam_run")
    double = subprocess.Popen(
        [sys.executable, str(BRIDGE_TESTS / "lio_sam_double_node.py"), "husky1", "0", "0", "1"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        result = subprocess.run(
            [sys.executable, str(HERE / "bridges_lio_sam_proc.py"), str(run_dir)],
            env=env, cwd=ROOT, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    finally:
        double.terminate()
        double_log, _ = double.communicate(timeout=10)
    assert result.returncode == 0, f"{result.stderr[-3000:]}\ndouble:\n{double_log[-2000:]}"
    out = _last_json(result.stdout)
    out["run_dir"] = str(run_dir / "husky1")
    return out


def test_lio_sam_run_consumes_lio_sam_outputs_as_a_device(lio_sam_run: dict) -> None:
    from field.recorder import read_log

    out = lio_sam_run
    assert out["engine"] == "LioSamEngine" and out["connected"]
    assert "did not subscribe" in out["not_running"] and "nobody" in out["not_running"]
    assert out["node_error"] is None and out["sink_errors"] == {}
    health = out["health"]
    assert health["scans_sent"] >= 50 and health["imu_sent"] >= 1000, health
    assert health["odometry_received"] >= 30 and health["keyframes"] >= 4, health
    log = Path(out["run_dir"]) / "run.mcap"
    raw = list(read_log(log, {"/husky1/raw/lio_sam/odometry", "/husky1/raw/lio_sam/path"}))
    # every message recorded, decoded, queued; none lost before the node was attached; the
    # double keeps publishing while the robot stops: those are counted, not recorded
    counts = dict(out["lio_sam"])
    assert counts.pop("injected") == len(raw) and set(counts) <= {"ignored: closed"}, counts
    consumed = [
        m.message.index for m in read_log(log, {"/husky1/journal"}) if m.message.source == "lio_sam"
    ]
    assert consumed == list(range(len(consumed))) and len(consumed) >= 0.8 * len(raw)
    # horizon = what LIO-SAM mapped: it keeps up with the run and never runs ahead of it,
    # so tracking does not pass the sim detector's detections (a horizon at the
    # extrapolation limit, 2 s ahead of the data, made 92 of 95 late)
    assert out["sim_s"] - 5.0 < out["horizon"] <= out["sim_s"]
    counts = out["estimator"]
    used, late = counts.get("detections_used", 0), counts.get("detections_late", 0)
    assert used >= 10 and late <= 0.1 * (used + late), counts
    cov = np.array(out["marginal_at_last_keyframe"])
    assert np.all(np.isfinite(cov)) and np.linalg.eigvalsh(cov).min() > 0.0


def test_field_replay_of_the_lio_sam_run_is_exact_without_ros(lio_sam_run: dict) -> None:
    code = (
        "import json, sys\n"
        "from field.replay import replay\n"
        f"r = replay({lio_sam_run['run_dir']!r})\n"
        "print(json.dumps({'max': r.max_difference(), 'diverged': r.diverged,\n"
        "    'slam': r.slam_health,\n"
        "    'estimates': len(r.estimates), 'rospy': 'rospy' in sys.modules,\n"
        "    'ros_msgs': sorted(m for m in sys.modules if m.endswith('_msgs'))}))\n"
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROS_")}
    done = subprocess.run(
        [sys.executable, "-c", code], env={**env, "PYTHONPATH": str(ROOT)}, cwd=ROOT,
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    out = _last_json(done.stdout)
    assert out["rospy"] is False and out["ros_msgs"] == []  # no ROS at all in replay
    assert out["diverged"] == [] and out["estimates"] > 0
    assert out["max"] == 0.0
    # the engine's state too: same LIO-SAM outputs, keyframes, GPS gate, pose factors
    live = {k: v for k, v in lio_sam_run["health"].items() if k != "link"}
    assert {k: v for k, v in out["slam"].items() if k != "link"} == live
    assert out["slam"]["link"].startswith("none")


# ---------------------------------------------------------------------------- config
def _robot(**overrides: Any) -> RobotConfig:
    data: dict[str, Any] = {
        "id": "husky1",
        "slam": {"engine": "lio_sam", "datum": {"latitude_deg": 45.0, "longitude_deg": 7.0}},
        "tracking": {"targets": ["t1"]},
    }
    data.update(overrides)
    return RobotConfig.model_validate(data)


def test_ros2_with_lio_sam_refused_naming_both_keys() -> None:
    config = _robot(bridge={"ros2": True, "ros1_master_uri": "http://127.0.0.1:11311"})
    with pytest.raises(ConfigError) as err:
        check_bridges(config, "robot.yaml")
    assert err.value.key == "bridge.ros2" and "lio_sam" in str(err.value)
    with pytest.raises(ConfigError, match=r"bridge\.ros2"):
        start_lio_sam(config.slam, config.bridge, config.id)


def test_ros1_and_ros2_together_refused() -> None:
    config = _robot(
        slam={"engine": "wheel_gps", "datum": {"latitude_deg": 45.0, "longitude_deg": 7.0}},
        bridge={"ros2": True, "ros1": True, "ros1_master_uri": "http://127.0.0.1:11311"},
    )
    with pytest.raises(ConfigError, match=r"bridge\.ros2 and bridge\.ros1 are both true"):
        check_bridges(config)


@pytest.mark.parametrize(
    ("slam", "bridge", "key"),
    [
        ({}, {}, "bridge.ros1_master_uri"),
        ({"datum": None}, {"ros1_master_uri": "http://127.0.0.1:1"}, "slam.datum"),
        ({"params": {"gps_cov": 1.0}}, {"ros1_master_uri": "http://127.0.0.1:1"},
         "slam.params.gps_cov"),
    ],
)  # fmt: skip
def test_lio_sam_settings_missing_or_wrong(slam: dict, bridge: dict, key: str) -> None:
    base = {"engine": "lio_sam", "datum": {"latitude_deg": 45.0, "longitude_deg": 7.0}}
    with pytest.raises(ConfigError) as err:
        start_lio_sam(SlamConfig.model_validate({**base, **slam}), BridgeConfig(**bridge), "r")
    assert err.value.key == key


def test_ros1_outputs_need_a_master() -> None:
    config = _robot(
        slam={"engine": "wheel_gps", "datum": {"latitude_deg": 45.0, "longitude_deg": 7.0}},
        bridge={"ros1": True},
    )
    with pytest.raises(ConfigError) as err:
        check_bridges(config)
    assert err.value.key == "bridge.ros1_master_uri" and "bridge.ros1" in err.value.problem
