"""Shared GTSAM machinery of the iSAM2 SLAM engines (wheel-GPS, lidar-inertial).

What lives here, and the facts it relies on (reference/platform-notes.md §2,
reference/style-anchors.md "GTSAM Python examples", reference/ddf-math.md §2):

- :class:`IsamGraph` wraps one ``gtsam.ISAM2``. Factors reach it only through
  :class:`UpdateBatch`, and each batch is passed to exactly one ``ISAM2.update`` and
  then cleared, so no factor is ever added twice; it counts factors added/removed.
  Factors may carry a *tag* so that they can be removed later by tag.
- Pose-node chains with on-demand splitting live in ``pose_chain.py``; world-position
  factors and the world-frame position marginals in ``position_factors.py``.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import gtsam
import numpy as np
import numpy.typing as npt

from estimation.slam.base import SlamError

FloatArray = npt.NDArray[np.float64]
PoseKind = Literal["pose2", "pose3"]
Pose = gtsam.Pose2 | gtsam.Pose3

TANGENT_DIM: dict[str, int] = {"pose2": 3, "pose3": 6}


class InvalidPoseFactorError(SlamError):
    """A ``PoseFactor`` that cannot become a graph factor (shape, NaN, indefinite Λ)."""


def default_isam2_params() -> gtsam.ISAM2Params:
    """The parameters measured in platform-notes §2 (threshold 0.1, relinearize every
    step), with QR factorization instead of Cholesky.

    iSAM2 eliminates the newest nodes last, so a newest node's pivot is its marginal
    information while its Hessian diagonal holds the edges of a few ms to its
    neighbours: lidar-inertial, metre-level uncertainty against IMU/wheel edges of
    sigma ~1e-5 m; wheel-GPS after a start from a GPS fix (yaw sigma pi), a 10 ms
    motion edge of sigma 1e-4 (a restarted robot died of it,
    tests/slam/test_wheel_gps_restart.py). The pivot then loses more than the ~8 digits
    GTSAM 4.3's Cholesky accepts before it throws IndeterminantLinearSystem; QR works
    on the square root (half the digits). Priors do not change that; only the model
    would."""
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(0.1)
    params.relinearizeSkip = 1
    params.setFactorization("QR")
    return params


def window_cutoff(oldest: float, newest: float, window: tuple[float, float] | None) -> float | None:
    """Where a sliding window ``(window_s, step_s)`` over node stamps cuts: at
    ``newest - window_s`` once the oldest node is ``window_s + step_s`` behind the
    newest, else ``None`` (also without a window): the engines' slides."""
    if window is None or oldest >= newest - window[0] - window[1]:
        return None
    return newest - window[0]


def key_groups(ordered: Sequence[Sequence[int]], first: int) -> gtsam.KeyGroupMap:
    """iSAM2's constrained ordering: the non-empty groups of ``ordered`` numbered in
    order from ``first`` (GTSAM wants consecutive numbers; CCOLAMD wants each below the
    number of variables, so a map listing every variable, possibly one per group, starts
    at 0; an incremental update's unlisted variables are group 0, so there start at 1)."""
    groups = gtsam.KeyGroupMap()
    for number, group in enumerate((g for g in ordered if g), start=first):
        for key in group:
            groups.insert2(key, number)
    return groups


# --------------------------------------------------------------------------- graph ledger
@dataclass
class UpdateBatch:
    """New factors, new values and tagged removals for one ``ISAM2.update``."""

    factors: list[gtsam.NonlinearFactor] = field(default_factory=list)
    tags: list[Hashable | None] = field(default_factory=list)
    values: gtsam.Values = field(default_factory=gtsam.Values)
    remove_tags: list[Hashable] = field(default_factory=list)

    def add(self, factor: gtsam.NonlinearFactor, tag: Hashable | None = None) -> None:
        self.factors.append(factor)
        self.tags.append(tag)

    def drop(self, tag: Hashable) -> bool:
        """Withdraw a not yet committed factor by tag; ``False`` if it is not pending."""
        if tag in self.tags:
            i = self.tags.index(tag)
            del self.factors[i]
            del self.tags[i]
            return True
        return False

    @property
    def empty(self) -> bool:
        return not self.factors and not self.remove_tags and self.values.size() == 0


#: removed factors' slots an ``ISAM2`` may keep before :meth:`IsamGraph.marginalize`
#: rebuilds it (about 55 bytes each: 2.7 MB)
DEAD_SLOTS_MAX = 50_000


class IsamGraph:
    """One iSAM2 instance fed only by :class:`UpdateBatch` es (each factor passed once).

    ``dead_slots_max``: GTSAM never reuses the slot of a removed factor (its factor
    graph keeps a null entry, about 55 bytes, measured), so an engine that replaces
    factors and slides its window grows by its factor rate (24 slots per sim second
    for the wheel-GPS robot of the default fleet, 13 for the lidar one: 5 and 3 MB/h);
    ``marginalize`` rebuilds iSAM2 from its live factors once more slots than that are
    dead (:meth:`compact`)."""

    def __init__(
        self, params: gtsam.ISAM2Params | None = None, *, dead_slots_max: int = DEAD_SLOTS_MAX
    ) -> None:
        if dead_slots_max < 0:
            raise ValueError(f"dead_slots_max must be >= 0, not {dead_slots_max}")
        self.params = params if params is not None else default_isam2_params()
        self.isam = gtsam.ISAM2(self.params)
        self.dead_slots_max = dead_slots_max
        self.compactions = 0
        self._index_of_tag: dict[Hashable, int] = {}
        self._live: dict[int, gtsam.NonlinearFactor] = {}  # iSAM2 index -> the factor
        self.factors_added = 0
        self.factors_removed = 0
        self.updates = 0
        self.reeliminated = 0  # variables the last update re-eliminated

    def commit(
        self,
        batch: UpdateBatch,
        root_keys: Sequence[int] = (),
        recent_keys: Sequence[int] = (),
    ) -> None:
        """Run one ``ISAM2.update`` with the batch's content, then clear the batch.

        ``root_keys`` are re-eliminated last by this update, so they sit at the top of
        the Bayes tree and a joint marginal over them right after is read there instead
        of walking the tree once per key. iSAM2's constrained ordering, in groups that
        are eliminated one after the other: any variable not listed first, then
        ``recent_keys``, the batch's new keys, and ``root_keys`` last (empty groups
        skipped: iSAM2 wants consecutive group numbers); ``root_keys`` also get extra
        re-elimination. In an incremental update the groups order only the variables it
        re-eliminates (GTSAM drops the rest); when iSAM2 reorders the whole graph they
        order all of it, which is why keys it does not hold are left out.

        ``recent_keys`` are the states from the oldest root key on, so older states are
        eliminated before them. Without that group, COLAMD's minimum-degree order of the
        re-eliminated top eliminated the chain of states below an old, densely filled
        group first, which lifted that group into the root; from there every later
        update re-eliminated the whole chain from it to the newest state. On a 60 s
        lidar-inertial run of the default fleet that grew from 10 to 194 re-eliminated
        variables per detection (``reeliminated``), and the pose marginal from 1 to
        60 ms (benchmarks/field_compute.py measures the pose marginal's cost).

        The model is unchanged; iSAM2's partial relinearization makes its estimate
        depend on the order at the level of its own approximation. An empty batch
        commits nothing (``root_keys`` then stay where they are)."""
        if batch.empty:
            return
        graph = gtsam.NonlinearFactorGraph()
        for factor in batch.factors:
            graph.add(factor)
        remove = [self._index_of_tag.pop(tag) for tag in batch.remove_tags]
        if root_keys:
            extra = gtsam.KeyList()
            root = {int(k) for k in root_keys}
            stored = batch.values.keys()  # a gtsam KeyVector
            new = {int(k) for k in stored} - root
            recent = [
                key
                for key in dict.fromkeys(int(k) for k in recent_keys)
                if key not in root and key not in new and self.isam.valueExists(key)
            ]
            groups = key_groups([recent, sorted(new), sorted(root)], first=1)
            for key in sorted(root):
                extra.push_back(key)
            result = self.isam.update(graph, batch.values, remove, groups, None, extra)
        else:
            result = self.isam.update(graph, batch.values, remove)
        for index in remove:
            del self._live[index]
        new_indices = result.getNewFactorsIndices()
        for factor, tag, index in zip(batch.factors, batch.tags, new_indices, strict=True):
            self._live[int(index)] = factor
            if tag is not None:
                self._index_of_tag[tag] = int(index)
        self.factors_added += len(batch.factors)
        self.factors_removed += len(remove)
        self.updates += 1
        self.reeliminated = int(result.getVariablesReeliminated())
        batch.factors.clear()
        batch.tags.clear()
        batch.remove_tags.clear()
        batch.values = gtsam.Values()

    def marginalize(self, keys: Sequence[int], order: Sequence[int] = ()) -> None:
        """Marginalize ``keys`` out of iSAM2 (fixed-lag smoothing; ``batch`` s commit first).

        One update re-eliminates every variable with ``keys`` in the first ordering
        group, so they are eliminated before all others and sit in the leaf cliques of
        the Bayes tree, then the variables not in ``order``, then those of ``order`` one
        by one (a chain's states oldest first: the newest ends at the root, where the
        next updates touch only the top of the tree; left to COLAMD, an old state could
        end there and every later update re-eliminate the chain from it, as the
        ``recent_keys`` of ``commit`` explain). ``ISAM2.marginalizeLeaves`` then
        replaces the factors on ``keys`` by their Gaussian marginal on the variables
        they touch (a ``LinearContainerFactor``
        at the current linearization point, which stays fixed for those variables). The
        factors it removed leave this ledger and their tags; the marginal factors join
        it untagged. The estimate of the rest is the full smoother's up to that frozen
        linearization. Cost: one re-elimination of the whole graph (the path from the
        oldest variables to the root of a chain is all of it); keep calls occasional.
        """
        keys = [int(k) for k in dict.fromkeys(keys) if self.isam.valueExists(int(k))]
        if not keys:
            return
        stored = self.isam.getLinearizationPoint().keys()  # a gtsam KeyVector
        held = [int(k) for k in stored]
        gone = set(keys)
        last = [k for k in dict.fromkeys(int(k) for k in order) if k not in gone]
        listed = gone | set(last)
        ordered = [keys, [k for k in held if k not in listed], *([k] for k in last)]
        groups, every = key_groups(ordered, first=0), gtsam.KeyList()  # every key listed
        for key in held:
            every.push_back(key)
        self.isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), [], groups, None, every)
        leaves = gtsam.KeyList()
        for key in keys:
            leaves.push_back(key)
        added, deleted = self.isam.marginalizeLeavesWithIndices(leaves)
        removed = {int(i) for i in deleted}
        for index in removed:
            del self._live[index]
        self._index_of_tag = {t: i for t, i in self._index_of_tag.items() if i not in removed}
        factors = self.isam.getFactorsUnsafe()
        for index in added:
            self._live[int(index)] = factors.at(int(index))
        self.factors_added += len(added)
        self.factors_removed += len(removed)
        self.updates += 1
        if self.dead_slots() > self.dead_slots_max:
            self.compact(last)

    def dead_slots(self) -> int:
        """Slots of removed factors iSAM2 still keeps (null entries of its factor graph)."""
        factors = self.isam.getFactorsUnsafe()
        return int(factors.size() - factors.nrFactors())

    def compact(self, order: Sequence[int] = ()) -> None:
        """Rebuild iSAM2 from its live factors, dropping the removed factors' slots.

        One batch ``ISAM2.update`` of a fresh instance with every live factor (in index
        order, so the ledger maps old to new indices in order) at the old linearization
        point, variables eliminated as in :meth:`marginalize` (those not in ``order``
        first, then ``order`` one by one). The model and the linearization point are
        unchanged, and so is the estimate at the rebuild (tests/slam/
        test_isam_compaction.py: to 1e-9); the fresh instance has no partial (wildfire)
        updates or relinearization history behind it, so later estimates may differ
        from the old instance's by iSAM2's own approximation. Cost: one elimination of
        the whole graph."""
        old = self.isam.getFactorsUnsafe()
        indices = sorted(self._live)
        graph = gtsam.NonlinearFactorGraph()
        for index in indices:
            graph.add(old.at(index))
        theta = self.isam.getLinearizationPoint()
        stored = theta.keys()  # a gtsam KeyVector
        held = {int(k) for k in stored}
        last = [k for k in dict.fromkeys(int(k) for k in order) if k in held]
        ordered = [sorted(held - set(last)), *([k] for k in last)]
        groups = key_groups(ordered, first=0)  # every key listed, maybe one per group
        fresh = gtsam.ISAM2(self.params)
        result = fresh.update(graph, theta, [], groups, None, gtsam.KeyList())
        new = [int(i) for i in result.getNewFactorsIndices()]
        renumber = dict(zip(indices, new, strict=True))
        self._live = {renumber[i]: self._live[i] for i in indices}
        self._index_of_tag = {t: renumber[i] for t, i in self._index_of_tag.items()}
        self.isam = fresh
        self.compactions += 1
        self.updates += 1

    def live_factors(self) -> list[gtsam.NonlinearFactor]:
        """The factors iSAM2 holds now (added and not removed), as they were added."""
        return [self._live[i] for i in sorted(self._live)]

    def has_tag(self, tag: Hashable) -> bool:
        return tag in self._index_of_tag

    def tagged(self, tag: Hashable) -> gtsam.NonlinearFactor | None:
        """The live factor committed with ``tag`` (``None`` if there is none)."""
        index = self._index_of_tag.get(tag)
        return None if index is None else self._live[index]

    @property
    def active_factors(self) -> int:
        """Factors added minus factors removed, by this ledger's count."""
        return self.factors_added - self.factors_removed

    def graph_factor_count(self) -> int:
        """Non-null factors iSAM2 itself holds (should equal :attr:`active_factors`)."""
        return int(self.isam.getFactorsUnsafe().nrFactors())

    def pose(self, key: int, kind: PoseKind, batch: UpdateBatch | None = None) -> Pose:
        """Current estimate of a pose key (looking into an uncommitted batch first)."""
        if batch is not None and batch.values.exists(key):
            return batch.values.atPose2(key) if kind == "pose2" else batch.values.atPose3(key)
        if kind == "pose2":
            return self.isam.calculateEstimatePose2(key)
        return self.isam.calculateEstimatePose3(key)


@dataclass(frozen=True)
class SlamGraphExport:
    """An engine's factor graph for the centralized reference (estimation/slam/reference.py).

    ``factors`` are the live factors (GTSAM factors or ``RekeyableFactor`` s), ``values``
    the current estimate of every key, ``pose_keys`` the pose key at each requested
    stamp (nodes created where none existed), ``value_kinds`` the value type of each
    symbol character (``"pose2"``, ``"pose3"``, ``"vector"``, ``"bias"``).
    """

    factors: list[gtsam.NonlinearFactor]
    values: gtsam.Values
    pose_keys: dict[float, int]
    pose_kind: PoseKind
    value_kinds: dict[str, str]
