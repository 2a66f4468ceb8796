"""``field replay RUN [--json PATH]``: re-run a robot's estimator from its run log.

RUN is a robot's run directory (``config.yaml``, ``run.mcap``), e.g. one of the
robot directories of a ``field sim`` run. The drivers re-decode the recorded raw
bytes, the estimator is fed in the journal's order, and the target estimates after
every fusion round are compared with the recorded ones. Exit status 0 when they are
identical, 1 when they differ (the first differing round is named), 2 when RUN
cannot be replayed. A run directory from before ``config.yaml`` recorded every SLAM engine
parameter is replayed with today's defaults for the missing ones, and says which; a
run recorded by other code (field/code_identity.py: the sources' fingerprint, the
numeric libraries' versions) is replayed all the same, and says what differs.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path


def run(args: argparse.Namespace) -> int:
    # imported here, not at module level: `field --help` loads every subcommand
    from field.config import ConfigError
    from field.progress import progress
    from field.replay import ReplayError, replay

    with ExitStack() as bar:
        updates: list[Callable[..., None]] = []

        def on_progress(done: int, total: int) -> None:  # the bar opens once the log is read
            if not updates:
                updates.append(bar.enter_context(progress("field replay", total, "events")))
            updates[0](done)

        try:
            result = replay(args.run, on_progress)
        except (ReplayError, ConfigError, OSError) as err:
            print(f"field replay: {err}", file=sys.stderr)
            return 2
    diff = result.max_difference()
    report = {
        "run": str(args.run),
        "events": result.events,
        "estimates": len(result.estimates),
        "recorded": len(result.recorded),
        "max_difference": diff,
        "diverged_at_events": result.diverged[:10],
        "identical": diff == 0.0 and not result.diverged,
        "defaulted_params": result.defaulted,
        "code_changes": result.code_changes,
    }
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
    print(
        f"field replay: {result.events} journal events, {len(result.estimates)} estimates "
        f"re-computed vs {len(result.recorded)} recorded, max |difference| {diff:.3g}"
    )
    if result.defaulted:
        names = ", ".join(result.defaulted[:6]) + (", ..." if len(result.defaulted) > 6 else "")
        print(
            f"field replay: config.yaml does not record {len(result.defaulted)} SLAM engine "
            f"parameters ({names}): "
            "the run directory predates their recording, and the replay used today's defaults "
            "(a default changed since the run makes the replay differ)"
        )
    if result.code_changes:
        print(
            "field replay: this is not the code that recorded the run ("
            + "; ".join(result.code_changes)
            + "): a difference may come from the code, not the log"
        )
    if report["identical"]:
        print("field replay: identical to the recorded run")
        return 0
    print(f"field replay: differs (first divergence at event {result.diverged[:1]})")
    return 1


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", help="a robot's run directory (config.yaml, run.mcap)")
    parser.add_argument("--json", help="also write the comparison as JSON")
    parser.set_defaults(func=run)
