"""Build a ``zenoh.Config`` from explicit endpoints.

Follows platform-notes.md section 3 and ros-zenoh-integration.md section 6: peer
mode, multicast and gossip scouting off (nothing leaves the machine by discovery),
and explicit ``listen``/``connect`` endpoints such as ``tcp/127.0.0.1:7447``.
A short transport lease makes a hung peer visible within about a second.
"""

from __future__ import annotations

import json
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
    }
    if lease_ms is not None:
        tree["transport"] = {"link": {"tx": {"lease": int(lease_ms)}}}
    return tree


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
