"""Pose-factor plumbing shared by SLAM engines and the tracking module.

A ``PoseFactor`` (estimation/types.py) is information over planar positions at a
tuple of stamps, two entries per stamp. Stamps are floats in seconds; to compare
them exactly they are keyed by integer nanoseconds (``stamp_ns``), and pose
variables are named from those integers (``pose_name``), e.g. ``"husky1/x@1500000000"``
(DESIGN.md §4: names are compared exactly, never by substring).

Validation here is what ``add_pose_factor`` and the tracking module apply to every
factor that crosses the SLAM-tracking channel (paper steps 4 and 7).
"""

from __future__ import annotations

import hashlib
from collections import deque
from collections.abc import Mapping, Sequence

import numpy as np

from estimation.gaussian import GaussianError, InfoGaussian
from estimation.slam.base import SlamError
from estimation.types import POSITION_DIM, PoseFactor

NS_PER_SECOND = 1_000_000_000


class PoseFactorError(SlamError, ValueError):
    """A malformed pose factor (dimensions, non-finite, asymmetric or indefinite)."""


class DuplicatePoseFactorError(PoseFactorError):
    """A pose factor that was already added (same object or same ``factor_id``)."""


def stamp_ns(stamp: float) -> int:
    """A stamp in seconds as integer nanoseconds (the exact key of a pose node)."""
    s = float(stamp)
    if not np.isfinite(s):
        raise SlamError(f"stamp {stamp!r} is not finite")
    return round(s * NS_PER_SECOND)


def pose_name(prefix: str, ns: int) -> str:
    """Variable name of the position at ``ns`` nanoseconds: ``"<prefix>x@<ns>"``."""
    return f"{prefix}x@{ns}"


def unique_stamps(stamps: Sequence[float]) -> list[int]:
    """Nanosecond keys of ``stamps``; rejects empty requests and repeated stamps."""
    keys = [stamp_ns(s) for s in stamps]
    if not keys:
        raise SlamError("a pose request needs at least one stamp")
    if len(set(keys)) != len(keys):
        raise SlamError(f"repeated stamps in {list(stamps)}")
    return keys


def check_pose_factor(factor: PoseFactor, *, require_psd: bool = True) -> list[int]:
    """Validate ``factor``; return its stamps as nanosecond keys.

    Raises :class:`PoseFactorError` for wrong dimensions, non-finite entries, an
    asymmetric information matrix or (with ``require_psd``) an indefinite one.
    """
    try:
        keys = unique_stamps(factor.stamps)
    except SlamError as exc:
        raise PoseFactorError(f"bad pose factor stamps: {exc}") from None
    try:
        g = InfoGaussian(
            [(str(k), POSITION_DIM) for k in keys], factor.information, factor.information_vector
        )
        if require_psd:
            g.require_psd("pose factor information")
    except (GaussianError, TypeError) as exc:
        raise PoseFactorError(f"bad pose factor: {exc}") from None
    return keys


def to_gaussian(factor: PoseFactor, names: Sequence[str]) -> InfoGaussian:
    """The factor as an ``InfoGaussian`` over ``names`` (one per stamp, in order)."""
    if len(names) != len(factor.stamps):
        raise PoseFactorError(f"{len(names)} names for {len(factor.stamps)} stamps")
    try:
        return InfoGaussian(
            [(n, POSITION_DIM) for n in names], factor.information, factor.information_vector
        )
    except GaussianError as exc:
        raise PoseFactorError(f"bad pose factor: {exc}") from None


def from_gaussian(
    g: InfoGaussian,
    names: Sequence[str],
    stamps: Sequence[float],
    metadata: Mapping[str, str] | None = None,
) -> PoseFactor:
    """A ``PoseFactor`` over ``stamps`` from ``g`` restricted (not marginalized) to ``names``."""
    ordered = g.reorder(list(names)) if list(g.names) != list(names) else g
    return PoseFactor(
        tuple(float(s) for s in stamps),
        ordered.information.copy(),
        ordered.information_vector.copy(),
        dict(metadata or {}),
    )


class PoseFactorLedger:
    """Remembers the pose factors an engine has added, so each is added exactly once.

    A factor counts as already added if it is the same object as an added one, or
    carries the same ``metadata["factor_id"]`` (the tracking module numbers its
    factors), or -- with ``by_content`` -- has the same stamps, Λ and η bytes (a
    re-sent copy). Re-adding raises :class:`DuplicatePoseFactorError`; it never
    double counts.
    """

    def __init__(self, by_content: bool = False) -> None:
        #: (factor, factor_id, content digest) in the order added
        self._entries: deque[tuple[PoseFactor, str | None, str | None]] = deque()
        self._ids: set[str] = set()
        self._by_content = by_content
        self._digests: set[str] = set()

    @staticmethod
    def _digest(factor: PoseFactor) -> str:
        return hashlib.sha256(
            np.asarray(factor.stamps, dtype=np.float64).tobytes()
            + np.ascontiguousarray(factor.information, dtype=np.float64).tobytes()
            + np.ascontiguousarray(factor.information_vector, dtype=np.float64).tobytes()
        ).hexdigest()

    @staticmethod
    def _factor_id(factor: PoseFactor) -> str | None:
        return factor.metadata.get("factor_id") if isinstance(factor.metadata, dict) else None

    def __len__(self) -> int:
        return len(self._entries)

    def check_new(self, factor: PoseFactor) -> None:
        if any(f is factor for f, _, _ in self._entries):
            raise DuplicatePoseFactorError("this pose factor object was already added")
        fid = self._factor_id(factor)
        if fid is not None and fid in self._ids:
            raise DuplicatePoseFactorError(
                f"a pose factor with factor_id {fid!r} was already added"
            )
        if self._by_content and self._digest(factor) in self._digests:
            raise DuplicatePoseFactorError("a pose factor with this content was already added")

    def record(self, factor: PoseFactor) -> None:
        digest = self._digest(factor) if self._by_content else None
        fid = self._factor_id(factor)
        self._entries.append((factor, fid, digest))
        if digest is not None:
            self._digests.add(digest)
        if fid is not None:
            self._ids.add(fid)

    def forget_before(self, stamp: float) -> None:
        """Forget the oldest factors while they lie wholly before ``stamp`` (an engine's
        sliding window: a factor there is out of its range, refused anyway)."""
        while self._entries and max(self._entries[0][0].stamps) < stamp:
            _, fid, digest = self._entries.popleft()
            if fid is not None:
                self._ids.discard(fid)
            if digest is not None:
                self._digests.discard(digest)
