"""Communication topology checks.

HS-CF is exact only where the channel filter's two ends have no other path between
them (ddf-math §5.3, §8): on a cycle the same information returns by another route
and is counted twice. An edge is on a cycle exactly when it is not a bridge of the
graph, so HS-CF is allowed only on bridges.
"""

from __future__ import annotations

from collections.abc import Iterable

Edge = tuple[str, str]


def _canonical(edge: Edge) -> Edge:
    a, b = edge
    return (a, b) if a <= b else (b, a)


def _connected(nodes: set[str], edges: set[Edge], start: str, goal: str) -> bool:
    adjacency: dict[str, set[str]] = {n: set() for n in nodes}
    for a, b in edges:
        adjacency[a].add(b)
        adjacency[b].add(a)
    seen, frontier = {start}, [start]
    while frontier:
        node = frontier.pop()
        if node == goal:
            return True
        for nxt in adjacency[node] - seen:
            seen.add(nxt)
            frontier.append(nxt)
    return False


def edges_on_cycles(edges: Iterable[Edge]) -> set[Edge]:
    """The (canonically ordered) edges that lie on at least one cycle."""
    unique = {_canonical(e) for e in edges if e[0] != e[1]}
    nodes = {n for e in unique for n in e}
    return {e for e in unique if _connected(nodes, unique - {e}, e[0], e[1])}


def is_tree(edges: Iterable[Edge]) -> bool:
    """True if the graph has no cycle (a forest: every link may use HS-CF)."""
    return not edges_on_cycles(edges)
