"""Onto the node relocalisation named (step 4 of :mod:`shared.method.relocalisation.relocalise`).

- :func:`approach`: turn to the chosen view of the answer, drive open loop to the approach
  standoff from the estimated position, and servo onto the node with the visual loops.
- :func:`reach_named_node`: look, approach; a named node the approach does not reach is no
  answer. The robot looks again from where the loops left it, and approaches what that look
  names (`RelocalisationParams.looks_after_miss` times). A robot that reaches no node it
  named is lost: it never names a node it could not reach.
- :func:`servo_probe`: the probe of a lost robot (:data:`Probe`): servo a few steps onto the
  best candidate, so that the next look is taken nearer a node.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import replace

from shared.method.geometry import Pose2D
from shared.method.navigation import (
    LocalNavigator,
    MissionEvents,
    NavigationParams,
    NodeApproach,
    NodeNotReached,
    dead_reckon,
    servo_to,
    turn_to,
)
from shared.method.ports import Base, Sensor
from shared.method.relocalisation.relocalise import Localisation, Probe, RelocalisationParams
from shared.method.topomap import Node, TopologicalMap

log = logging.getLogger(__name__)


def approach(loc: Localisation, tmap: TopologicalMap, sensor: Sensor, base: Base,
             local: LocalNavigator, nav_params: NavigationParams | None = None,
             events: MissionEvents | None = None) -> NodeApproach:
    """Step 4: onto the node `loc` named, with the visual loops. `tmap`'s node must carry its
    models (the navigator's reference). Raises NodeNotReached / Canceled like a mission."""
    if loc.lost or loc.node is None or loc.view is None or loc.position_m is None:
        raise ValueError("a lost robot has no node to approach")
    nav_params = nav_params or NavigationParams()
    there = tmap.node(loc.node)
    turn_to(base, there.view_direction_rad(loc.view), nav_params)
    here = Node(-1, Pose2D(loc.position_m[0], loc.position_m[1], 0.0),
                Pose2D(loc.position_m[0], loc.position_m[1], 0.0), ())
    dead_reckon(base, here, there, loc.view, nav_params)
    steps = servo_to(there, loc.view, sensor, base, local, nav_params, events or MissionEvents())
    return NodeApproach(there.id, loc.view, steps)


def reach_named_node(look: Callable[[], Localisation],
                     approach_to: Callable[[Localisation], object],
                     params: RelocalisationParams | None = None) -> Localisation:
    """Look (`look`: :func:`~shared.method.relocalisation.relocalise.locate` with its ports), then
    approach the node named (`approach_to`: :func:`approach` with its ports). Where the
    approach raises NodeNotReached the robot looks again from where the loops left it and
    approaches that look's answer, `params.looks_after_miss` times; the answer returned is
    the node reached, or lost (why in `message`) when the last look was lost or its node was
    not reached either. Canceled, and whatever else the ports raise, passes through.

    Why look again rather than name another node: a named node that is not reached was
    named from a position estimate that was off (world 5, `paper`: two starts of 40, the
    estimate 0.9 and 1.2 m from the truth, the node named 0.9 m from the candidate whose
    views were trusted). Servoing onto that candidate instead is no cure: one of the two
    candidates was itself a look-alike, and its loops declared it reached 1.5 m from it.
    The loops of the missed approach leave the robot near the place it sought (0.2 and
    0.5 m from a node, in the two), where the second look named a node it then reached in
    both. The bar of the second look is the first's."""
    params = params or RelocalisationParams()
    looks_after_miss = max(params.looks_after_miss, 0)
    loc = look()
    for miss in range(looks_after_miss + 1):
        if loc.lost or loc.node is None:
            return loc
        try:
            approach_to(loc)
            return loc
        except NodeNotReached as e:
            missed = replace(loc, node=None, view=None, lost=True,
                             message=f"lost: named node {loc.node} but could not reach it: "
                             f"{e} ({loc.message})")
        if miss < looks_after_miss:
            log.info("%s; looking again from where the approach stopped", missed.message)
            loc = look()
    return missed


def servo_probe(node_of: Callable[[int], Node], sensor: Sensor, base: Base,
                local: LocalNavigator, params: RelocalisationParams | None = None,
                nav_params: NavigationParams | None = None,
                events: MissionEvents | None = None) -> Probe:
    """The :data:`Probe` of a lost robot: turn to the view's direction (the compass reads the
    map's frame, as in the turn) and servo onto the node (`node_of`: the node with its models)
    for at most `params.probe_steps` control steps. Where it does not get there it stays
    where the loops left it; the next look is taken from there."""
    params, nav_params = params or RelocalisationParams(), nav_params or NavigationParams()

    def probe(node_id: int, view: int) -> bool:
        node = node_of(node_id)
        turn_to(base, node.view_direction_rad(view), nav_params)
        try:
            servo_to(node, view, sensor, base, local, nav_params, events or MissionEvents(),
                     max_steps=params.probe_steps)
        except NodeNotReached as e:
            log.info("probe of node %d (view %d) did not reach it: %s", node_id, view, e)
            return False
        return True

    return probe
