"""Bridge inputs (field/bridge_inputs.py ``InputForwarder``): forwarded only while
attached; before ``attach`` and after ``close`` counted apart, never recorded or queued."""

from __future__ import annotations

from field.bridge_inputs import InputForwarder


def test_payloads_are_forwarded_only_while_attached() -> None:
    injected: list[tuple[str, object]] = []
    recorded: list[tuple[str, float, bytes]] = []
    fwd = InputForwarder("lio_sam", lambda channel, payload: payload.decode())
    fwd.forward("odometry", b"early")
    fwd.attach(lambda device, value: injected.append((device, value)), lambda: 7.0,
               lambda channel, stamp, data: recorded.append((channel, stamp, data)))  # fmt: skip
    fwd.forward("odometry", b"one")
    fwd.forward("path", b"two")
    fwd.close()
    fwd.forward("odometry", b"late")
    assert injected == [("lio_sam", "one"), ("lio_sam", "two")]
    assert recorded == [("odometry", 7.0, b"one"), ("path", 7.0, b"two")]
    assert fwd.counts == {"injected": 2, "ignored: not attached": 1, "ignored: closed": 1}
