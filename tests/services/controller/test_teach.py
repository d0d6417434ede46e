"""Teaching a map through the running system (issue #10), over REST.

The real planner (with a state directory), base, sensor, two recognition workers and
controller run in threads on a loopback router, the gateway over them (ZenohBackend); the
world is world 0, profile `none` (this is about the plumbing: the robot drives the path over
the bus, the sensor triangulates the models, the planner stores them). The planner starts on
a 3-node map of a stretch of the corridor; a 4-node map of the same stretch is taught, compared
with the one the offline build (`shared.sim.exploration.explore`, what `stereonav map build` runs)
makes of the same path, activated, and navigated on. The whole default map taught and compared
with `stereonav map build`'s: the last test. All slow (`make test-slow`); the quick suite has
the planner's map library (tests/services/planner/test_map_library.py) and the routes (test_gateway*.py).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import pytest

from services import controller
from services.controller import ControllerParams
from services.gateway.zenoh_backend import ZenohBackend
from shared.method.teaching import ExplorationParams
from shared.method.topomap import TopologicalMap, load_map
from shared.sim.exploration import exploration_path, explore
from shared.sim.mapbuild import save_built
from shared.sim.perturbation import profile
from tests.services.gateway.test_gateway import client_of
from tests.support.scripted_system import ROBOT, real_services
from tests.support.service_harness import (
    ServiceThread,
    mid_corridor_m,
    settings_for,
    wait_ready,
)
from tests.support.wait import wait_until

API = "/api/v1"
WAIT_S = 240.0


def corridor_path(world) -> np.ndarray:
    start = mid_corridor_m(world)
    # 0.9 m between the 4 taught nodes: no edge between every other node (1.8 m > 1.6 m)
    return np.array([start, start + np.array([2.7, 0.0])])


class TaughtSystem:
    """The services, a gateway client; ``state``: the planner's state directory."""

    def __init__(self, stack: ExitStack, start_map: Path, state: Path, world, sim: str,
                 params: ControllerParams, base_noise: str | None = None) -> None:
        router, client = stack.enter_context(real_services(
            start_map, world, profile=sim, planner_state_dir=state, base_noise=base_noise))
        ctl = ServiceThread(controller.run, settings_for(router, "controller", profile=sim,
                                                         state_dir=state / "controller"),
                            params=params)
        stack.callback(ctl.stop)
        wait_ready(client, ctl, timeout_s=60.0)
        backend = ZenohBackend(client, timeout_s=30.0)
        stack.callback(backend.close)
        self.http = stack.enter_context(client_of(backend))
        self.state = state

    def wait(self, url: str, states: tuple[str, ...], timeout_s: float = WAIT_S,
             seen: list | None = None) -> dict:
        last: list[dict] = []

        def reached() -> dict | None:
            body = self.http.get(url).json()
            last[:] = [body]
            if seen is not None:
                seen.append(body)
            return body if body["state"] in states else None

        return wait_until(reached, timeout_s, interval_s=0.2,
                          message=lambda: f"{url} not {states}: {last}")

    def goal(self, target: int) -> dict:
        r = self.http.post(f"{API}/goals", json={"robot_id": ROBOT, "target_node": target})
        assert r.status_code == 202, r.text
        return r.json()


def assert_same_map_within_noise(taught: TopologicalMap, built: TopologicalMap,
                                 tol_m: float) -> None:
    """Same nodes (poses within ``tol_m``), same edges, the same views, models of similar
    size; the same provenance."""
    assert len(taught.nodes) == len(built.nodes)
    assert taught.edges == built.edges
    for a, b in zip(taught.nodes, built.nodes, strict=True):
        assert a.true_pose is None  # the map a robot taught holds its belief only
        pa, pb = a.pose, b.pose
        assert np.hypot(pa.x_m - pb.x_m, pa.y_m - pb.y_m) < tol_m, (a.id, pa, pb)
        assert [m.pan_rad for m in a.models] == pytest.approx([m.pan_rad for m in b.models])
        na = np.array([m.n_segments for m in a.models])
        nb = np.array([m.n_segments for m in b.models])
        assert np.all(np.abs(na - nb) <= 0.25 * nb + 5), (a.id, na, nb)
    for key in ("world_seed", "profile"):
        assert taught.meta.get(key) == built.meta.get(key), key


@pytest.fixture(scope="module")
def world0_maps(world0, tmp_path_factory) -> tuple[Path, TopologicalMap]:
    """The planner's start map (3 nodes) and the offline build of the map to teach (4)."""
    path = corridor_path(world0)
    start = explore(world0, path, profile=profile("none"),
                    params=ExplorationParams(n_nodes=3, views_per_node=12))
    start.meta["world_digest"] = _digest()
    file = tmp_path_factory.mktemp("maps") / "start.snmap"
    save_built(start, file)
    built = explore(world0, path, profile=profile("none"),
                    params=ExplorationParams(n_nodes=4, views_per_node=12))
    built.meta["world_digest"] = _digest()
    return file, built


def _digest() -> str:
    from shared.sim.mapbuild import world_digest

    return world_digest(0)


@pytest.fixture
def system(world0, world0_maps, tmp_path) -> Iterator[TaughtSystem]:
    params = ControllerParams(sensor_timeout_s=20.0, job_timeout_s=60.0)
    with ExitStack() as stack:
        yield TaughtSystem(stack, world0_maps[0], tmp_path / "state", world0, "none", params)


@pytest.mark.slow  # ~45 s; and run before tests/services/viz/test_viz.py in one process it made that
# module's foxglove client miss its estimates channel ("unknown channel"), not yet understood
def test_teach_then_activate_then_navigate_over_rest(system: TaughtSystem, world0,
                                                     world0_maps) -> None:
    http, built = system.http, world0_maps[1]
    path = [list(map(float, p)) for p in corridor_path(world0)]
    assert http.get(f"{API}/maps").json() == {"data": [], "count": 0, "active": None}
    r = http.post(f"{API}/maps/teach", json={"robot_id": ROBOT, "name": "corridor",
                                             "n_nodes": 4, "path": path})
    assert r.status_code == 202, r.text
    job = r.json()
    assert (job["state"], job["nodes_total"], job["name"]) == ("running", 4, "corridor")
    # the robot teaches: no goal for it meanwhile, nor a second job
    assert http.post(f"{API}/goals", json={"robot_id": ROBOT, "target_node": 1}
                     ).status_code == 409
    assert http.post(f"{API}/maps/teach", json={"robot_id": ROBOT, "name": "other",
                                                "path": path}).status_code == 409
    seen: list[dict] = []
    done = system.wait(f"{API}/maps/teach/{job['job_id']}", ("succeeded", "failed",
                                                              "canceled"), seen=seen)
    assert done["state"] == "succeeded", done
    assert done["nodes_done"] == 4
    progress = [b["nodes_done"] for b in seen]
    assert progress == sorted(progress)  # nodes done only go up, with an ETA while running
    assert any(b["eta_s"] is not None and b["state"] == "running" for b in seen)

    # stored atomically under the planner's state dir: no temporary file is left
    files = sorted(p.name for p in (system.state / "maps").iterdir())
    assert files == ["corridor.snmap"]
    taught = load_map(system.state / "maps" / "corridor.snmap")
    assert_same_map_within_noise(taught, built, tol_m=0.05)

    listed = http.get(f"{API}/maps").json()
    assert listed["count"] == 1 and listed["active"] is None
    assert {k: listed["data"][0][k] for k in ("name", "active", "nodes", "edges", "error")} == {
        "name": "corridor", "active": False, "nodes": 4, "edges": len(built.edges),
        "error": None}

    # a file that does not parse is listed with its error, refused, and nothing breaks
    (system.state / "maps" / "broken.snmap").write_bytes(b"not a map")
    broken = next(m for m in http.get(f"{API}/maps").json()["data"] if m["name"] == "broken")
    assert "not a stereonav map" in broken["error"]
    r = http.post(f"{API}/maps/broken/activate")
    assert r.status_code == 400 and "not a stereonav map" in r.json()["detail"]
    assert http.post(f"{API}/maps/nope/activate").status_code == 404

    # not while a goal is queued or active: one back to node 0 of the start map, two hops
    # from the node the teach run left the robot on (a goal to that node itself may end
    # before the activation is asked: the compass-held teach leaves the robot facing the
    # node's heading, no turn to make)
    goal = system.goal(0)
    r = http.post(f"{API}/maps/corridor/activate")
    assert r.status_code == 409 and "goals" in r.json()["detail"]
    back = system.wait(f"{API}/goals/{goal['goal_id']}", ("canceled", "succeeded", "failed"))
    assert back["state"] == "succeeded", json.dumps(back)

    r = http.post(f"{API}/maps/corridor/activate")
    assert r.status_code == 200, r.text
    assert r.json()["active"] is True and r.json()["nodes"] == 4
    assert len(http.get(f"{API}/map").json()["nodes"]) == 4
    assert http.get(f"{API}/maps").json()["active"] == "corridor"
    goal = system.goal(3)  # along the taught map: from its node 0, the start map's 0
    final = system.wait(f"{API}/goals/{goal['goal_id']}", ("succeeded", "failed", "canceled"))
    assert final["state"] == "succeeded", json.dumps(final)
    assert final["path"] == [0, 1, 2, 3]


@pytest.mark.slow  # see above
def test_a_teach_job_is_canceled_and_stores_nothing(system: TaughtSystem, world0) -> None:
    http = system.http
    path = [list(map(float, p)) for p in corridor_path(world0)]
    assert http.post(f"{API}/maps/teach", json={"robot_id": ROBOT, "name": "never"}
                     ).status_code == 422  # a robot is told its path
    job = http.post(f"{API}/maps/teach", json={"robot_id": ROBOT, "name": "never",
                                               "path": path}).json()
    r = http.post(f"{API}/maps/teach/{job['job_id']}/cancel")
    assert r.status_code == 200 and r.json()["state"] == "canceled"
    assert http.post(f"{API}/maps/teach/{job['job_id']}/cancel").status_code == 409
    assert http.get(f"{API}/maps/teach/unknown-job").status_code == 404
    # the robot is free again: a goal runs (on the map the planner started with)
    goal = system.goal(1)
    final = system.wait(f"{API}/goals/{goal['goal_id']}", ("succeeded", "failed", "canceled"))
    assert final["state"] == "succeeded", final
    assert not (system.state / "maps" / "never.snmap").exists()
    assert http.get(f"{API}/maps/teach/{job['job_id']}").json()["state"] == "canceled"


@pytest.mark.slow
@pytest.mark.timeout(5400)  # the teach alone: ~5 min on the loaded 2-core machine
def test_the_default_map_taught_through_the_system_equals_stereonav_map_build(
        world0, map0, tmp_path) -> None:
    """The paper's exploration (72 nodes × 12 models, profile `paper`) through the services,
    against `stereonav map build`'s map of the same world and profile (`map0`, built by
    `shared.sim.mapbuild.build_map`); then navigate on it. Both teach under DESIGN §3's biased
    base with the compass holding the heading (DESIGN §9) and reach the same stops by their
    belief, so the believed poses agree closely; the true ones differ by the two runs' own
    base noise (bounded by the compass: decimetres), and the models with them."""
    start = tmp_path / "default.snmap"
    save_built(map0, start)
    params = ControllerParams(sensor_timeout_s=30.0, job_timeout_s=60.0)
    with ExitStack() as stack:
        s = TaughtSystem(stack, start, tmp_path / "state", world0, "paper", params)
        path = [list(map(float, p)) for p in exploration_path(world0)]
        r = s.http.post(f"{API}/maps/teach", json={"robot_id": ROBOT, "name": "taught",
                                                   "path": path})
        assert r.status_code == 202, r.text
        done = s.wait(f"{API}/maps/teach/{r.json()['job_id']}",
                      ("succeeded", "failed", "canceled"), timeout_s=5400.0)
        assert done["state"] == "succeeded", done
        taught = load_map(s.state / "maps" / "taught.snmap")
        assert len(taught.nodes) == len(map0.nodes) == 72
        believed = [np.hypot(a.pose.x_m - b.pose.x_m, a.pose.y_m - b.pose.y_m)
                    for a, b in zip(taught.nodes, map0.nodes, strict=True)]
        print(f"believed poses apart: max {max(believed):.3f} m")
        assert max(believed) < 0.05
        assert all(n.true_pose is None for n in taught.nodes)  # what the robot knows
        # edges from what the robot saw (its models) against the simulator's line of sight
        # (on the offline maps of worlds 0 and 1: 175 of 181 and 183 of 187, none it refuses)
        edges_a, edges_b = set(taught.edges), set(map0.edges)
        assert len(edges_a ^ edges_b) <= 0.05 * len(edges_b), edges_a ^ edges_b
        na = np.array([m.n_segments for n in taught.nodes for m in n.models], np.float64)
        nb = np.array([m.n_segments for n in map0.nodes for m in n.models], np.float64)
        assert np.median(np.abs(na - nb) / np.maximum(nb, 1.0)) < 0.2
        assert s.http.post(f"{API}/maps/taught/activate").status_code == 200
        # the robot stands on the last node taught and its next mission starts there: the
        # map's frame is the compass-held belief, the base's odometry drifted metres from it
        # (the node nearest its odometry was node 25)
        goal = s.goal(69)
        final = s.wait(f"{API}/goals/{goal['goal_id']}", ("succeeded", "failed", "canceled"))
        assert final["state"] == "succeeded", json.dumps(final)
        assert final["path"][0] == 71 and final["path"][-1] == 69, final["path"]
