"""A* against breadth-first search on many random graphs (fewest nodes is the contract)."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from shared.method.astar import NoPathError, adjacency, astar


def bfs_hops(adj, start, goal):
    dist = {start: 0}
    q = deque([start])
    while q:
        n = q.popleft()
        for m in adj[n]:
            if m not in dist:
                dist[m] = dist[n] + 1
                q.append(m)
    return dist.get(goal)


def random_geometric_graph(rng, n, radius):
    pos = rng.uniform(0, 10, size=(n, 2))
    edges = [
        (i, j)
        for i in range(n)
        for j in range(i + 1, n)
        if np.hypot(*(pos[i] - pos[j])) < radius
    ]
    return {i: (float(p[0]), float(p[1])) for i, p in enumerate(pos)}, edges


@pytest.mark.parametrize("use_positions", [True, False])
def test_astar_matches_bfs_on_random_graphs(use_positions):
    rng = np.random.default_rng(7)
    checked = unreachable = 0
    for _ in range(200):
        n = int(rng.integers(2, 40))
        positions, edges = random_geometric_graph(rng, n, radius=float(rng.uniform(1.5, 4.0)))
        adj = adjacency(edges, nodes=range(n))
        s, t = (int(v) for v in rng.integers(0, n, size=2))
        expected = bfs_hops(adj, s, t)
        if expected is None:
            with pytest.raises(NoPathError):
                astar(adj, s, t, positions if use_positions else None)
            unreachable += 1
            continue
        path = astar(adj, s, t, positions if use_positions else None)
        assert path[0] == s and path[-1] == t
        assert len(path) - 1 == expected
        for a, b in zip(path, path[1:], strict=False):
            assert b in adj[a]
        checked += 1
    assert checked > 100 and unreachable > 5  # both branches really exercised


def test_unknown_nodes_raise_keyerror():
    adj = adjacency([(0, 1), (1, 2)])
    with pytest.raises(KeyError):
        astar(adj, 0, 99)
    with pytest.raises(KeyError):
        astar(adj, 99, 0)


def test_start_equals_goal_is_a_one_node_path():
    adj = adjacency([(0, 1)])
    assert astar(adj, 1, 1) == [1]


def test_isolated_target_unreachable():
    adj = adjacency([(0, 1), (1, 2)], nodes=[0, 1, 2, 3])
    with pytest.raises(NoPathError, match="not reachable"):
        astar(adj, 0, 3)
