"""Pose nodes at stamps joined by motion factors, split on demand (used by wheel_gps).

:class:`PoseChain` keeps a stamp-indexed registry of pose nodes (stamp → key) and
one motion ("odometry") factor per pair of consecutive nodes. A node requested at a
stamp between two nodes is created by *splitting* the motion between them: the old
factor is removed (by its tag, see ``gtsam_support.IsamGraph``) and two factors
re-integrated from the motion source (:class:`RelativeMotion`) are added; nothing is
snapped to a nearby keyframe.
"""

from __future__ import annotations

import bisect
from typing import Protocol

import gtsam
import numpy as np
import numpy.typing as npt

from estimation.slam.base import SlamError
from estimation.slam.gtsam_support import FloatArray, IsamGraph, Pose, PoseKind, UpdateBatch


class RelativeMotion(Protocol):
    """A motion source (integrated odometry, IMU) that a :class:`PoseChain` splits."""

    def covers(self, stamp: float) -> bool:
        """Whether motion is known up to ``stamp``."""
        ...

    def relative(self, t0: float, t1: float) -> tuple[Pose, FloatArray]:
        """Motion from ``t0`` to ``t1`` as a pose in the ``t0`` body frame, and its
        covariance in GTSAM's tangent convention for that pose type."""
        ...


class PoseNodeRegistry:
    """Sorted stamps of pose nodes and their GTSAM keys (``symbol(char, index)``)."""

    def __init__(self, symbol_char: str = "x", stamp_tolerance: float = 1e-6) -> None:
        self._char = symbol_char
        self.stamp_tolerance = stamp_tolerance
        self._stamps: list[float] = []
        self._keys: list[int] = []
        self._next_index = 0

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def stamps(self) -> tuple[float, ...]:
        return tuple(self._stamps)

    @property
    def span(self) -> tuple[float, float]:
        """(oldest, newest) node stamp, without copying the stamps (``SlamError`` if none)."""
        if not self._stamps:
            raise SlamError("no pose node exists yet")
        return self._stamps[0], self._stamps[-1]

    @property
    def keys(self) -> tuple[int, ...]:
        return tuple(self._keys)

    def find(self, stamp: float) -> tuple[float, int] | None:
        """The node (stamp, key) within ``stamp_tolerance`` of ``stamp``, if any."""
        i = bisect.bisect_left(self._stamps, stamp - self.stamp_tolerance)
        if i < len(self._stamps) and abs(self._stamps[i] - stamp) <= self.stamp_tolerance:
            return self._stamps[i], self._keys[i]
        return None

    def bracket(self, stamp: float) -> tuple[float | None, float | None]:
        """Stamps of the nodes just before and just after ``stamp``."""
        i = bisect.bisect_left(self._stamps, stamp)
        before = self._stamps[i - 1] if i > 0 else None
        after = self._stamps[i] if i < len(self._stamps) else None
        return before, after

    def key(self, stamp: float) -> int:
        found = self.find(stamp)
        if found is None:
            raise SlamError(f"no pose node at stamp {stamp}")
        return found[1]

    def drop_before(self, stamp: float) -> list[int]:
        """Remove the nodes before ``stamp`` (never the newest); their keys, oldest first."""
        k = min(bisect.bisect_left(self._stamps, stamp), len(self._stamps) - 1)
        keys = self._keys[:k]
        del self._stamps[:k], self._keys[:k]
        return keys

    def add(self, stamp: float) -> int:
        if self.find(stamp) is not None:
            raise SlamError(f"a pose node already exists at stamp {stamp}")
        key = int(gtsam.symbol(self._char, self._next_index))
        self._next_index += 1
        i = bisect.bisect_left(self._stamps, stamp)
        self._stamps.insert(i, stamp)
        self._keys.insert(i, key)
        return key


def _edge_tag(t0: float, t1: float) -> tuple[str, float, float]:
    return ("motion", t0, t1)


class PoseChain:
    """Pose nodes at stamps, linked by one motion factor per consecutive pair."""

    def __init__(
        self,
        graph: IsamGraph,
        kind: PoseKind,
        motion: RelativeMotion,
        symbol_char: str = "x",
        stamp_tolerance: float = 1e-6,
    ) -> None:
        self.graph = graph
        self.kind: PoseKind = kind
        self.motion = motion
        self.registry = PoseNodeRegistry(symbol_char, stamp_tolerance)
        self.splits = 0

    def start(
        self, stamp: float, pose: Pose, covariance: npt.ArrayLike, batch: UpdateBatch
    ) -> int:
        """Create the first node with a prior (covariance in the tangent convention)."""
        if len(self.registry):
            raise SlamError("the pose chain has already started")
        key = self.registry.add(stamp)
        noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(covariance, dtype=np.float64))
        prior = (
            gtsam.PriorFactorPose2(key, pose, noise)
            if isinstance(pose, gtsam.Pose2)
            else gtsam.PriorFactorPose3(key, pose, noise)
        )
        batch.add(prior, ("prior", stamp))
        batch.values.insert(key, pose)
        return key

    def forget_before(self, stamp: float, batch: UpdateBatch) -> int:
        """Marginalize the nodes before ``stamp`` (never the newest) out of the graph
        (``IsamGraph.marginalize``, after committing ``batch``); how many went. Their
        information stays as a marginal on the oldest kept node; stamps before it are
        then out of range, as before the start."""
        keys = self.registry.drop_before(stamp)
        if keys:
            self.graph.commit(batch)
            self.graph.marginalize(keys, self.registry.keys)  # the kept nodes oldest first
        return len(keys)

    def _motion_factor(self, k0: int, k1: int, t0: float, t1: float) -> gtsam.NonlinearFactor:
        delta, cov = self.motion.relative(t0, t1)
        noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov, dtype=np.float64))
        if isinstance(delta, gtsam.Pose2):
            return gtsam.BetweenFactorPose2(k0, k1, delta, noise)
        return gtsam.BetweenFactorPose3(k0, k1, delta, noise)

    def ensure_node(self, stamp: float, batch: UpdateBatch) -> int:
        """Key of the node at ``stamp``, creating it (appended or split in) if needed."""
        found = self.registry.find(stamp)
        if found is not None:
            return found[1]
        if not len(self.registry):
            raise SlamError("no pose node exists yet")
        if stamp < self.registry.stamps[0]:
            raise SlamError(f"stamp {stamp} is before the first pose ({self.registry.stamps[0]})")
        if not self.motion.covers(stamp):
            raise SlamError(f"no motion data up to stamp {stamp}")
        before, after = self.registry.bracket(stamp)
        assert before is not None
        k0 = self.registry.key(before)
        key = self.registry.add(stamp)
        batch.add(self._motion_factor(k0, key, before, stamp), _edge_tag(before, stamp))
        if after is not None:
            k1 = self.registry.key(after)
            old = _edge_tag(before, after)
            if not batch.drop(old):
                batch.remove_tags.append(old)
            batch.add(self._motion_factor(key, k1, stamp, after), _edge_tag(stamp, after))
            self.splits += 1
        delta, _ = self.motion.relative(before, stamp)
        start = self.graph.pose(k0, self.kind, batch)
        batch.values.insert(key, start.compose(delta))  # type: ignore[arg-type]
        return key
