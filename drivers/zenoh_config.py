"""Build a ``zenoh.Config`` from explicit endpoints.

Follows platform-notes.md section 3 and ros-zenoh-integration.md section 6: peer
mode, multicast and gossip scouting off (nothing leaves the machine by discovery),
and explicit ``listen``/``connect`` endpoints such as ``tcp/127.0.0.1:7447``.
A short transport lease makes a hung peer visible within about a second.
Timestamping is on in every mode: each sample carries its publisher's HLC timestamp
(real time, ``sample.timestamp``, ``published_at``), so a subscriber on the same host
can tell how long a sample took from ``put`` to its callback (the latency probes of
field/latency.py and benchmarks/field.py); across hosts only as well as their clocks
are synchronised.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any


def zenoh_config_dict(
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    *,
    mode: str = "peer",
    lease_ms: int | None = 1000,
) -> dict[str, Any]:
    """The JSON5 tree of the config (useful to log as the effective config)."""
    if mode not in ("peer", "client", "router"):
        raise ValueError(f"zenoh mode must be peer, client or router, got {mode!r}")
    for endpoint in (*listen, *connect):
        proto, sep, address = endpoint.partition("/")
        if not sep or proto not in ("tcp", "udp", "tls", "quic", "unixsock-stream") or not address:
            raise ValueError(f"bad zenoh endpoint {endpoint!r}; expected e.g. 'tcp/127.0.0.1:7447'")
    tree: dict[str, Any] = {
        "mode": mode,
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": list(connect)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "timestamping": {"enabled": {"router": True, "peer": True, "client": True}},
    }
    if lease_ms is not None:
        tree["transport"] = {"link": {"tx": {"lease": int(lease_ms)}}}
    return tree


def published_at(sample: Any) -> float:
    """A sample's publisher timestamp (real time, s since the epoch); NaN when it carries
    none (its publisher's session had timestamping off). Its age is a caller's clock
    read minus this (drivers read no clock: tests/test_architecture.py)."""
    stamp = sample.timestamp
    return math.nan if stamp is None else stamp.get_time().timestamp()


def zenoh_config(
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    *,
    mode: str = "peer",
    lease_ms: int | None = 1000,
) -> Any:
    """A ``zenoh.Config`` for ``zenoh.open`` (imported lazily: zenoh is heavy)."""
    import zenoh

    tree = zenoh_config_dict(listen, connect, mode=mode, lease_ms=lease_ms)
    return zenoh.Config.from_json5(json.dumps(tree))
