"""Wire encoding of fusion messages: round trips, hand-built bytes, and malformed frames."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from estimation.fusion.messages import FusionMessage, MessageKind
from estimation.fusion.wire import Ack, WireFormatError, decode, encode
from estimation.gaussian import InfoGaussian


def _message(kind: MessageKind = MessageKind.HS_CF) -> FusionMessage:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(8, 8))
    g = InfoGaussian([("T1", 4), ("T10", 4)], a @ a.T + np.eye(8), rng.normal(size=8))
    return FusionMessage.from_gaussian(
        g, sender="husky1", recipient="husky2", seq=7, epoch=3, kind=kind
    )


@pytest.mark.parametrize("kind", list(MessageKind))
def test_message_round_trip(kind: MessageKind) -> None:
    msg = _message(kind)
    back = decode(encode(msg))
    assert isinstance(back, FusionMessage)
    assert (back.sender, back.recipient, back.seq, back.epoch, back.kind, back.blocks) == (
        msg.sender,
        msg.recipient,
        msg.seq,
        msg.epoch,
        msg.kind,
        msg.blocks,
    )
    assert np.array_equal(back.upper, msg.upper) and np.array_equal(back.vector, msg.vector)


def test_ack_matches_hand_built_bytes() -> None:
    expected = b"FD" + bytes([1, 2]) + struct.pack("<II", 5, 42) + b"\x02h1" + b"\x02h2"
    assert encode(Ack("h1", "h2", seq=42, epoch=5)) == expected
    assert decode(expected) == Ack("h1", "h2", 42, 5)


def test_payload_size_is_upper_triangle_plus_vector() -> None:
    msg = _message()
    n = 8
    header = 12 + (1 + 6) + (1 + 6) + 8 + 2 + (1 + 2 + 1) + (1 + 3 + 1)
    assert len(encode(msg)) == header + 8 * n * (n + 3) // 2


@pytest.mark.parametrize(
    "corrupt",
    [
        lambda b: b[:-1],  # truncated
        lambda b: b + b"\x00",  # trailing bytes
        lambda b: b"XX" + b[2:],  # bad magic
        lambda b: b[:2] + b"\x09" + b[3:],  # unknown version
        lambda b: b[:3] + b"\x07" + b[4:],  # unknown type
        lambda b: b[:12] + b"\x06\xff\xfe\xfd\xfc\xfb\xfa" + b[19:],  # sender not UTF-8
        lambda b: b"",
    ],
)
def test_malformed_frames_raise_typed_error(corrupt) -> None:
    with pytest.raises(WireFormatError):
        decode(corrupt(encode(_message())))


def test_accounting_counts_exactly_the_wire_bytes() -> None:
    from estimation.fusion.accounting import homogeneous_bytes, message_bytes
    from estimation.scenarios.definitions import five_targets_chain

    rng = np.random.default_rng(9)
    for blocks in ([("T2", 4)], [("T1", 4), ("S10", 2)], [("ziel-ä", 3)]):
        n = sum(d for _, d in blocks)
        a = rng.normal(size=(n, n))
        g = InfoGaussian(blocks, a @ a.T + np.eye(n), rng.normal(size=n))
        msg = FusionMessage.from_gaussian(g, sender="husky1", recipient="r2", seq=3, epoch=1,
                                          kind=MessageKind.HS_CF)
        assert message_bytes(msg) == len(encode(msg))
    sc = five_targets_chain()
    assert homogeneous_bytes(sc.team_blocks) == 60 + 8 * 377  # N = 26
