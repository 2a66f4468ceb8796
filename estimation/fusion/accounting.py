"""Communication accounting (ddf-math §10, check 14).

A symmetric n-dimensional information message costs n(n+3)/2 doubles in the
upper-triangle encoding (n(n+1)/2 for Λ, n for η) and n² + n in the full-matrix
encoding that the public ROS message uses. Homogeneous fusion of the full
N-dimensional team state would cost N(N+3)/2 (resp. N² + N).

Bytes are those of the wire frame (:mod:`estimation.fusion.wire`, DESIGN.md §6), so
``message_bytes(m) == len(wire.encode(m))``: a 12-byte fixed head (magic, version, type,
epoch, seq), sender and recipient as u8 length + UTF-8, the float64 stamp, a u16 block
count, per block u8 length + UTF-8 name + u8 dimension, then the payload doubles. For
5T_3A that is a 32-byte header + 112 payload bytes = 144 bytes against 60 + 3016 = 3076
bytes for the homogeneous message: 95.32 % of the bytes saved, 96.29 % of the payload
doubles (§10's "96.3 %").
"""

from __future__ import annotations

from collections.abc import Sequence

from estimation.fusion.messages import FusionMessage

DOUBLE_BYTES = 8
#: magic (2) + version (1) + type (1) + epoch (4) + seq (4)
HEADER_FIXED_BYTES = 12
#: the message's float64 stamp
STAMP_BYTES = 8


def upper_triangle_floats(n: int) -> int:
    """n(n+3)/2: the upper triangle of Λ plus η."""
    return n * (n + 3) // 2


def full_matrix_floats(n: int) -> int:
    """n² + n: the full Λ plus η (the ROS ``ChannelFilter.msg`` form)."""
    return n * n + n


def header_bytes(
    blocks: Sequence[tuple[str, int]], *, sender: str = "r0", recipient: str = "r1"
) -> int:
    """The wire header of a message over ``blocks`` between two named robots."""
    names = 2 + len(sender.encode()) + len(recipient.encode())
    per_block = sum(2 + len(name.encode()) for name, _ in blocks)
    return HEADER_FIXED_BYTES + names + STAMP_BYTES + 2 + per_block


def blocks_bytes(
    blocks: Sequence[tuple[str, int]],
    *,
    full_matrix: bool = False,
    sender: str = "r0",
    recipient: str = "r1",
) -> int:
    """Bytes of a message over ``blocks``: header + payload doubles × 8."""
    n = sum(d for _, d in blocks)
    floats = full_matrix_floats(n) if full_matrix else upper_triangle_floats(n)
    return floats * DOUBLE_BYTES + header_bytes(blocks, sender=sender, recipient=recipient)


def message_bytes(message: FusionMessage, *, full_matrix: bool = False) -> int:
    """Bytes of one message (= ``len(wire.encode(m))``)."""
    return blocks_bytes(message.blocks, full_matrix=full_matrix, sender=message.sender,
                        recipient=message.recipient)


def homogeneous_bytes(
    blocks: Sequence[tuple[str, int]],
    *,
    full_matrix: bool = False,
    sender: str = "r0",
    recipient: str = "r1",
) -> int:
    """Bytes of one homogeneous message over the whole team state ``blocks``."""
    return blocks_bytes(blocks, full_matrix=full_matrix, sender=sender, recipient=recipient)


def reduction(hs_floats: float, homogeneous_floats: float) -> float:
    """Fraction of the homogeneous payload saved (0.963 for 14 vs 377)."""
    return 1.0 - hs_floats / homogeneous_floats
