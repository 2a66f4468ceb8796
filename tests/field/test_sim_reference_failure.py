"""A centralized reference that cannot be solved is reported, not raised: `field sim`
still writes the run's summary, fleet log and report, and its exit code says it."""

from __future__ import annotations

from pathlib import Path

import pytest

from field.commands.sim import solve_reference


def test_a_reference_that_fails_is_returned_as_an_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "husky1").mkdir()  # a robot directory without config or log
    reference, seconds, error = solve_reference(tmp_path, ["husky1"])
    assert reference is None and seconds >= 0.0
    assert error is not None and "config.yaml" in error
    assert "the centralized reference failed" in capsys.readouterr().err
