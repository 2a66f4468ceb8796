"""``field bench`` (field/commands/bench.py): lists the benchmarks of benchmarks/, runs
one by name with its own options, refuses an unknown name."""

from __future__ import annotations

from typing import Any

import pytest

from field.cli import main
from field.commands.bench import BENCHMARKS, available


def test_with_no_name_it_lists_every_benchmark_with_its_purpose(
    capsys: pytest.CaptureFixture,
) -> None:
    assert main(["bench"]) == 0
    lines = capsys.readouterr().out.splitlines()
    scripts = sorted(p.stem for p in BENCHMARKS.glob("*.py") if not p.stem.startswith("_"))
    assert [line.split(":")[0].split(" ")[0] for line in lines] == scripts
    assert any(line.startswith("fusion_accuracy (fusion): Fusion accuracy") for line in lines)
    assert all(available()[name] for name in scripts)  # every script says what it measures


def test_a_benchmark_runs_by_name_with_its_own_options(capfd: pytest.CaptureFixture) -> None:
    assert main(["bench", "soak", "--help"]) == 0
    assert "--variants" in capfd.readouterr().out  # soak.py's own argparse answered


def test_an_unknown_benchmark_is_refused_with_the_names(capsys: pytest.CaptureFixture) -> None:
    assert main(["bench", "nope"]) == 2
    err = capsys.readouterr().err
    assert "no benchmark 'nope'" in err and "soak" in err and "fusion" in err


def _field_benchmark(monkeypatch: pytest.MonkeyPatch) -> Any:
    """benchmarks/field.py as a module (by path: the name ``field`` is the project's)."""
    import importlib.util

    monkeypatch.syspath_prepend(str(BENCHMARKS))  # its helpers (_paths, _fleet, ...)
    spec = importlib.util.spec_from_file_location("field_benchmark", BENCHMARKS / "field.py")
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_the_field_benchmark_times_the_run_inside_its_clock_samples(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A run paced at exactly 1x reads as 1.0x: the samples before sim time moved and
    after it stopped (up to a sampling period away from the start and end) are left out."""
    bench = _field_benchmark(monkeypatch)
    sampler = bench.Sampler.__new__(bench.Sampler)
    # held at 0 until wall 10.1, then 1 sim s per wall s until sim 5.0, sampled every 0.25 s
    walls = [10.0 + 0.25 * k for k in range(30)]
    sampler.clock_samples = [(w, min(5.0, max(0.0, w - 10.1))) for w in walls]
    w0, w1, s0, s1 = sampler.run_phase()
    assert (s1 - s0) / (w1 - w0) == pytest.approx(1.0)
    assert s0 > 0.0 and s1 < 5.0


def test_the_field_benchmark_keys_and_names_the_zenoh_threads_priorities(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``--resume`` matches runs by their plan entry, the Zenoh threads' SCHED_FIFO
    included, the robots' and sim_hw's (a run saved before a key is the row without it);
    the row says it."""
    bench = _field_benchmark(monkeypatch)
    old = {"speed": 1.0, "duration": 60.0, "sim_s": 60.0, "detector_latency_s": 0.05,
           "estimator_realtime": 10, "own_core": False}  # fmt: skip
    new = {**old, "zenoh_realtime": 11}
    sim = {**new, "sim_hw_zenoh_realtime": 11}
    dp = {**sim, "device_process": True}
    node = {**new, "node_realtime": 9}
    assert bench._row_key(old) == (1.0, 60.0, 0.05, 10, False, None, None, False, None)
    assert bench._row_key(new) == (1.0, 60.0, 0.05, 10, False, 11, None, False, None)
    assert bench._row_key(sim) == (1.0, 60.0, 0.05, 10, False, 11, 11, False, None)
    assert bench._row_key(dp) == (1.0, 60.0, 0.05, 10, False, 11, 11, True, None)
    assert bench._row_key(node) == (1.0, 60.0, 0.05, 10, False, 11, None, False, 9)
    assert bench._sched(old) == "SCHED_FIFO 10"
    assert bench._sched(new) == "SCHED_FIFO 10, Zenoh threads SCHED_FIFO 11"
    assert bench._sched(sim) == (
        "SCHED_FIFO 10, Zenoh threads SCHED_FIFO 11, sim_hw's Zenoh threads SCHED_FIFO 11"
    )
    assert bench._sched(dp).endswith("11, device process, sim_hw's Zenoh threads SCHED_FIFO 11")
    assert bench._sched(node).endswith("11, the node's other threads SCHED_FIFO 9")


def test_the_goal_rows_repeats_are_tabled_with_their_medians_and_the_worst(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``--repeats``: the goal row (the robot configs' runtime) and its repeats, one line
    each, the medians and the worst goal-column p99; other rows are not counted."""
    bench = _field_benchmark(monkeypatch)
    speed, duration, latency, rt, own, zrt, sim, dp, nrt = bench.GOAL_ROW

    def run(goal: tuple[float, float], here: float | None = 1.0) -> dict[str, Any]:
        lat = {"fast_zenoh_wall_ms": {}, "zenoh_e2e_ms": {"p99": 3.0}}
        if here is not None:
            lat["zenoh_here_ms"] = {"p99": here}
        return {
            "speed": speed, "duration": duration, "sim_s": duration,
            "detector_latency_s": latency, "estimator_realtime": rt, "own_core": own,
            "zenoh_realtime": zrt, "sim_hw_zenoh_realtime": sim, "device_process": dp,
            "node_realtime": nrt, "real_time_factor": 1.0, "load_avg_1m_after": 1.5,
            "robots": {
                robot: {"latency": {**lat, "fast_zenoh_wall_ms": {"p99": g}},
                        "node_latency": {"total": {"p99_ms": 2.0}}}
                for robot, g in zip(bench.ROBOTS, goal, strict=True)
            },
        }  # fmt: skip

    other = {**run((99.0, 99.0)), "node_realtime": None}
    report = {"runs": [other, run((10.0, 12.0))], "repeats": [run((14.0, 8.0), None)]}
    lines = bench._repeats_table(report)
    assert "| 1 | 1.000 | 10.0 / 12.0 | 2.0 / 2.0 | 3.0 / 3.0 | 1.0 / 1.0 | 1.50 |" in lines
    assert "| 2 | 1.000 | 14.0 / 8.0 | 2.0 / 2.0 | 3.0 / 3.0 | - / - | 1.50 |" in lines
    assert "| median | | 12.0 / 10.0 | 2.0 / 2.0 | 3.0 / 3.0 | - / - | |" in lines
    assert lines[-1] == "Worst goal-column p99 over these 2 runs: 14.0 ms."
    assert bench._repeats_table({"runs": [run((10.0, 12.0))]}) == []  # no repeats: no table
