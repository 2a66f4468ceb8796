"""``field router [--listen E ...] [--connect E ...]``: a Zenoh router for the fleet.

By default every robot's Zenoh session is a peer that connects to its neighbours
directly: a mesh of links between robots. For a larger fleet the robots can instead be
clients of a router (launch config ``zenoh: {mode: client, connect: [<router>]}``):
each robot then holds one connection, to the router, which forwards the fusion
messages, acks and liveliness tokens between them. Routers can connect to each other
(``--connect``) to cover a larger network. Like every session of this stack the
router discovers nothing (multicast and gossip scouting off): it listens and connects
only where it is told (drivers/zenoh_config.py). ``field sim`` starts one when the
fleet config says ``router: true``.

Stops on SIGINT/SIGTERM. Exit status: 0 a clean stop; 2 a malformed endpoint; 3 the
router could not open (e.g. the port is in use) — the message says which and the fix.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

#: where a router listens by default: every interface, Zenoh's usual port
DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


def run(args: argparse.Namespace) -> int:
    import zenoh  # here, not at module level: `field --help` loads every subcommand

    from drivers.zenoh_config import zenoh_config

    listen = args.listen or [DEFAULT_LISTEN]
    try:
        config = zenoh_config(listen, args.connect, mode="router")
    except ValueError as err:
        print(f"field router: {err}", file=sys.stderr)
        return 2
    try:
        session = zenoh.open(config)
    except zenoh.ZError as err:
        print(
            f"field router: cannot open a router on {', '.join(listen)}: {err}; fix: choose "
            "a free port (--listen tcp/<address>:<port>) or stop what holds it",
            file=sys.stderr,
        )
        return 3
    stop = threading.Event()
    signals = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in signals}
    try:
        print(f"field router: listening on {', '.join(listen)}", flush=True)
        stop.wait()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        session.close()
    print("field router: stopped", flush=True)
    return 0


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--listen", action="append", default=[], metavar="ENDPOINT",
        help=f"endpoint to listen on, repeatable (default {DEFAULT_LISTEN})",
    )  # fmt: skip
    parser.add_argument(
        "--connect", action="append", default=[], metavar="ENDPOINT",
        help="another router (or a peer) to connect to, repeatable",
    )  # fmt: skip
    parser.set_defaults(func=run)
