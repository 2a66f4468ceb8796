"""Progress of long work on the console (``field sim``, ``field soak``, ``field replay``,
``field demo``).

On a terminal it is a ``rich`` progress bar on stderr (stdout keeps the results:
tables, JSON paths). Elsewhere (a log file, a pipe, CI) a bar would only be control
characters, so it prints a plain line to stderr at most every ``plain_every_s`` wall
seconds instead (``None``: nothing), e.g. ``field sim: sim time 30.0 / 120 s``, which
is also what ``field soak`` reads back from the log of the ``field sim`` it runs.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TextIO

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

#: ``update(done, note="")``: the work done so far (same unit as the total) and a note
Update = Callable[..., None]


@contextmanager
def progress(
    description: str,
    total: float,
    unit: str,
    *,
    plain_every_s: float | None = 10.0,
    stream: TextIO | None = None,
    terminal: bool | None = None,
) -> Iterator[Update]:
    """Yield ``update(done, note="")`` for work of ``total`` ``unit`` s; a bar on a terminal
    (``terminal``: force it either way, default: ask the ``stream``, stderr), else a plain
    line ``"<description> <done> / <total> <unit> <note>"`` at most every
    ``plain_every_s`` wall seconds (and once at the end)."""
    out = sys.stderr if stream is None else stream
    known = math.isfinite(total)  # else the bar has no end and the line says "?"
    console = Console(file=out, force_terminal=terminal)
    if console.is_terminal:
        bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.completed:.0f} / " + (f"{total:.0f} " if known else "? ") + unit),
            TextColumn("{task.fields[note]}"),
            TimeElapsedColumn(),
            console=console,
            transient=False,
        )
        with bar:
            task = bar.add_task(description, total=total if known else None, note="")

            def update_bar(done: float, note: str = "") -> None:
                bar.update(task, completed=min(done, total) if known else done, note=note)

            yield update_bar
        return
    last_wall = -float("inf")
    latest: tuple[float, str] | None = None
    printed: tuple[float, str] | None = None

    def line(state: tuple[float, str]) -> None:
        nonlocal printed
        done, note = state
        end = f"{total:g}" if known else "?"
        amount = f"{done}" if isinstance(done, int) else f"{done:.1f}"
        text = f"{description} {amount} / {end} {unit}" + (f" {note}" if note else "")
        print(text, file=out, flush=True)
        printed = state

    def update_plain(done: float, note: str = "") -> None:
        nonlocal last_wall, latest
        latest = (done, note)
        now = time.monotonic()
        if plain_every_s is not None and now - last_wall >= plain_every_s:
            last_wall = now
            line(latest)

    yield update_plain
    if plain_every_s is not None and latest is not None and latest != printed:
        line(latest)  # where it ended
