"""Zenoh links between two robots on loopback: delivery, acks, rejection, liveliness.

Every link test runs twice: the robots as peers connected to each other, and as
clients of a Zenoh router (``field router``'s topology: the router session here is
in-process; ``test_field_router_*`` runs the command itself)."""

from __future__ import annotations

import queue
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
import zenoh

from drivers.zenoh_config import zenoh_config
from estimation.fusion.messages import FusionMessage, MessageKind
from estimation.fusion.wire import Ack, encode
from estimation.gaussian import InfoGaussian
from field.links import LinkEvent, LinkEventKind, ZenohLink, alive_key, ddf_key


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _message(sender: str, recipient: str, seq: int, epoch: int) -> FusionMessage:
    g = InfoGaussian([("t1", 4)], np.eye(4) * (seq + 1), np.arange(4.0))
    return FusionMessage.from_gaussian(
        g, sender=sender, recipient=recipient, seq=seq, epoch=epoch, kind=MessageKind.HS_CI
    )


def _next(events: queue.Queue[LinkEvent], kind: LinkEventKind, timeout: float = 5.0) -> LinkEvent:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            event = events.get(timeout=0.05)
        except queue.Empty:
            continue
        if event.kind == kind:
            return event
    raise AssertionError(f"no {kind} event within {timeout} s")


@pytest.fixture(params=["peers", "router"])
def pair(request):
    port = _free_port()
    router = None
    if request.param == "router":
        router = zenoh.open(zenoh_config(listen=[f"tcp/127.0.0.1:{port}"], mode="router"))
        a = zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"], mode="client"))
        b = zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"], mode="client"))
    else:
        a = zenoh.open(zenoh_config(listen=[f"tcp/127.0.0.1:{port}"]))
        b = zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"]))
    ev_a: queue.Queue[LinkEvent] = queue.Queue()
    ev_b: queue.Queue[LinkEvent] = queue.Queue()
    tokens = {
        "h1": a.liveliness().declare_token(alive_key("h1")),
        "h2": b.liveliness().declare_token(alive_key("h2")),
    }
    link_a = ZenohLink(a, "h1", "h2", epoch=1, events=ev_a)
    link_b = ZenohLink(b, "h2", "h1", epoch=1, events=ev_b)
    try:
        _next(ev_a, LinkEventKind.PEER_ALIVE)
        _next(ev_b, LinkEventKind.PEER_ALIVE)
        yield a, b, link_a, link_b, ev_a, ev_b, tokens
    finally:
        link_a.close()
        link_b.close()
        for token in tokens.values():
            token.undeclare()
        b.close()
        a.close()
        if router is not None:
            router.close()


def _deliver(link: ZenohLink, frame, events: queue.Queue[LinkEvent], kind: LinkEventKind):
    for _ in range(100):  # the first puts may race the subscription's route set-up
        link.send(frame)
        try:
            return _next(events, kind, timeout=0.05)
        except AssertionError:
            continue
    raise AssertionError("frame never delivered")


def test_messages_and_acks_flow_and_are_counted(pair) -> None:
    _, _, link_a, link_b, ev_a, ev_b, _ = pair
    msg = _message("h1", "h2", seq=link_a.next_seq(), epoch=1)
    event = _deliver(link_a, msg, ev_b, LinkEventKind.MESSAGE)
    assert isinstance(event.frame, FusionMessage) and event.frame.seq == msg.seq
    assert np.array_equal(event.frame.upper, msg.upper)
    link_b.send(Ack("h2", "h1", seq=msg.seq, epoch=1))
    ack = _next(ev_a, LinkEventKind.ACK)
    assert ack.frame == Ack("h2", "h1", msg.seq, 1)
    assert link_a.stats()["bytes_sent"] >= len(encode(msg))
    assert link_b.stats()["bytes_received"] >= len(encode(msg))


def test_malformed_replayed_misrouted_and_stale_frames_are_rejected(pair) -> None:
    a, _, link_a, link_b, _, ev_b, _ = pair
    first = _message("h1", "h2", seq=5, epoch=1)
    _deliver(link_a, first, ev_b, LinkEventKind.MESSAGE)
    raw = a.declare_publisher(ddf_key("h1", "h2"))
    try:
        raw.put(b"garbage")
        raw.put(encode(first))  # replay of seq 5
        raw.put(encode(_message("h1", "h3", seq=6, epoch=1)))  # not for h2
        raw.put(encode(_message("h1", "h2", seq=9, epoch=0)))  # older epoch
        raw.put(encode(_message("h1", "h2", seq=0, epoch=2)))  # peer restarted
        _next(ev_b, LinkEventKind.PEER_RESTARTED)
        restarted_msg = _next(ev_b, LinkEventKind.MESSAGE)
        assert restarted_msg.frame.epoch == 2
    finally:
        raw.undeclare()
    rejected = link_b.stats()["rejected"]
    assert rejected == {"malformed": 1, "replayed": 1, "misrouted": 1, "stale_epoch": 1}
    assert link_b.stats()["received"]["message"] == 2


def test_peer_loss_is_reported(pair) -> None:
    *_, ev_a, _, tokens = pair
    tokens.pop("h2").undeclare()
    _next(ev_a, LinkEventKind.PEER_LOST)


def _field(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "field.cli", *args],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip


def _message_and_ack_between(
    a: zenoh.Session, b: zenoh.Session, *, then_lose_b: bool = False
) -> None:
    """A link h1 (on ``a``) ↔ h2 (on ``b``): h2's liveliness reaches h1, h1's message
    reaches h2 and h2's ack reaches h1; ``then_lose_b``: h2's token goes and h1 sees the
    loss. The links and the token are closed; the sessions are the caller's."""
    ev_a: queue.Queue[LinkEvent] = queue.Queue()
    ev_b: queue.Queue[LinkEvent] = queue.Queue()
    token_b = b.liveliness().declare_token(alive_key("h2"))
    link_a = ZenohLink(a, "h1", "h2", epoch=1, events=ev_a)
    link_b = ZenohLink(b, "h2", "h1", epoch=1, events=ev_b)
    try:
        _next(ev_a, LinkEventKind.PEER_ALIVE)  # b's token, seen through the router(s)
        msg = _message("h1", "h2", seq=link_a.next_seq(), epoch=1)
        _deliver(link_a, msg, ev_b, LinkEventKind.MESSAGE)
        link_b.send(Ack("h2", "h1", seq=msg.seq, epoch=1))
        assert _next(ev_a, LinkEventKind.ACK).frame == Ack("h2", "h1", msg.seq, 1)
        if then_lose_b:
            token_b.undeclare()
            token_b = None
            _next(ev_a, LinkEventKind.PEER_LOST)
    finally:
        link_a.close()
        link_b.close()
        if token_b is not None:
            token_b.undeclare()


def test_field_router_forwards_between_clients_and_stops_on_sigterm() -> None:
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router = _field("router", "--listen", endpoint)
    try:
        assert router.stdout is not None
        assert "listening on" in router.stdout.readline()
        a = zenoh.open(zenoh_config(connect=[endpoint], mode="client"))
        b = zenoh.open(zenoh_config(connect=[endpoint], mode="client"))
        try:
            _message_and_ack_between(a, b, then_lose_b=True)
        finally:
            b.close()
            a.close()
        router.send_signal(signal.SIGTERM)
        out, _ = router.communicate(timeout=10)
        assert router.returncode == 0 and "stopped" in out
    finally:
        if router.poll() is None:
            router.kill()
            router.wait()


def test_field_router_says_why_it_cannot_start() -> None:
    bad = _field("router", "--listen", "127.0.0.1:7447")  # no protocol
    out, _ = bad.communicate(timeout=30)
    assert bad.returncode == 2 and "bad zenoh endpoint" in out
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        busy = _field("router", "--listen", f"tcp/127.0.0.1:{held.getsockname()[1]}")
        out, _ = busy.communicate(timeout=30)
    assert busy.returncode == 3 and "choose a free port" in out


def test_two_routers_joined_by_connect_carry_a_link_between_their_clients() -> None:
    """Routers on two networks joined with ``--connect`` (here: in-process router
    sessions): a client of each reaches the other through both."""
    port_a, port_b = _free_port(), _free_port()
    router_a = zenoh.open(zenoh_config(listen=[f"tcp/127.0.0.1:{port_a}"], mode="router"))
    router_b = zenoh.open(
        zenoh_config(
            listen=[f"tcp/127.0.0.1:{port_b}"], connect=[f"tcp/127.0.0.1:{port_a}"], mode="router"
        )
    )
    a = zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port_a}"], mode="client"))
    b = zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port_b}"], mode="client"))
    try:
        _message_and_ack_between(a, b)
    finally:
        for session in (b, a, router_b, router_a):
            session.close()
