"""Global path planning on the topological map (paper §3.3).

A* with unit edge costs gives the path with the fewest nodes. The heuristic must stay
admissible for unit costs, so metric positions are turned into a hop-count lower bound:
h(n) = ceil(dist(n, goal) / longest_edge_m). With no positions it degrades to h = 0
(Dijkstra / breadth-first order), which is still optimal.

A query may name `blocked` edges (undirected pairs): a mission that could not drive an edge
re-plans around it (recovery, DESIGN §8) without changing the map. The heuristic stays
admissible (blocking only lengthens paths).
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Iterable, Mapping, Sequence


class NoPathError(LookupError):
    """The target cannot be reached from the start on this graph."""


def adjacency(edges: Iterable[tuple[int, int]], nodes: Iterable[int] = ()) -> dict[int, list[int]]:
    """Undirected adjacency lists (sorted, so planning is deterministic)."""
    adj: dict[int, set[int]] = {int(n): set() for n in nodes}
    for a, b in edges:
        a, b = int(a), int(b)
        if a == b:
            continue
        adj.setdefault(a, set()).add(b)
        adj.setdefault(b, set()).add(a)
    return {n: sorted(v) for n, v in adj.items()}


def edge_key(a: int, b: int) -> tuple[int, int]:
    """An undirected edge as a sorted pair."""
    a, b = int(a), int(b)
    return (a, b) if a <= b else (b, a)


def astar(
    adj: Mapping[int, Sequence[int]],
    start: int,
    goal: int,
    positions_m: Mapping[int, tuple[float, float]] | None = None,
    blocked: Iterable[tuple[int, int]] = (),
) -> list[int]:
    """The path with the fewest nodes from `start` to `goal`, both included, using no edge
    of `blocked` (in either direction).

    Raises KeyError for a node not in the graph and NoPathError when `goal` is unreachable.
    """
    if start not in adj:
        raise KeyError(f"unknown start node {start}")
    if goal not in adj:
        raise KeyError(f"unknown target node {goal}")

    hop_m = _longest_edge_m(adj, positions_m) if positions_m else 0.0

    def h(n: int) -> int:
        if not hop_m or positions_m is None:
            return 0
        (ax, ay), (bx, by) = positions_m[n], positions_m[goal]
        return math.ceil(math.hypot(ax - bx, ay - by) / hop_m - 1e-9)

    cut = {edge_key(a, b) for a, b in blocked}
    tie = itertools.count()  # FIFO among equal f, so equal-length paths resolve stably
    open_heap: list[tuple[int, int, int]] = [(h(start), next(tie), start)]
    g: dict[int, int] = {start: 0}
    parent: dict[int, int] = {}
    closed: set[int] = set()
    while open_heap:
        _, _, n = heapq.heappop(open_heap)
        if n == goal:
            path = [n]
            while n in parent:
                n = parent[n]
                path.append(n)
            return path[::-1]
        if n in closed:
            continue
        closed.add(n)
        for m in adj[n]:
            if cut and edge_key(n, m) in cut:
                continue
            cost = g[n] + 1
            if cost < g.get(m, math.inf):
                g[m] = cost
                parent[m] = n
                heapq.heappush(open_heap, (cost + h(m), next(tie), m))
    raise NoPathError(f"node {goal} is not reachable from node {start}")


def _longest_edge_m(
    adj: Mapping[int, Sequence[int]], positions_m: Mapping[int, tuple[float, float]]
) -> float:
    longest = 0.0
    for a, nbrs in adj.items():
        for b in nbrs:
            (ax, ay), (bx, by) = positions_m[a], positions_m[b]
            longest = max(longest, math.hypot(ax - bx, ay - by))
    return longest
