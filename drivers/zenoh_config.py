"""Build a ``zenoh.Config`` from explicit endpoints.

Follows platform-notes.md section 3 and ros-zenoh-integration.md section 6: peer
mode, multicast and gossip scouting off (nothing leaves the machine by discovery),
and explicit ``listen``/``connect`` endpoints such as ``tcp/127.0.0.1:7447``.
A short transport lease makes a hung peer visible within about a second.
Timestamping is on in every mode: each sample carries its publisher's HLC timestamp
(real time, ``sample.timestamp``), so a subscriber on the same host can tell how long
a sample took from ``put`` to its callback (the latency probes of field/latency.py and
benchmarks/field.py); on different hosts it is only as good as their clock sync.
"""

from __future__ import annotations

import json
import math
import time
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


def sample_age(sample: Any, now: float | None = None) -> float:
    """Seconds from a sample's publisher timestamp to ``now`` (default: ``time.time()``);
    NaN when the sample carries none (its publisher's session had timestamping off)."""
    stamp = sample.timestamp
    if stamp is None:
        return math.nan
    return (time.time() if now is None else now) - stamp.get_time().timestamp()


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
