"""`field soak` (field/soak.py, field/commands/soak.py): the growth slope, the verdict
on each criterion, and a short real soak of the default emulated fleet."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from field.cli import main
from field.sim import progress_sim_time
from field.soak import MIN_SAMPLES, Criteria, growth, judge


def _series(slope_mb_per_min: float, n: int = 30, every: float = 2.0) -> list[tuple[float, ...]]:
    """(wall s, RSS MB, CPU s): a start-up jump in the first third, then a straight line."""
    rows = []
    for i in range(n):
        t = i * every
        start_up = 100.0 if i >= n // 6 else 10.0
        rows.append((t, start_up + slope_mb_per_min * t / 60, 0.5 * t))
    return rows


def _backlog(**over: Any) -> dict[str, Any]:
    b = {"samples": 20, "lag_s_max": 0.1, "growing": False, "queue_max": 5, "links": {}}
    return {**b, **over}


def _summary(nees: float = 4.0) -> dict[str, Any]:
    return {"robots": {"husky1": {"t1": {"nees_mean": nees}}}}


def test_growth_is_the_slope_after_the_warm_up_and_cpu_the_cores_used() -> None:
    g = growth(_series(2.0), 1 / 3)
    assert g["growth_mb_per_min"] == pytest.approx(2.0)
    assert g["growth_mb_per_hour"] == pytest.approx(120.0)
    assert g["cpu_cores"] == pytest.approx(0.5)
    assert g["rss_first_mb"] == 10.0 and g["rss_max_mb"] == g["rss_last_mb"]


def test_growth_is_not_judged_from_too_few_samples() -> None:
    g = growth(_series(2.0, n=MIN_SAMPLES), 1 / 3)
    assert math.isnan(g["growth_mb_per_hour"])
    verdict = judge({"husky1": g}, {"husky1": _backlog()}, _summary(), {"sim": 0}, Criteria())
    assert not verdict.passed
    assert "not judged" in verdict.failures[0] and "run longer" in verdict.failures[0]


def test_a_run_within_every_criterion_passes() -> None:
    processes = {"husky1": growth(_series(0.5), 1 / 3)}  # 30 MB/h
    verdict = judge(processes, {"husky1": _backlog()}, _summary(), {"sim": 0}, Criteria())
    assert verdict.passed and verdict.failures == []


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"slope": 5.0}, "RSS grows 300 MB/h > 100 MB/h"),
        ({"backlog": _backlog(lag_s_max=0.9)}, "lag reached 0.90 s > 0.5 s"),
        ({"backlog": _backlog(lag_s_max=math.nan)}, "no SLAM watermark"),
        ({"backlog": _backlog(growing=True, queue_max=900)}, "event queue growing (max 900)"),
        ({"backlog": _backlog(samples=0)}, "no backlog health records"),
        (
            {"backlog": _backlog(links={"husky2": {"degraded_at": 12.5, "rule": "hs_ci",
                                                   "reason": "no acknowledgement"}})},
            "husky1->husky2: degraded to hs_ci at 12.5 s: no acknowledgement",
        ),
        ({"summary": _summary(nees=40.0)}, "husky1/t1: NEES mean 40.0 > 12"),
        ({"summary": None}, "no summary.json"),
        ({"code": 1}, "sim exited with 1"),
    ],
)  # fmt: skip
def test_each_criterion_fails_the_run_and_says_how(change: dict[str, Any], words: str) -> None:
    processes = {"husky1": growth(_series(change.get("slope", 0.5)), 1 / 3)}
    verdict = judge(
        processes,
        {"husky1": change.get("backlog", _backlog())},
        change["summary"] if "summary" in change else _summary(),
        {"sim": change.get("code", 0)},
        Criteria(),
    )
    assert not verdict.passed
    assert len(verdict.failures) == 1 and words in verdict.failures[0], verdict.failures


def test_a_short_lived_helper_of_a_node_is_listed_not_judged() -> None:
    """A node may run a helper for a moment (a child seen in one sample): no leak to
    judge; the node itself, seen as briefly, is still a failure."""
    processes = {
        "husky1": growth(_series(0.5), 1 / 3),
        "husky1/child42": growth(_series(0.5, n=1), 1 / 3),
    }
    verdict = judge(processes, {"husky1": _backlog()}, _summary(), {"sim": 0}, Criteria())
    assert verdict.passed
    processes["husky1"] = growth(_series(0.5, n=1), 1 / 3)
    verdict = judge(processes, {"husky1": _backlog()}, _summary(), {"sim": 0}, Criteria())
    assert len(verdict.failures) == 1
    assert verdict.failures[0].startswith("husky1: memory growth not judged")


def test_a_run_without_a_sampled_process_fails() -> None:
    verdict = judge({}, {}, _summary(), {"sim": 0}, Criteria())
    assert verdict.failures == ["no robot process was sampled (see the sim's console, sim.log)"]


def test_a_missing_fleet_config_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["soak", str(tmp_path / "nope.yaml"), "--run-dir", str(tmp_path / "r")]) == 2
    assert "no fleet config" in capsys.readouterr().err


def test_a_short_soak_of_the_default_fleet_samples_judges_and_reports(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    """12 sim s: memory still grows from start-up then, so the growth bound is opened
    here; lag, links, NEES and exit codes keep their default bounds. Off a terminal,
    field sim's progress is a plain line in its log, which the soak follows."""
    run_dir = tmp_path / "soak"
    code = main(["soak", "--duration", "12", "--every", "0.25", "--run-dir", str(run_dir),
                 "--max-growth-mb-per-h", "1e6"])  # fmt: skip
    result = json.loads((run_dir / "soak.json").read_text())
    assert code == 0, (result["failures"], (run_dir / "sim.log").read_text()[-3000:])
    assert result["passed"] and result["failures"] == []
    assert {"husky1", "husky1/worker", "husky2"} <= set(result["processes"])
    for name, p in result["processes"].items():
        if name.split("/")[-1].startswith("child"):
            continue  # a short-lived helper of a node (listed, not judged)
        assert p["samples_after_warmup"] >= MIN_SAMPLES, name
        if not name.endswith("resource_tracker"):
            assert p["rss_max_mb"] > 20, name  # a Python process with numpy and GTSAM
        assert math.isfinite(p["growth_mb_per_hour"]), name
    for robot in ("husky1", "husky2"):
        b = result["backlog"][robot]
        assert b["samples"] >= 8 and b["lag_s_max"] <= 0.5, (robot, b)
        assert b["links"] and all(link["degraded_at"] is None for link in b["links"].values())
    assert (run_dir / "summary.json").is_file()  # field sim's own outputs are there too
    assert "passed" in (run_dir / "soak.md").read_text()
    assert progress_sim_time((run_dir / "sim.log").read_text()) == 12.0
    assert "field soak: sim time 12.0 / 12 s" in capsys.readouterr().err
