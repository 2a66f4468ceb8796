"""``field COMMAND --help`` explains: after the options comes the command's own
explanation (its module docstring: what it does, its outputs, its exit statuses)."""

from __future__ import annotations

import importlib

import pytest

from field.cli import COMMANDS, main


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_help_explains_the_command(name: str, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as done:
        main([name, "--help"])
    assert done.value.code == 0
    out = " ".join(capsys.readouterr().out.split())  # argparse keeps our lines as written
    doc = importlib.import_module(COMMANDS[name][0]).__doc__ or ""
    body = [line for line in doc.split("\n")[1:] if line.strip()]
    assert body, f"field/commands/{name}.py says nothing beyond its usage line"
    assert " ".join(body[0].replace("``", "`").split()) in out


def test_run_help_gives_the_exit_statuses(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = capsys.readouterr().out
    assert "Exit status" in out and "- 2: it cannot run as configured" in out
