"""``field demo --quick`` through field.cli.main: every mode's row of the 5T_3A table."""

import re

from estimation.scenarios.fleet import MODES
from field.cli import main


def test_field_demo_quick_prints_every_mode(capsys) -> None:
    assert main(["demo", "--quick"]) == 0
    out = capsys.readouterr().out
    assert "5T_3A" in out and "RMSE/cent" in out and "95% bounds" in out
    for mode in MODES:
        rows = [line for line in out.splitlines() if re.search(rf"\b{mode}\b", line)]
        assert len(rows) == 3, mode  # one per robot r0, r1, r2
    # HS messages over one common target: 14 doubles + 32-byte header vs 3076 bytes
    assert re.search(r"\b144\b.*95\.3%", out)
    assert "3076" in out
