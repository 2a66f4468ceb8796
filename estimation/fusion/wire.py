"""Binary wire encoding of fusion messages and acknowledgements (DESIGN.md section 6).

Little-endian, versioned, self-delimiting; pure (bytes in, values out)::

    magic   2 bytes  b"FD"
    version u8       WIRE_VERSION
    type    u8       0 = HS-CF message, 1 = HS-CI message, 2 = acknowledgement
    epoch   u32      sender's link epoch (a restarted robot starts a new epoch)
    seq     u32      per-link sequence number (for an ack: the seq acknowledged)
    sender, recipient: u8 length + UTF-8
    --- messages only ---
    stamp   float64  time of the target states (the fusion round), seconds
    blocks  u16 count, then per block: u8 length + UTF-8 name, u8 dimension
    payload float64 × n(n+1)/2 (upper triangle of Λ, row-major) then float64 × n (η)

``decode`` raises :class:`WireFormatError` for anything that is not exactly one
well-formed frame (bad magic, unknown version or type, truncation, trailing bytes,
invalid UTF-8); semantic checks (finite, PSD, the link's variables) are
:meth:`FusionMessage.validate`'s job. ``len(encode(m))`` is the byte count that the
communication accounting reports.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from estimation.fusion.messages import FusionError, FusionMessage, MessageKind

MAGIC = b"FD"
WIRE_VERSION = 1
_HEAD = struct.Struct("<2sBBII")
_TYPES = {MessageKind.HS_CF: 0, MessageKind.HS_CI: 1}
_KINDS = {v: k for k, v in _TYPES.items()}
_ACK = 2


class WireFormatError(FusionError):
    """Bytes that are not one well-formed fusion frame."""


@dataclass(frozen=True)
class Ack:
    """Receipt of message ``seq`` of ``epoch``: the sender may now update its CF copy."""

    sender: str
    recipient: str
    seq: int
    epoch: int


def _name(text: str) -> bytes:
    raw = text.encode("utf-8")
    if not 0 < len(raw) < 256:
        raise WireFormatError(f"name {text!r} must be 1-255 bytes of UTF-8")
    return bytes([len(raw)]) + raw


def _head(kind: int, epoch: int, seq: int, sender: str, recipient: str) -> bytes:
    if not (0 <= epoch < 2**32 and 0 <= seq < 2**32):
        raise WireFormatError(f"epoch {epoch} / seq {seq} out of u32 range")
    return _HEAD.pack(MAGIC, WIRE_VERSION, kind, epoch, seq) + _name(sender) + _name(recipient)


def encode(frame: FusionMessage | Ack) -> bytes:
    """One frame's bytes."""
    if isinstance(frame, Ack):
        return _head(_ACK, frame.epoch, frame.seq, frame.sender, frame.recipient)
    parts = [_head(_TYPES[frame.kind], frame.epoch, frame.seq, frame.sender, frame.recipient)]
    parts.append(struct.pack("<dH", frame.stamp, len(frame.blocks)))
    for name, dim in frame.blocks:
        if not 0 < dim < 256:
            raise WireFormatError(f"block {name!r} dimension {dim} must be 1-255")
        parts.append(_name(name) + bytes([dim]))
    parts.append(np.asarray(frame.upper, dtype="<f8").tobytes())
    parts.append(np.asarray(frame.vector, dtype="<f8").tobytes())
    return b"".join(parts)


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data, self.pos = data, 0

    def take(self, n: int) -> bytes:
        if self.pos + n > len(self.data):
            raise WireFormatError(
                f"frame truncated at byte {len(self.data)} (needed {self.pos + n})"
            )
        chunk = self.data[self.pos : self.pos + n]
        self.pos += n
        return chunk

    def name(self) -> str:
        length = self.take(1)[0]
        if length == 0:
            raise WireFormatError("empty name")
        try:
            return self.take(length).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise WireFormatError(f"name is not UTF-8: {exc}") from None


def decode(data: bytes) -> FusionMessage | Ack:
    """Parse exactly one frame (see the module docstring for what is checked)."""
    reader = _Reader(bytes(data))
    magic, version, kind, epoch, seq = _HEAD.unpack(reader.take(_HEAD.size))
    if magic != MAGIC:
        raise WireFormatError(f"bad magic {magic!r}")
    if version != WIRE_VERSION:
        raise WireFormatError(
            f"unsupported wire version {version} (this build reads {WIRE_VERSION})"
        )
    if kind != _ACK and kind not in _KINDS:
        raise WireFormatError(f"unknown frame type {kind}")
    sender, recipient = reader.name(), reader.name()
    if kind == _ACK:
        frame: FusionMessage | Ack = Ack(sender, recipient, seq, epoch)
    else:
        stamp, count = struct.unpack("<dH", reader.take(10))
        blocks = []
        for _ in range(count):
            name = reader.name()
            blocks.append((name, reader.take(1)[0]))
        n = sum(d for _, d in blocks)
        upper = np.frombuffer(reader.take(8 * n * (n + 1) // 2), dtype="<f8").astype(np.float64)
        vector = np.frombuffer(reader.take(8 * n), dtype="<f8").astype(np.float64)
        upper.setflags(write=False)
        vector.setflags(write=False)
        frame = FusionMessage(
            sender, recipient, seq, epoch, _KINDS[kind], tuple(blocks), upper, vector, stamp
        )
    if reader.pos != len(reader.data):
        raise WireFormatError(f"{len(reader.data) - reader.pos} trailing bytes after the frame")
    return frame
