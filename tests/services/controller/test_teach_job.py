"""The running system's teach job takes its path from the request and builds its map from what
the robot did and saw: it never asks the simulated world (issue #23 item 3). Quick: the job's
exploration against a simulated base and head in process, no bus."""

from __future__ import annotations

import threading

import numpy as np
import pytest

import services.controller.teach as teach
import shared.sim.exploration
import shared.sim.mapbuild
import shared.sim.world
from services.common import ServiceError
from services.controller.adapters import BaseReading, BusCounters
from shared.bus.map_schemas import TeachRequest
from shared.bus.schemas import ErrorCode
from shared.method.camera import StereoRig
from shared.method.geometry import Pose2D
from shared.method.teaching import ExplorationParams
from shared.sim.base import BaseParams, HolonomicBase
from shared.sim.perturbation import profile, true_rig
from shared.sim.stereo_head import capture_model
from tests.support.service_harness import mid_corridor_m


class SimBusBase:
    """What the job drives (BusBase's verbs) over a simulated base, in process."""

    def __init__(self, base: HolonomicBase) -> None:
        self.base, self.last = base, None

    def _reading(self) -> BaseReading:
        self.last = BaseReading(self.base.odometry, self.base.compass_rad(), self.base.time_s)
        return self.last

    def command(self, vx_mps: float, vy_mps: float, omega_radps: float) -> None:
        self.base.command(vx_mps, vy_mps, omega_radps)
        self._reading()

    def stop(self) -> BaseReading:
        return self._reading()

    def compass_rad(self) -> float:
        return self.base.compass_rad()


def _teacher() -> teach.Teacher:
    return teach.Teacher(None, world_seed=0, profile="none",  # type: ignore[arg-type]
                         realtime=False, period_s=0.1, timeout_s=1.0, counters=BusCounters(),
                         stop=threading.Event())


def test_a_teach_job_without_a_path_is_refused() -> None:
    with pytest.raises(ServiceError) as e:
        _teacher().start(TeachRequest(robot_id="r", name="m"))
    assert e.value.code == ErrorCode.BAD_REQUEST and "path" in e.value.message


def test_the_teach_job_drives_the_requests_path_and_never_asks_the_world(world0, monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("the teach job asked the simulated world")

    start = mid_corridor_m(world0)
    path = (tuple(start), tuple(start + np.array([2.4, 0.0])))
    base = HolonomicBase(np.random.default_rng(1), BaseParams.for_profile("paper"),
                         Pose2D(float(start[0]) - 0.5, float(start[1]), 0.0))
    none = profile("none")
    rig = true_rig(StereoRig(), none)

    class SimHead:  # the sensor: models at the robot's true pose (the simulator's business)
        def __init__(self, *args, **kwargs) -> None:
            self.rng = np.random.default_rng(2)

        def capture_model(self, pan_rad: float) -> np.ndarray:
            return capture_model(world0, rig, StereoRig(), base.true_pose, pan_rad, none,
                                 self.rng).segments_cam_m

    for module, name in ((shared.sim.world, "generate_world"),
                         (shared.sim.mapbuild, "generate_world"),
                         (shared.sim.mapbuild, "world_digest"),
                         (shared.sim.exploration, "exploration_path"),
                         (shared.sim.exploration, "assemble_map")):
        monkeypatch.setattr(module, name, forbidden)
    monkeypatch.setattr(teach, "BusSensor", SimHead)
    assert not hasattr(teach, "generate_world") and not hasattr(teach, "exploration_path")

    teacher = _teacher()
    req = TeachRequest(robot_id="r", name="m", n_nodes=3, path_m=path)
    params = ExplorationParams(n_nodes=3)
    job = teach.TeachJob("j", "r", "m", 0, params.n_nodes)
    tmap = teacher._explore(job, req, params, SimBusBase(base))  # type: ignore[arg-type]
    assert len(tmap.nodes) == 3 and job.nodes_done == 3
    assert all(n.true_pose is None for n in tmap.nodes)  # the robot's belief only
    # stops 1.2 m apart along the path, believed within centimetres of where asked
    for k, n in enumerate(tmap.nodes):
        assert abs(n.pose.x_m - (start[0] + 1.2 * k)) < 0.05
        assert abs(n.pose.y_m - start[1]) < 0.05
    assert {(0, 1), (1, 2)} <= set(tmap.edges)  # driven
    assert "world_digest" not in tmap.meta and tmap.meta["world_seed"] == 0
