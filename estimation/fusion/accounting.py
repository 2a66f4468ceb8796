"""Communication accounting (ddf-math §10, check 14).

A symmetric n-dimensional information message costs n(n+3)/2 doubles in the
upper-triangle encoding (n(n+1)/2 for Λ, n for η) and n² + n in the full-matrix
encoding that the public ROS message uses. Homogeneous fusion of the full
N-dimensional team state would cost N(N+3)/2 (resp. N² + N).

Header (our definition, counted once per message): sender id u16, recipient id u16,
seq u32, epoch u32, kind u8, block count u16 (15 bytes), plus per block a name length
u8, the UTF-8 name and a dimension u8.
"""

from __future__ import annotations

from collections.abc import Sequence

from estimation.fusion.messages import FusionMessage

DOUBLE_BYTES = 8
HEADER_FIXED_BYTES = 15


def upper_triangle_floats(n: int) -> int:
    """n(n+3)/2: the upper triangle of Λ plus η."""
    return n * (n + 3) // 2


def full_matrix_floats(n: int) -> int:
    """n² + n: the full Λ plus η (the ROS ``ChannelFilter.msg`` form)."""
    return n * n + n


def header_bytes(blocks: Sequence[tuple[str, int]]) -> int:
    return HEADER_FIXED_BYTES + sum(2 + len(name.encode()) for name, _ in blocks)


def message_bytes(message: FusionMessage, *, full_matrix: bool = False) -> int:
    """Bytes of one message: payload doubles × 8 + header."""
    n = message.dim
    floats = full_matrix_floats(n) if full_matrix else upper_triangle_floats(n)
    return floats * DOUBLE_BYTES + header_bytes(message.blocks)


def homogeneous_bytes(
    blocks: Sequence[tuple[str, int]], *, full_matrix: bool = False
) -> int:
    """Bytes of one homogeneous message over the whole team state ``blocks``."""
    n = sum(d for _, d in blocks)
    floats = full_matrix_floats(n) if full_matrix else upper_triangle_floats(n)
    return floats * DOUBLE_BYTES + header_bytes(blocks)


def reduction(hs_floats: int, homogeneous_floats: int) -> float:
    """Fraction of the homogeneous payload saved (0.963 for 14 vs 377)."""
    return 1.0 - hs_floats / homogeneous_floats
