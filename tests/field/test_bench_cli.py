"""``field bench`` (field/commands/bench.py): lists the benchmarks of benchmarks/, runs
one by name with its own options, refuses an unknown name."""

from __future__ import annotations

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
