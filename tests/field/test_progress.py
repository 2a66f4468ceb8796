"""Progress of long work (field/progress.py): a bar on a terminal, throttled plain
lines elsewhere, and the sim time ``field soak`` reads back from ``field sim``'s log."""

from __future__ import annotations

import io

from field.progress import progress
from field.sim import PROGRESS_LABEL, progress_sim_time


def test_off_a_terminal_it_prints_a_plain_line_now_and_then_and_where_it_ended() -> None:
    out = io.StringIO()
    with progress(PROGRESS_LABEL, 120.0, "s", plain_every_s=3600.0, stream=out) as update:
        for t in (0.5, 1.0, 60.0, 119.5):
            update(t, "(1.50x)")
    lines = out.getvalue().splitlines()
    assert lines == [
        "field sim: sim time 0.5 / 120 s (1.50x)",  # the first update, then not for an hour
        "field sim: sim time 119.5 / 120 s (1.50x)",  # where it ended
    ]
    assert progress_sim_time(out.getvalue()) == 119.5


def test_counts_print_as_counts_an_unknown_total_as_a_question_mark() -> None:
    out = io.StringIO()
    with progress("field replay", float("nan"), "events", plain_every_s=0.0, stream=out) as update:
        update(2000)
    assert out.getvalue() == "field replay 2000 / ? events\n"


def test_silent_when_asked_and_a_bar_on_a_terminal() -> None:
    quiet = io.StringIO()
    with progress("x", 10.0, "s", plain_every_s=None, stream=quiet) as update:
        update(5.0)
    assert quiet.getvalue() == ""
    tty = io.StringIO()
    with progress("field demo", 9.0, "modes", stream=tty, terminal=True) as update:
        update(4, "hs_ci")
    screen = tty.getvalue()
    assert "\x1b[" in screen and "field demo" in screen and "4 / 9 modes" in screen
    assert "hs_ci" in screen


def test_no_progress_line_no_sim_time() -> None:
    assert progress_sim_time("sim_hw: finished at sim time 12.000 s\n") is None
