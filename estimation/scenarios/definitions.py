"""DDF scenario definitions (ddf-math §9): variable sets, sensors and topology.

Every scenario is plain data: robots with the targets they track, an optional static
local bias S_i (the fgDDF hardware scenarios' sensor offset, measured directly), their
noise levels, and the communication graph as an edge list. Targets follow paper eq. 8
(dt = 0.1, Q = 0.08 I₄, prior N(0, 100 I₄)); biases have the prior N((5, 5), 10 I₂).

Target measurements are either ``"biased"``: z = [X + s_E, Y + s_N] + v (the fgDDF
scenarios, :func:`estimation.models.target_position_factor`) or ``"position"``:
z = [X, Y] + v (the homogeneous check 6).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from estimation.gaussian import FloatArray
from estimation.models import POSITION_DIM, TARGET_DIM, ConstantVelocityModel

TARGET_PRIOR_COV = 100.0
BIAS_PRIOR_MEAN = (5.0, 5.0)
BIAS_PRIOR_COV = 10.0
BIAS_TRUTH = (3.0, 4.0)


def diag(*values: float) -> FloatArray:
    return np.diag(np.asarray(values, dtype=float))


@dataclass(frozen=True)
class RobotSpec:
    """One robot's variable set χ^i and sensors."""

    name: str
    targets: tuple[str, ...]
    biases: tuple[str, ...] = ()
    target_R: FloatArray = field(default_factory=lambda: diag(1.0, 10.0))  # noqa: N815
    bias_R: FloatArray = field(default_factory=lambda: diag(3.0, 3.0))  # noqa: N815
    measurement: Literal["biased", "position"] = "biased"

    @property
    def variables(self) -> tuple[str, ...]:
        return (*self.targets, *self.biases)

    @property
    def blocks(self) -> list[tuple[str, int]]:
        return [(t, TARGET_DIM) for t in self.targets] + [(b, POSITION_DIM) for b in self.biases]

    def bias_of(self, target: str) -> str | None:
        """The bias that offsets this robot's measurements of ``target`` (same replica)."""
        suffix = target[target.index("#"):] if "#" in target else ""
        for b in self.biases:
            if (b[b.index("#"):] if "#" in b else "") == suffix:
                return b
        return None


@dataclass(frozen=True)
class Scenario:
    """Robots, communication edges, and whether targets move."""

    name: str
    robots: tuple[RobotSpec, ...]
    edges: tuple[tuple[str, str], ...]
    dynamic: bool = True
    model: ConstantVelocityModel = field(default_factory=ConstantVelocityModel)
    copies: int = 1

    def robot(self, name: str) -> RobotSpec:
        for r in self.robots:
            if r.name == name:
                return r
        raise KeyError(name)

    def neighbours(self, name: str) -> list[str]:
        out = {b for a, b in self.edges if a == name} | {a for a, b in self.edges if b == name}
        return sorted(out)

    def common(self, a: str, b: str) -> tuple[str, ...]:
        """χ_C^{ab} by exact names, sorted."""
        return tuple(sorted(set(self.robot(a).variables) & set(self.robot(b).variables)))

    def shared_anywhere(self, name: str) -> set[str]:
        """The robot's variables that any other robot also holds (global 'common' tag, §3)."""
        mine = set(self.robot(name).variables)
        others = set().union(*(set(r.variables) for r in self.robots if r.name != name))
        return mine & others

    @property
    def targets(self) -> tuple[str, ...]:
        seen: dict[str, None] = {}
        for r in self.robots:
            seen.update(dict.fromkeys(r.targets))
        return tuple(seen)

    @property
    def biases(self) -> tuple[str, ...]:
        return tuple(b for r in self.robots for b in r.biases)

    @property
    def team_blocks(self) -> list[tuple[str, int]]:
        """The full team state (what homogeneous fusion would send)."""
        return [(t, TARGET_DIM) for t in self.targets] + [(b, POSITION_DIM) for b in self.biases]

    def is_tree(self) -> bool:
        names = [r.name for r in self.robots]
        if len(self.edges) != len(names) - 1:
            return False
        reached, frontier = {names[0]}, [names[0]]
        while frontier:
            for n in self.neighbours(frontier.pop()):
                if n not in reached:
                    reached.add(n)
                    frontier.append(n)
        return len(reached) == len(names)

    def diameter(self) -> int:
        """The longest shortest path (in links) between two robots of the graph."""
        best = 0
        for start in (r.name for r in self.robots):
            dist, frontier = {start: 0}, [start]
            while frontier:
                nxt = []
                for a in frontier:
                    for b in self.neighbours(a):
                        if b not in dist:
                            dist[b] = dist[a] + 1
                            nxt.append(b)
                frontier = nxt
            if len(dist) != len(self.robots):
                raise ValueError(f"{self.name}: communication graph is not connected")
            best = max(best, max(dist.values()))
        return best

    def static(self) -> Scenario:
        return Scenario(self.name + "_static", self.robots, self.edges, False, self.model)

    def replicated(self, copies: int) -> Scenario:
        """``copies`` independent replicas of every variable (``"T1#0"``, ``"T1#1"``, …).

        The replicas never share a factor, so one run of the replicated scenario is
        ``copies`` independent Monte Carlo runs evaluated with one set of (larger,
        block-diagonal) matrix operations: the Monte Carlo "vectorisation".
        """
        robots = tuple(
            replace(
                r,
                targets=tuple(f"{t}#{c}" for c in range(copies) for t in r.targets),
                biases=tuple(f"{b}#{c}" for c in range(copies) for b in r.biases),
            )
            for r in self.robots
        )
        return Scenario(self.name, robots, self.edges, self.dynamic, self.model, copies)


def _chain(names: Sequence[str]) -> tuple[tuple[str, str], ...]:
    return tuple(itertools.pairwise(names))


def anchor() -> Scenario:
    """The §9 anchor: {T1, S1} and {T1, S2}, both measure T1 with R = diag(1, 10)."""
    robots = (RobotSpec("r0", ("T1",), ("S1",)), RobotSpec("r1", ("T1",), ("S2",)))
    return Scenario("anchor", robots, (("r0", "r1"),))


def two_targets_two_robots() -> Scenario:
    """fgDDF ``inputFile_2T_2A``: {T1, T2, S1} (R = diag(1, 10)) and {T2, S2} (R = diag(3, 3))."""
    robots = (
        RobotSpec("r0", ("T1", "T2"), ("S1",), diag(1.0, 10.0)),
        RobotSpec("r1", ("T2",), ("S2",), diag(3.0, 3.0)),
    )
    return Scenario("2T_2A", robots, (("r0", "r1"),))


def five_targets_chain() -> Scenario:
    """fgDDF ``inputFile_5T_3A``: chain r0-r1-r2 over {T1,T2,S1}, {T2,T3,T4,S2}, {T4,T5,S3}."""
    R = diag(1.0, 5.0)
    robots = (
        RobotSpec("r0", ("T1", "T2"), ("S1",), R),
        RobotSpec("r1", ("T2", "T3", "T4"), ("S2",), R),
        RobotSpec("r2", ("T4", "T5"), ("S3",), R),
    )
    return Scenario("5T_3A", robots, _chain(["r0", "r1", "r2"]))


def cycle3() -> Scenario:
    """Three robots {T1, S_i} on a triangle (a cycle: HS-CF double counts, check 11)."""
    robots = tuple(RobotSpec(f"r{i}", ("T1",), (f"S{i + 1}",)) for i in range(3))
    return Scenario("cycle3", robots, (("r0", "r1"), ("r1", "r2"), ("r0", "r2")))


def homogeneous_pair() -> Scenario:
    """Two robots that both hold only T1 and measure its position (check 6)."""
    robots = (
        RobotSpec("r0", ("T1",), (), diag(1.0, 10.0), measurement="position"),
        RobotSpec("r1", ("T1",), (), diag(3.0, 3.0), measurement="position"),
    )
    return Scenario("homogeneous_2A", robots, (("r0", "r1"),))


def team(n_targets: int = 100, n_robots: int = 5) -> Scenario:
    """A chain team: robot r holds its own block of targets plus the first target of the
    next robot's block (one common target per link), and a local bias."""
    per = n_targets // n_robots
    names = [f"r{i}" for i in range(n_robots)]
    robots = []
    for i, name in enumerate(names):
        own = [f"T{i * per + k + 1}" for k in range(per)]
        if i + 1 < n_robots:
            own.append(f"T{(i + 1) * per + 1}")
        robots.append(RobotSpec(name, tuple(own), (f"S{i + 1}",), diag(1.0, 5.0)))
    return Scenario(f"{n_targets}T_{n_robots}A", tuple(robots), _chain(names))


SCENARIOS = {
    "anchor": anchor,
    "2T_2A": two_targets_two_robots,
    "5T_3A": five_targets_chain,
    "cycle3": cycle3,
    "homogeneous_2A": homogeneous_pair,
    "100T_5A": team,
}
