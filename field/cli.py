"""The ``field`` command line: one entry point, one module per subcommand.

Each subcommand lives in ``field/commands/<name>.py`` and exposes
``register(subparsers)``; its module docstring is what its ``--help`` explains after
the options (what it does, its outputs, its exit statuses). ``build_parser`` imports
every one of them; each keeps its heavy imports (GTSAM, Zenoh, ROS) inside its run
function, so ``field --help`` stays fast and a broken optional dependency only breaks
its own subcommand.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

#: subcommand name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("field.commands.run", "run one robot from its launch config"),
    "replay": ("field.commands.replay", "re-run a robot's estimator from its run log, exactly"),
    "sim": ("field.commands.sim", "emulated fleet run: sim_hw plus one process per robot"),
    "router": ("field.commands.router", "a Zenoh router the robots can reach each other through"),
    "soak": ("field.commands.soak", "long emulated run, judged: memory, keeping up, links"),
    "inspect": ("field.commands.inspect", "summarize a capture (pcap, .tlog, candump log)"),
    "review": ("field.commands.review", "HTML report of a run directory (RUN/report.html)"),
    "demo": ("field.commands.demo", "fusion Monte Carlo demo: DDF modes vs centralized"),
    "bench": ("field.commands.bench", "run a benchmark of benchmarks/ (none named: list them)"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="field",
        description=(
            "Decentralized heterogeneous multi-robot SLAM and target tracking: "
            "run on a robot, in emulation, and review the logs."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        module = importlib.import_module(module_name)
        module.register(
            sub.add_parser(
                name,
                help=help_text,
                description=help_text,
                epilog=_explanation(module.__doc__),
                formatter_class=argparse.RawDescriptionHelpFormatter,
            )
        )
    return parser


def _explanation(doc: str | None) -> str | None:
    """A subcommand's ``--help`` text after its options: its module docstring without
    the first line (the usage, which argparse prints itself), RST quotes dropped."""
    if not doc:
        return None
    body = doc.split("\n", 1)[1] if "\n" in doc else ""
    return body.strip().replace("``", "`") or None


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
