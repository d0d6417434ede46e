"""Recovery instead of failure (DESIGN §8, issue #10): a node not reached is not yet the end.

When local navigation gives up on a node (`NodeNotReached`: its step budget spent, e.g. an
obstacle put across the edge after the map was taught), the robot backs off to the node it
last stood on, relocalises, and drives the same edge once more. Relocalising
(:func:`relocalise_step`) is re-approaching that node with the visual loops first; when that
fails — the robot is not where its odometry says — the global relocalisation
(``shared.method.relocalisation``, DESIGN §8) names the node it stands on, which may be another one,
and the mission re-plans from there. An edge that fails again is blocked for this goal — the
map itself is left alone, the obstacle may go — and the mission re-plans around it with A*.
The goal fails only when no path is left (`astar.NoPathError`: unreachable), when the robot
can neither get back onto the node it came from nor find itself (`NodeNotReached`, or the
relocalisation's own error), or when the recoveries one leg may spend are spent
(`NodeNotReached`).

The policy is free of the bus: `drive` runs one planned path (``run_mission`` on the
controller's or the simulation's ports), `recover` brings the robot back onto a node (the
controller: back off by odometry, then :func:`relocalise_step`), so it is tested with scripted
ports.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

from shared.method.astar import edge_key
from shared.method.navigation import NodeApproach, NodeNotReached
from shared.method.topomap import TopologicalMap

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RecoveryParams:
    #: drives of one edge before it is blocked: the first and one retry
    attempts_per_edge: int = 2
    #: recoveries one leg may spend in all (each edge is blocked after `attempts_per_edge`
    #: failures, so this only bounds a map where edge after edge fails)
    max_recoveries: int = 6

    def __post_init__(self) -> None:
        if self.attempts_per_edge < 1 or self.max_recoveries < 0:
            raise ValueError("attempts_per_edge must be >= 1 and max_recoveries >= 0")


@dataclass
class RecoveryState:
    """What one goal's recoveries did so far (its feedback: `recoveries`, `blocked_edges`)."""

    recoveries: int = 0
    blocked_edges: list[tuple[int, int]] = field(default_factory=list)
    failures: dict[tuple[int, int], int] = field(default_factory=dict)


#: drive(path, start_view, driven): run `path` (from the node the robot stands on, reached on
#: model `start_view`); `driven` are the nodes this leg passed before path[0]. Returns the
#: approaches; raises NodeNotReached (with the approaches made) or Canceled.
Drive = Callable[[list[int], "int | None", tuple[int, ...]], list[NodeApproach]]
#: recover(node, view, failed_node): bring the robot from wherever it stopped on the way to
#: `failed_node` back onto a node of the map — `node` (reached before on model `view`), or the
#: one relocalisation found it on; returns (the node it stands on, the model it reached it
#: on). Raises NodeNotReached when it cannot.
Recover = Callable[[int, "int | None", int], "tuple[int, int | None]"]


def relocalise_step(node: int, reapproach: Callable[[], int | None],
                    localize: Callable[[], tuple[int, int | None] | None]
                    ) -> tuple[int, int | None]:
    """Recovery's relocalise step: re-approach `node` visually (`reapproach`: returns the
    model reached, raises NodeNotReached); when that fails, relocalise globally (`localize`:
    the (node, view) the robot now stands on, or None when it is lost). Returns the node the
    robot stands on and its view; raises NodeNotReached when it is lost."""
    try:
        return node, reapproach()
    except NodeNotReached as e:
        log.info("node %d not re-approached (%s): relocalising globally", node, e)
        first = e
    place = localize()
    if place is None:
        raise NodeNotReached(f"{first}; relocalisation found the robot lost", node=node) \
            from None
    log.info("relocalised on node %d (view %s) after failing to re-approach node %d",
             place[0], place[1], node)
    return place


def navigate_with_recovery(
    tmap: TopologicalMap, start_node: int, target_node: int, *, drive: Drive,
    recover: Recover, params: RecoveryParams | None = None, state: RecoveryState | None = None,
    start_view: int | None = None,
    on_recovery: Callable[[RecoveryState], None] | None = None,
) -> tuple[list[int], list[NodeApproach]]:
    """Drive from `start_node` to `target_node`, recovering from nodes not reached.

    Returns the nodes driven (start to target, a re-planned path's included) and the
    approaches. Raises KeyError (unknown node), astar.NoPathError (no path left around the
    blocked edges), NodeNotReached, Canceled. `on_recovery` sees `state` after each recovery
    is counted, before the robot moves back.
    """
    params = params or RecoveryParams()
    state = state if state is not None else RecoveryState()
    node, view = start_node, start_view
    path = tmap.plan(node, target_node, state.blocked_edges)
    driven: list[int] = []  # nodes passed before path[0]
    approaches: list[NodeApproach] = []
    while True:
        try:
            approaches += drive(path, view, tuple(driven))
            return [*driven, *path], approaches
        except NodeNotReached as e:
            approaches += e.approaches
            if e.approaches:
                node, view = e.approaches[-1].node, e.approaches[-1].view
            failed = e.node if e.node is not None else path[path.index(node) + 1]
            if state.recoveries >= params.max_recoveries:
                raise NodeNotReached(f"{e} (after {state.recoveries} recoveries)",
                                     approaches, node=failed, from_node=node) from None
            edge = edge_key(node, failed)
            state.recoveries += 1
            state.failures[edge] = state.failures.get(edge, 0) + 1
            blocked = state.failures[edge] >= params.attempts_per_edge
            if blocked:
                state.blocked_edges.append(edge)
            log.info("node %d not reached from node %d: recovery %d, %s", failed, node,
                     state.recoveries, "edge blocked, re-planning" if blocked else
                     "backing off to try again")
            if on_recovery:
                on_recovery(state)
            here, view = recover(node, view, failed)
            if here == node:  # back where it was: the same edge once more, or around it
                driven += path[:path.index(node)]
                path = (tmap.plan(node, target_node, state.blocked_edges) if blocked
                        else path[path.index(node):])
            else:  # relocalisation put it elsewhere: a new plan from there
                log.info("recovered onto node %d, not %d: re-planning from it", here, node)
                driven += path[:path.index(node) + 1]
                node = here
                path = tmap.plan(node, target_node, state.blocked_edges)
                if len(path) == 1:  # found itself on the target
                    return [*driven, *path], approaches
