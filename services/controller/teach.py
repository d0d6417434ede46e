"""Teaching a map through the running system (issue #10; paper §3.1's exploration phase).

A teach job drives one robot along the predefined path over the bus (its base), stops at the
nodes spaced along it, and has the sensor triangulate the 12 stereo models at each; the map
is assembled from what the robot did and saw, and uploaded to the planner in chunks, which
stores it under the job's name. The path is the request's (a robot is told where to go; the
job never asks the simulated world). The node poses the map keeps are the robot's belief at
each stop (its heading held by the compass); edges join consecutive stops (it drove between
them) and close nodes that its own stereo models show a clear line between
(`shared.method.teaching.seen_clear`). The map holds no true pose (DESIGN §9): a map taught
this way has no truth sidecar, so missions on it report no residuals.

One job per robot, and none while the robot has goals (nor goals while it teaches). Jobs are
kept in the goal store at every change (issue #26): a restarted controller shows them; one
that was running when the controller stopped cannot go on (its thread and the robot's stops
are gone) and shows ``failed``, saying so. Cancel stops the robot at its next command.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
import zenoh

from services.common import ServiceError, request
from services.common.goals.records import RobotAnchor
from services.common.goals.store import GoalStore
from services.controller.adapters import (
    BadReply,
    BusBase,
    BusCounters,
    BusSensor,
    ServiceMissing,
)
from shared.bus import keys
from shared.bus.map_schemas import (
    MAP_CHUNK_BYTES,
    MapChunk,
    MapChunkReply,
    TeachRequest,
    TeachStatus,
)
from shared.bus.schemas import ErrorCode
from shared.method.camera import pan_angles_rad
from shared.method.compass_dead_reckoning import CompassDeadReckoning
from shared.method.geometry import Pose2D
from shared.method.ports import BaseLimits
from shared.method.teaching import (
    ExplorationParams,
    drive_to,
    map_edges,
    resample_polyline,
    seen_clear,
)
from shared.method.topomap import (
    Node,
    StereoModel,
    TopologicalMap,
    map_fingerprint,
    map_to_bytes,
)

log = logging.getLogger(__name__)

#: finished jobs kept for GET
KEEP_JOBS = 32


class TeachCanceled(Exception):
    pass


@dataclass
class TeachJob:
    job_id: str
    robot_id: str
    name: str
    world_seed: int
    nodes_total: int
    state: str = "running"
    nodes_done: int = 0
    eta_s: float | None = None
    error: str | None = None
    created_at: float = field(default_factory=time.time)
    updated_at: float = field(default_factory=time.time)
    cancel: threading.Event = field(default_factory=threading.Event)

    def to_dict(self) -> dict:
        """The job as the store keeps it (`services.common.goals.robot_states`)."""
        return {"job_id": self.job_id, "robot_id": self.robot_id, "name": self.name,
                "world_seed": self.world_seed, "nodes_total": self.nodes_total,
                "state": self.state, "nodes_done": self.nodes_done, "eta_s": self.eta_s,
                "error": self.error, "created_at": self.created_at,
                "updated_at": self.updated_at}

    @staticmethod
    def from_dict(d: dict) -> TeachJob:
        return TeachJob(d["job_id"], d["robot_id"], d["name"], d["world_seed"],
                        d["nodes_total"], state=d["state"], nodes_done=d["nodes_done"],
                        eta_s=d.get("eta_s"), error=d.get("error"),
                        created_at=float(d.get("created_at") or 0.0),
                        updated_at=float(d.get("updated_at") or 0.0))

    def status(self) -> TeachStatus:
        return TeachStatus(job_id=self.job_id, robot_id=self.robot_id, name=self.name,
                           world_seed=self.world_seed, state=self.state,
                           nodes_done=self.nodes_done, nodes_total=self.nodes_total,
                           eta_s=self.eta_s, created_at_s=self.created_at,
                           updated_at_s=self.updated_at, error=self.error)


class _BusExplorer:
    """The robot's base as `shared.method.teaching.drive_to` drives it: params, odometry,
    command and compass, over the bus; a canceled job stops at the next command."""

    def __init__(self, base: BusBase, params: BaseLimits, cancel: threading.Event) -> None:
        self._base, self.params, self._cancel = base, params, cancel

    @property
    def odometry(self) -> Pose2D:
        return (self._base.last or self._base.stop()).odometry

    def command(self, vx_mps: float, vy_mps: float, omega_radps: float) -> None:
        if self._cancel.is_set():
            raise TeachCanceled
        self._base.command(vx_mps, vy_mps, omega_radps)

    def compass_rad(self) -> float:
        return self._base.compass_rad()


class Teacher:
    """The controller's teach jobs. ``busy(robot_id)``: whether the robot has goals.

    ``on_taught(robot_id, anchor)``: a job stored its map with the robot standing on the last
    node taught. The map's frame is the teach run's compass-held belief, not the base's
    odometry (which integrated the drift): the robot's next mission on that map starts from
    this anchor rather than from the node nearest its odometry."""

    def __init__(self, session: zenoh.Session, *, world_seed: int, profile: str,
                 realtime: bool, period_s: float, timeout_s: float, counters: BusCounters,
                 stop: threading.Event,
                 on_taught: Callable[[str, RobotAnchor], None] | None = None,
                 store: GoalStore | None = None) -> None:
        self.session, self.world_seed, self.profile = session, world_seed, profile
        self.realtime, self.period_s, self.timeout_s = realtime, period_s, timeout_s
        self.counters, self.stop = counters, stop
        self.on_taught = on_taught
        self._store = store
        self._lock = threading.Lock()
        self._jobs: dict[str, TeachJob] = {}
        self._threads: list[threading.Thread] = []
        for body in store.teach_jobs() if store is not None else ():
            job = TeachJob.from_dict(body)
            if job.state == "running":  # its thread died with the controller
                job.state, job.eta_s, job.updated_at = "failed", None, time.time()
                job.error = (f"the controller stopped during the job, at node {job.nodes_done} "
                             f"of {job.nodes_total}: teach the map again")
                self._keep(job)
                log.warning("teach job %s: %s", job.job_id, job.error)
            self._jobs[job.job_id] = job

    def running(self, robot_id: str | None = None) -> TeachJob | None:
        with self._lock:
            return next((j for j in self._jobs.values() if j.state == "running"
                         and robot_id in (None, j.robot_id)), None)

    def start(self, req: TeachRequest) -> TeachStatus:
        """Raises ServiceError conflict when the robot is teaching already, bad_request
        without a path."""
        if not req.path_m:
            raise ServiceError(ErrorCode.BAD_REQUEST, "a teach job needs its path: path_m, "
                               "two or more (x, y) points [m] for the robot to drive")
        world_seed = self.world_seed if req.world_seed is None else req.world_seed
        params = ExplorationParams(n_nodes=req.n_nodes or ExplorationParams.n_nodes)
        with self._lock:
            busy = next((j for j in self._jobs.values()
                         if j.state == "running" and j.robot_id == req.robot_id), None)
            if busy is not None:
                raise ServiceError(ErrorCode.CONFLICT, f"robot {req.robot_id!r} is teaching "
                                   f"map {busy.name!r} (job {busy.job_id})")
            job = TeachJob(uuid.uuid4().hex[:16], req.robot_id, req.name, world_seed,
                           params.n_nodes)
            self._jobs[job.job_id] = job
            self._keep(job)
            for old in [j for j in self._jobs.values() if j.state != "running"][:-KEEP_JOBS]:
                del self._jobs[old.job_id]
                if self._store is not None:
                    self._store.drop_teach_job(old.job_id)
        t = threading.Thread(target=self._run, args=(job, req, params),
                             name=f"teach-{req.robot_id}", daemon=True)
        self._threads.append(t)
        t.start()
        log.info("teach job %s: robot %s teaches map %s (%d nodes, world %d)", job.job_id,
                 job.robot_id, job.name, job.nodes_total, world_seed)
        return job.status()

    def get(self, job_id: str) -> TeachStatus:
        return self._job(job_id).status()

    def cancel(self, job_id: str) -> TeachStatus:
        job = self._job(job_id)
        if job.state != "running":
            raise ServiceError(ErrorCode.CONFLICT, f"teach job {job_id} is {job.state}")
        job.cancel.set()
        self._finish(job, "canceled")
        return job.status()

    def _job(self, job_id: str) -> TeachJob:
        with self._lock:
            job = self._jobs.get(job_id)
        if job is None:
            raise ServiceError(ErrorCode.NOT_FOUND, f"unknown teach job {job_id!r}")
        return job

    def close(self, join_timeout_s: float = 10.0) -> None:
        with self._lock:
            jobs = list(self._jobs.values())
        for job in jobs:
            job.cancel.set()
        for t in self._threads:
            t.join(join_timeout_s)

    def _finish(self, job: TeachJob, state: str, error: str | None = None) -> None:
        with self._lock:
            if job.state != "running":
                return
            job.state, job.error, job.updated_at = state, error, time.time()
            if state != "succeeded":
                job.eta_s = None
            self._keep(job)

    def _keep(self, job: TeachJob) -> None:
        """On disk as it is now (the lock held)."""
        if self._store is not None:
            self._store.set_teach_job(job.to_dict())

    # the job ---------------------------------------------------------------------------------

    def _run(self, job: TeachJob, req: TeachRequest, params: ExplorationParams) -> None:
        base = BusBase(self.session, job.robot_id, realtime=self.realtime,
                       period_s=self.period_s, timeout_s=self.timeout_s,
                       counters=self.counters, stop=self.stop)
        try:
            tmap = self._explore(job, req, params, base)
            self._upload(job, tmap)
            if self.on_taught is not None:
                reading = base.stop()
                self.on_taught(job.robot_id, RobotAnchor(
                    len(tmap.nodes) - 1, None, reading.odometry, reading.compass_rad,
                    map_fingerprint(tmap)))
            self._finish(job, "succeeded")
            log.info("teach job %s: map %s stored (%d nodes, %d edges)", job.job_id, job.name,
                     len(tmap.nodes), len(tmap.edges))
        except TeachCanceled:
            self._finish(job, "canceled")
            log.info("teach job %s canceled at node %d", job.job_id, job.nodes_done)
        except (ServiceMissing, BadReply, ServiceError) as e:
            self._finish(job, "failed", str(e)[:2000])
            log.warning("teach job %s failed: %s", job.job_id, e)
        except Exception as e:  # the controller must outlive any one job
            log.exception("teach job %s failed", job.job_id)
            self._finish(job, "failed", f"internal error: {e}"[:2000])
        finally:
            try:
                base.stop()
            except (ServiceMissing, BadReply) as e:
                log.warning("teach job %s: could not stop robot %s: %s", job.job_id,
                            job.robot_id, e)

    def _explore(self, job: TeachJob, req: TeachRequest, params: ExplorationParams,
                 base: BusBase) -> TopologicalMap:
        """Paper §3.1 over the bus: drive the request's path by the compass-held belief, 12
        models at every stop."""
        path = np.array(req.path_m, np.float64)
        stops = resample_polyline(path, params.n_nodes)
        explorer = _BusExplorer(base, BaseLimits(control_period_s=self.period_s), job.cancel)
        # the heading held by the compass (DESIGN §9), as the offline build teaches
        belief = CompassDeadReckoning(explorer, explorer.odometry)
        head = BusSensor(self.session, job.robot_id, timeout_s=self.timeout_s)
        pans = pan_angles_rad(params.views_per_node)
        believed, models = [], []
        t0 = time.monotonic()
        for k, stop in enumerate(stops):
            here = belief.odometry
            # the first stop: reached from wherever the robot stands, then facing the path
            heading = math.atan2(*(stop - np.array([here.x_m, here.y_m]))[::-1])
            drive_to(belief, stop, heading, params.arrive_tol_m)
            if k == 0:
                drive_to(belief, stop, math.atan2(*(stops[1] - stops[0])[::-1]),
                         params.arrive_tol_m)
            believed.append(belief.settle())
            models.append(tuple(self._model(job, head, float(p)) for p in pans))
            done = k + 1
            with self._lock:
                job.nodes_done, job.updated_at = done, time.time()
                job.eta_s = (time.monotonic() - t0) / done * (len(stops) - done)
                self._keep(job)
        nodes = tuple(Node(k, believed[k], None, models[k]) for k in range(len(believed)))
        edges = map_edges(nodes, params.edge_radius_m, seen_clear)
        meta = {"world_seed": job.world_seed, "profile": self.profile,
                "taught_by": job.robot_id, "teach": asdict(params)}
        return TopologicalMap(nodes, edges, meta)

    def _model(self, job: TeachJob, head: BusSensor, pan_rad: float) -> StereoModel:
        if job.cancel.is_set():
            raise TeachCanceled
        return StereoModel(head.capture_model(pan_rad), pan_rad)

    def _upload(self, job: TeachJob, tmap: TopologicalMap) -> None:
        raw = np.frombuffer(map_to_bytes(tmap), np.uint8)
        chunks = [raw[i:i + MAP_CHUNK_BYTES] for i in range(0, len(raw), MAP_CHUNK_BYTES)]
        reply = None
        for index, data in enumerate(chunks):
            if job.cancel.is_set():
                raise TeachCanceled
            reply = request(self.session, keys.PLANNER_MAP_STORE,
                            MapChunk(upload_id=job.job_id, name=job.name, index=index,
                                     total=len(chunks), data=data),
                            MapChunkReply, timeout_s=max(self.timeout_s, 30.0))
        if reply is None or reply.stored is None:
            raise BadReply(f"the planner did not store map {job.name!r}")
