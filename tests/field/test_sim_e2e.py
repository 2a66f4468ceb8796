"""End to end: `field sim` runs sim_hw and two robot processes over real transports
(python-can-remote CAN, MAVLink over TCP, VLP-16 over UDP, Zenoh), the robots fuse
their common targets, the summary and report are written, and `field replay`
reproduces each robot's recorded estimates exactly from its raw device bytes, also
where the SLAM graph slides (the wheel-GPS robot runs a 3 s window here). The robots
reach each other and sim_hw through a Zenoh router here (``router: true``: ``field
router``, the robots its clients); tests/field/test_restart_e2e.py runs the default
peer mesh. The robots' drivers run in their device processes here
(``runtime.device_process``, field/device_host.py): replay from the raw frames they
relayed is exact too."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from field.cli import main
from field.config import SlamConfig, load_robot_config
from field.engines import effective_slam_config
from field.recorder import read_log
from field.sim import DEFAULT_FLEET

COMMON = ("t1", "t2", "t5")


#: the wheel-GPS robot's SLAM sliding window, short enough to slide in a 12 s run
WINDOW = {"window_s": 3.0, "window_step_s": 1.5}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    fleet = yaml.safe_load(DEFAULT_FLEET.read_text())
    for robot in fleet["robots"]:
        robot["runtime"] = {**robot.get("runtime", {}), "device_process": True}
        if robot["slam"]["engine"] == "wheel_gps":
            robot["slam"]["params"] = dict(WINDOW)
    fleet["router"] = True
    (out / "fleet.yaml").write_text(yaml.safe_dump(fleet))
    code = main(["sim", str(out / "fleet.yaml"), "--duration", "12", "--run-dir",
                 str(out / "run"), "--reference", "--json", str(out / "summary.json")])  # fmt: skip
    assert code == 0, (out / "run" / "husky1" / "process.log").read_text()[-3000:]
    return out


def test_both_robots_track_the_common_targets_consistently(run_dir: Path) -> None:
    summary = json.loads((run_dir / "summary.json").read_text())
    assert set(summary["robots"]) == {"husky1", "husky2"}
    for robot, targets in summary["robots"].items():
        for tid in COMMON:
            row = targets[tid]
            assert row["estimates"] >= 15, (robot, tid, row)
            assert row["rmse_vs_truth"] < 1.5, (robot, tid, row)
            # one run: a loose consistency check (4-D state), not a Monte Carlo bound
            assert row["nees_mean"] < 12.0, (robot, tid, row)
            # decentralized vs the centralized batch reference on the same data
            assert row["rmse_vs_centralized"] is not None
            assert row["rmse_vs_centralized"] < 1.0, (robot, tid, row)
    for tid in COMMON:  # the centralized batch estimate itself, against truth
        assert summary["centralized"][tid]["rmse_vs_truth"] < 1.0, summary["centralized"]
    assert summary["sim_s"] > 11.0 and summary["wall_s"] > 0 and summary["reference_s"] > 0


def test_the_reference_is_the_same_built_live_or_decoded_from_the_logs(
    run_dir: Path, tmp_path: Path
) -> None:
    """Each robot built its input while it ran (``reference_input.pkl``); re-decoding the
    logs, in parallel or in this process, or one robot's only, gives the same reference,
    bit for bit."""
    from field.reference import solve
    from field.reference_feed import REFERENCE_INPUT, input_source

    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["reference_inputs"] == {"husky1": "live", "husky2": "live"}
    robots = ["husky1", "husky2"]
    live = solve(run_dir / "run", robots)
    parallel = solve(run_dir / "run", robots, workers=2, from_logs=True)
    serial = solve(run_dir / "run", robots, workers=1, from_logs=True)
    mixed_run = tmp_path / "run"
    shutil.copytree(run_dir / "run", mixed_run)
    (mixed_run / "husky2" / REFERENCE_INPUT).unlink()
    assert [input_source(mixed_run / r) for r in robots] == ["live", "log"]
    mixed = solve(mixed_run, robots)
    assert set(live) == set(parallel) == set(serial) == set(mixed) and len(serial) >= 3
    for tid, (times, means) in serial.items():
        for other in (live, parallel, mixed):
            np.testing.assert_array_equal(other[tid][0], times)
            np.testing.assert_array_equal(other[tid][1], means)


def test_links_exchange_only_the_common_targets(run_dir: Path) -> None:
    summary = json.loads((run_dir / "summary.json").read_text())
    for name, link in summary["links"].items():
        assert link["messages"] >= 15, (name, link)
        assert link["rejected"] == 0
        assert link["bytes"] < 0.5 * link["bytes_homogeneous"], (name, link)
    assert set(summary["links"]) == {"husky1->husky2", "husky2->husky1"}


def test_the_robots_were_clients_of_the_router(run_dir: Path) -> None:
    run = run_dir / "run"
    log = (run / "router.log").read_text()
    assert "listening on tcp/127.0.0.1:" in log and "stopped" in log, log
    endpoint = log.split("listening on ", 1)[1].split()[0]
    for robot in ("husky1", "husky2"):
        zenoh = load_robot_config(run / robot / "launch.yaml").zenoh
        assert (zenoh.mode, zenoh.listen, zenoh.connect) == ("client", [], [endpoint])


def test_run_directory_holds_logs_truth_and_report(run_dir: Path) -> None:
    run = run_dir / "run"
    for name in ("truth.jsonl", "run.mcap", "summary.json", "report.html", "config.yaml"):
        assert (run / name).exists(), name
    for robot in ("husky1", "husky2"):
        # the effective config: every engine parameter, defaults filled in
        params = load_robot_config(run / robot / "config.yaml").slam.params
        assert {"window_s", "window_step_s", "noise_inflation"} <= set(params)
        topics = {m.topic for m in read_log(run / robot / "run.mcap")}
        assert f"/{robot}/journal" in topics and f"/{robot}/targets" in topics
        assert any(t.startswith(f"/{robot}/raw/base/") for t in topics)
    assert "husky1" in (run / "report.html").read_text()


@pytest.mark.parametrize("robot", ["husky1", "husky2"])
def test_replay_reproduces_the_recorded_estimates_exactly(run_dir: Path, robot: str) -> None:
    out = run_dir / f"replay-{robot}.json"
    assert main(["replay", str(run_dir / "run" / robot), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["identical"] and report["estimates"] == report["recorded"] > 10
    assert report["code_changes"] == []  # recorded by this very code


def test_replay_by_other_code_says_what_differs(
    run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Replaying with other code (here: a pretended gtsam release) still replays, and
    says the code differs, so a difference is not blamed on the log."""
    import field.replay
    from field.code_identity import code_identity

    other = {**code_identity(), "gtsam": "9.9.9"}
    monkeypatch.setattr(field.replay, "code_identity", lambda: other)
    out = tmp_path / "replay.json"
    assert main(["replay", str(run_dir / "run" / "husky1"), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["identical"]
    assert report["code_changes"] == [f"gtsam: {code_identity()['gtsam']} at the run, 9.9.9 now"]
    assert "not the code that recorded the run" in capsys.readouterr().out


def test_replay_of_an_older_run_directory_names_the_defaulted_params(
    run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A config.yaml without the engine's parameters (as before they were recorded):
    replayed with today's defaults (here the run's own, so still identical), and said."""
    old = tmp_path / "husky2"
    old.mkdir()
    (old / "run.mcap").symlink_to(run_dir / "run" / "husky2" / "run.mcap")
    config = yaml.safe_load((run_dir / "run" / "husky2" / "config.yaml").read_text())
    slam = config["slam"]
    bare = SlamConfig.model_validate({**slam, "params": {}})
    defaults = effective_slam_config(bare).params
    slam["params"] = {k: v for k, v in slam["params"].items() if v != defaults[k]}  # as given
    (old / "config.yaml").write_text(yaml.safe_dump(config))
    out = tmp_path / "replay.json"
    assert main(["replay", str(old), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["identical"] and "gps_outage_s" in report["defaulted_params"]
    assert "does not record" in capsys.readouterr().out
    assert main(["replay", str(run_dir / "run" / "husky2"), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["defaulted_params"] == []  # the run's own config.yaml


def test_replay_slides_the_slam_window_where_live_did(run_dir: Path) -> None:
    from field.replay import replay

    result = replay(run_dir / "run" / "husky2")
    assert result.slam_health["nodes_forgotten"] > 0
    assert not result.diverged and result.max_difference() == 0.0
