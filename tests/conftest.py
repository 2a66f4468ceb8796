"""Fixtures shared across the test packages."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from typing import Any

import pytest


@pytest.fixture
def zenoh_pair() -> Iterator[tuple[Any, Any]]:
    """Two real Zenoh sessions on loopback: (listening, connected to it)."""
    import zenoh

    from drivers.zenoh_config import zenoh_config

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    first = zenoh.open(zenoh_config(listen=[f"tcp/127.0.0.1:{port}"]))
    second = zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"]))
    try:
        yield first, second
    finally:
        second.close()
        first.close()
