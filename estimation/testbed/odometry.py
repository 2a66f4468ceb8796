"""The chain of position nodes linked by linear odometry, with exact node insertion.

Linear odometry measures x_b − x_a = d + v, v ~ N(0, R), with R growing linearly in
time (R = σ² (t_b − t_a) I in the testbed world). A node at a stamp c between a and b
is inserted by replacing the edge with two edges

    x_c − x_a = α d + v₁,  v₁ ~ N(0, α R),      x_b − x_c = (1 − α) d + v₂,  v₂ ~ N(0, (1 − α) R),

with α = (t_c − t_a)/(t_b − t_a). The noises add up to v, so marginalizing x_c out
gives back the original factor exactly: creating pose nodes at requested stamps
(SlamEngine contract, paper step 3) changes no other estimate.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

from estimation.gaussian import FloatArray, InfoGaussian
from estimation.models import POSITION_DIM, linear_measurement_factor
from estimation.slam.base import SlamError
from estimation.slam.pose_factors import NS_PER_SECOND, pose_name, stamp_ns
from estimation.testbed.measurements import OdometryStep


@dataclass(frozen=True, slots=True, eq=False)
class OdometryEdge:
    """x(end_ns) − x(start_ns) = displacement + v, v ~ N(0, covariance)."""

    start_ns: int
    end_ns: int
    displacement: FloatArray
    covariance: FloatArray

    @classmethod
    def from_step(cls, step: OdometryStep) -> OdometryEdge:
        """The edge an ``OdometryStep`` measures (stamps as integer nanoseconds)."""
        return cls(
            stamp_ns(step.start_stamp), stamp_ns(step.stamp), step.displacement, step.covariance
        )

    def factor(self, prefix: str = "") -> InfoGaussian:
        eye = np.eye(POSITION_DIM)
        return linear_measurement_factor(
            [(pose_name(prefix, self.end_ns), eye), (pose_name(prefix, self.start_ns), -eye)],
            self.displacement,
            self.covariance,
        )

    def split(self, ns: int) -> tuple[OdometryEdge, OdometryEdge]:
        """The two edges through a node at ``ns`` (start < ns < end), see the module doc."""
        if not self.start_ns < ns < self.end_ns:
            raise SlamError(f"cannot split edge {self.start_ns}->{self.end_ns} at {ns}")
        alpha = (ns - self.start_ns) / (self.end_ns - self.start_ns)
        first = OdometryEdge(self.start_ns, ns, alpha * self.displacement, alpha * self.covariance)
        second = OdometryEdge(
            ns, self.end_ns, (1.0 - alpha) * self.displacement, (1.0 - alpha) * self.covariance
        )
        return first, second


def seconds(ns: int) -> float:
    return ns / NS_PER_SECOND


def position_covariance_at(joint: InfoGaussian, chain: OdometryChain, ns: int) -> FloatArray:
    """Posterior covariance (2x2) of the position at ``ns`` without inserting a node.

    At a node it is the node's marginal. Between nodes a and b, a node at ``ns`` would
    hang on the two half edges only (module docstring), so given x_a, x_b it is
    N((1 − α) x_a + α x_b, α (1 − α) R): its marginal is A P_ab Aᵀ + α (1 − α) R with
    A = [(1 − α) I, α I], exactly what ``pose_marginal`` would report after inserting it.
    """
    edge = chain.edge_around(ns)
    if edge is None:
        return joint.marginal([pose_name("", ns)]).covariance()
    a, b = edge.start_ns, edge.end_ns
    alpha = (ns - a) / (b - a)
    P_ab = joint.marginal([pose_name("", a), pose_name("", b)]).covariance()
    A = np.hstack([(1.0 - alpha) * np.eye(POSITION_DIM), alpha * np.eye(POSITION_DIM)])
    return np.asarray(A @ P_ab @ A.T + alpha * (1.0 - alpha) * edge.covariance)


class OdometryChain:
    """Sorted position nodes and the odometry edge between each consecutive pair."""

    def __init__(self, first_ns: int) -> None:
        self._nodes: list[int] = [first_ns]
        self._edges: dict[int, OdometryEdge] = {}  # keyed by start node

    @property
    def nodes(self) -> tuple[int, ...]:
        return tuple(self._nodes)

    @property
    def first(self) -> int:
        return self._nodes[0]

    @property
    def last(self) -> int:
        return self._nodes[-1]

    def __contains__(self, ns: object) -> bool:
        if not isinstance(ns, int):
            return False
        i = bisect.bisect_left(self._nodes, ns)
        return i < len(self._nodes) and self._nodes[i] == ns

    def append(self, edge: OdometryEdge) -> None:
        """Add the next edge; it must start at the newest node."""
        if edge.start_ns != self.last:
            raise SlamError(
                f"odometry step starts at {seconds(edge.start_ns)} s, but the newest pose "
                f"is at {seconds(self.last)} s (steps must be contiguous and in order)"
            )
        self._edges[edge.start_ns] = edge
        self._nodes.append(edge.end_ns)

    def edge_around(self, ns: int) -> OdometryEdge | None:
        """The edge to split for a node at ``ns``; ``None`` if a node exists there.

        Raises :class:`SlamError` for stamps outside [first, last] node.
        """
        if ns in self:
            return None
        if ns < self.first:
            raise SlamError(
                f"stamp {seconds(ns)} s is before the oldest pose held ({seconds(self.first)} s)"
            )
        if ns > self.last:
            raise SlamError(
                f"stamp {seconds(ns)} s is after the newest odometry ({seconds(self.last)} s)"
            )
        start = self._nodes[bisect.bisect_left(self._nodes, ns) - 1]
        return self._edges[start]

    def insert(self, ns: int) -> tuple[OdometryEdge, OdometryEdge, OdometryEdge] | None:
        """Insert a node at ``ns``; return (replaced edge, first, second) or ``None``."""
        edge = self.edge_around(ns)
        if edge is None:
            return None
        first, second = edge.split(ns)
        self._edges[first.start_ns] = first
        self._edges[second.start_ns] = second
        bisect.insort(self._nodes, ns)
        return edge, first, second

    def neighbours(self, ns: int) -> tuple[int, int] | None:
        """The nodes bracketing ``ns`` (``None`` if ``ns`` is a node); raises if outside."""
        edge = self.edge_around(ns)
        return None if edge is None else (edge.start_ns, edge.end_ns)

    def drop_oldest(self) -> int:
        """Forget the oldest node and its outgoing edge (after it was marginalized)."""
        if len(self._nodes) < 2:
            raise SlamError("cannot drop the only pose node")
        oldest = self._nodes.pop(0)
        self._edges.pop(oldest)
        return oldest
