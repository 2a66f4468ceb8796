"""Fusion messages between robots and their validation (ddf-math §5.1, §7, §10; DESIGN §6).

A message carries information over the link's common variables χ_C^{ij} only
(n_C dimensions), as the upper triangle of Λ (row-major, ``numpy.triu_indices``)
and the information vector η. Two kinds exist:

- ``HS_CF``: the channel-filter difference m_ij = (Λ̄_C^i − Λ_ij, η̄_C^i − η_ij). It may
  be **indefinite** (a CF subtraction), so it is not checked for PSD by itself; the
  receiver checks instead that CF_ji + m_ij, the sender's marginal reconstructed with
  the receiver's copy of the CF, is PSD (:func:`estimation.fusion.hs_cf.fuse_cf_message`).
- ``HS_CI``: the plain marginal (Λ̄_C^j, η̄_C^j); a marginal of a proper density, so it
  must be PSD.

:meth:`FusionMessage.validate` raises a subclass of :class:`MalformedMessageError`
(which are also the matching :mod:`estimation.gaussian` error types) and never
modifies anything; fusion functions validate before they compute and return new
states only on success, so a rejected message leaves the receiver untouched.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from estimation.gaussian import (
    PSD_RTOL,
    SYMMETRY_RTOL,
    DimensionMismatchError,
    FloatArray,
    GaussianError,
    InfoGaussian,
    NonFiniteError,
    NotPositiveDefiniteError,
    NotSymmetricError,
    UnknownVariableError,
)


class FusionError(GaussianError):
    """Base class of fusion errors."""


class MalformedMessageError(FusionError):
    """A message whose content is not a valid information factor for its kind."""


class MessageDimensionError(MalformedMessageError, DimensionMismatchError):
    """Array sizes that do not match the declared variable blocks."""


class MessageNonFiniteError(MalformedMessageError, NonFiniteError):
    """NaN or infinite entries."""


class MessageNotSymmetricError(MalformedMessageError, NotSymmetricError):
    """A full-matrix encoding that is not symmetric."""


class MessageNotPsdError(MalformedMessageError, NotPositiveDefiniteError):
    """An indefinite matrix where a marginal (PSD) is required."""


class MessageVariableError(MalformedMessageError, UnknownVariableError):
    """Variables that are not exactly the link's common variables (names compared exactly)."""


class MessageRoutingError(FusionError):
    """A message for another recipient, from an unexpected sender, or of the wrong kind."""


class MessageKind(StrEnum):
    HS_CF = "hs_cf"
    HS_CI = "hs_ci"


def _upper(matrix: FloatArray) -> FloatArray:
    n = matrix.shape[0]
    return np.asarray(matrix[np.triu_indices(n)], dtype=np.float64)


@dataclass(frozen=True)
class FusionMessage:
    """One robot-to-robot fusion message over common variables (ddf-math §10)."""

    sender: str
    recipient: str
    seq: int
    epoch: int
    kind: MessageKind
    blocks: tuple[tuple[str, int], ...]
    upper: FloatArray
    vector: FloatArray
    #: the time (s) of the target states the message describes (the fusion round);
    #: both ends of a link must fuse it at that time, when their CF copies agree
    stamp: float = 0.0

    @classmethod
    def from_gaussian(
        cls,
        g: InfoGaussian,
        *,
        sender: str,
        recipient: str,
        seq: int,
        epoch: int,
        kind: MessageKind,
        stamp: float = 0.0,
    ) -> FusionMessage:
        upper = _upper(g.information)
        vector = np.array(g.information_vector, dtype=np.float64)
        upper.setflags(write=False)
        vector.setflags(write=False)
        return cls(sender, recipient, seq, epoch, kind, tuple(g.blocks), upper, vector, stamp)

    @classmethod
    def from_full_matrix(
        cls,
        *,
        sender: str,
        recipient: str,
        seq: int,
        epoch: int,
        kind: MessageKind,
        blocks: Sequence[tuple[str, int]],
        information: npt.ArrayLike,
        vector: npt.ArrayLike,
    ) -> FusionMessage:
        """Decode the full-matrix wire form (as ROS ``ChannelFilter.msg``): checks symmetry."""
        lam = np.asarray(information, dtype=np.float64)
        n = sum(int(d) for _, d in blocks)
        if lam.shape != (n, n):
            raise MessageDimensionError(f"information has shape {lam.shape}, blocks need {n}x{n}")
        if not np.all(np.isfinite(lam)):
            raise MessageNonFiniteError("information has non-finite entries")
        scale = max(1.0, float(np.max(np.abs(lam)))) if lam.size else 1.0
        if np.max(np.abs(lam - lam.T), initial=0.0) > SYMMETRY_RTOL * scale:
            raise MessageNotSymmetricError("information matrix is not symmetric")
        vec = np.asarray(vector, dtype=np.float64).reshape(-1)
        return cls(
            sender,
            recipient,
            seq,
            epoch,
            MessageKind(kind),
            tuple((str(b), int(d)) for b, d in blocks),
            _upper(lam),
            vec,
        )

    # ------------------------------------------------------------------ content
    @property
    def dim(self) -> int:
        return sum(d for _, d in self.blocks)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.blocks)

    def information(self) -> FloatArray:
        """The full symmetric Λ rebuilt from the upper triangle."""
        n = self.dim
        lam = np.zeros((n, n))
        lam[np.triu_indices(n)] = self.upper
        return lam + np.triu(lam, 1).T

    def validate(
        self,
        *,
        recipient: str | None = None,
        sender: str | None = None,
        variables: Mapping[str, int] | None = None,
    ) -> None:
        """Check routing, shape, finiteness, kind-specific definiteness and variables.

        ``variables`` are the receiver's common variables with the sender (name → dim);
        the message must cover exactly these (exact names: "T1" ≠ "T10").
        """
        if recipient is not None and self.recipient != recipient:
            raise MessageRoutingError(f"message for {self.recipient!r} delivered to {recipient!r}")
        if sender is not None and self.sender != sender:
            raise MessageRoutingError(f"expected a message from {sender!r}, got {self.sender!r}")
        if self.sender == self.recipient:
            raise MessageRoutingError(f"{self.sender!r} sends to itself")
        if not isinstance(self.kind, MessageKind):
            raise MessageRoutingError(f"unknown message kind {self.kind!r}")
        if int(self.seq) < 0 or int(self.epoch) < 0:
            raise MessageRoutingError("seq and epoch must be non-negative")
        names = [n for n, _ in self.blocks]
        if not names or len(set(names)) != len(names):
            raise MessageVariableError(f"message variables {names} are empty or repeated")
        if any(int(d) <= 0 for _, d in self.blocks):
            raise MessageDimensionError(f"non-positive block dimension in {self.blocks}")
        n = self.dim
        if np.shape(self.upper) != (n * (n + 1) // 2,) or np.shape(self.vector) != (n,):
            raise MessageDimensionError(
                f"upper {np.shape(self.upper)} / vector {np.shape(self.vector)} do not match n={n}"
            )
        if not np.isfinite(self.stamp):
            raise MessageNonFiniteError(f"message stamp {self.stamp} is not finite")
        if not (np.all(np.isfinite(self.upper)) and np.all(np.isfinite(self.vector))):
            raise MessageNonFiniteError("message has non-finite entries")
        if variables is not None:
            got = dict(self.blocks)
            if set(got) != set(variables):
                raise MessageVariableError(
                    f"message covers {sorted(got)}, the link's common set is {sorted(variables)}"
                )
            bad = [v for v in got if got[v] != variables[v]]
            if bad:
                raise MessageDimensionError(f"dimension mismatch for {bad}")
        if self.kind is MessageKind.HS_CI:
            require_psd(self.information(), "HS-CI marginal message")

    def to_gaussian(self) -> InfoGaussian:
        return InfoGaussian(self.blocks, self.information(), self.vector)


def require_psd(matrix: FloatArray, what: str) -> None:
    """Raise :class:`MessageNotPsdError` unless ``matrix`` ⪰ 0 to a relative tolerance."""
    if matrix.size == 0:
        return
    eig = np.linalg.eigvalsh(matrix)
    if eig.min() < -PSD_RTOL * max(1.0, float(np.abs(eig).max())):
        raise MessageNotPsdError(f"{what} is indefinite (min eigenvalue {eig.min():.3e})")


def require_fused_pd(fused: InfoGaussian, what: str) -> InfoGaussian:
    """``fused`` if positive definite, else :class:`MessageNotPsdError` (the message is
    rejected and the receiver keeps its state)."""
    try:
        return fused.require_pd(what)
    except NotPositiveDefiniteError as exc:
        raise MessageNotPsdError(str(exc)) from exc
