"""The recognition worker: one job = one scene against the scaled model databases of one model
at one or more view angles (the scene travels and its PGHs are built once for all of them).

A job's ``params`` override fields of ``shared.method.recognition.RecognitionParams`` by name (an int
field takes an integral value); an unknown name fails the job. The database of (node, view,
angle) is built exactly as the in-process ``LocalNavigator`` builds it (nominal rig, default
``DatabaseParams``, the builder's fixed seed), with the angle rounded to a millidegree, so a
worker's answer equals ``run_job`` called in process on the same model.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Mapping
from typing import Any

import numpy as np
import zenoh

from services.common import ServiceError, ServiceSettings, declare_service_token, request
from services.common.telemetry import RECOGNITION_JOB_BOUNDS_S, DurationHistogram, MetricsPublisher
from shared.bus import keys
from shared.bus.pool import WorkerStats, serve_worker
from shared.bus.retry import Retry
from shared.bus.schemas import ErrorCode, RecognitionJob, StereoModel
from shared.bus.session import open_session
from shared.method.camera import StereoRig
from shared.method.local_navigation import DatabaseCache
from shared.method.recognition import (
    DatabaseParams,
    RecognitionParams,
    ScaledModelDatabase,
    build_model_database,
    run_jobs,
)

log = logging.getLogger(__name__)

MODEL_TIMEOUT_S = 5.0  #: one request of the planner's model [s]
#: while the planner is missing (restarting), a model is asked again for this long: within the
#: controller's job timeout (60 s), so a planner restart delays a job instead of failing it [s]
MODEL_RETRY_WINDOW_S = 30.0
_MISSING = frozenset({ErrorCode.TIMEOUT, ErrorCode.UNAVAILABLE})
_PARAM_TYPES = {f.name: type(getattr(RecognitionParams(), f.name))
                for f in dataclasses.fields(RecognitionParams)}


def recognition_params(overrides: Mapping[str, float]) -> RecognitionParams:
    """RecognitionParams with ``overrides`` applied; ValueError for an unknown or bad one."""
    values: dict[str, Any] = {}
    for name, value in overrides.items():
        kind = _PARAM_TYPES.get(name)
        if kind is None:
            raise ValueError(f"unknown recognition parameter {name!r}; known: {sorted(_PARAM_TYPES)}")
        if kind is int:
            if not float(value).is_integer():
                raise ValueError(f"recognition parameter {name} takes an integer, got {value}")
            values[name] = int(value)
        else:
            values[name] = float(value)
    return dataclasses.replace(RecognitionParams(), **values)


def angle_deg_of(angle_rad: float) -> float:
    """The job's angle in degrees, rounded to a millidegree (the database cache's key)."""
    return round(math.degrees(angle_rad) * 1000.0) / 1000.0


class RecognitionHandler:
    """The worker's job handler: models from the planner, databases per angle, ``run_job``."""

    def __init__(
        self,
        session: zenoh.Session,
        *,
        rig: StereoRig | None = None,
        database_params: DatabaseParams | None = None,
        max_models: int = 32,
        max_databases: int = 64,
        stop: threading.Event | None = None,
    ) -> None:
        self._session = session
        self._stop = stop  #: ends a model fetch's retries at once (the worker is stopping)
        self.rig = rig or StereoRig()
        self.database_params = database_params or DatabaseParams()
        #: segments by (map id, node, view), least recently used first
        self._models: OrderedDict[tuple[str, int, int], np.ndarray] = OrderedDict()
        self._max_models = max_models
        self.databases = DatabaseCache(max_databases)
        self.models_fetched = 0
        #: wall time of each job, its database's first build and model fetch included
        self.job_times = DurationHistogram("recognition_job", RECOGNITION_JOB_BOUNDS_S)
        self.retry_window_s = MODEL_RETRY_WINDOW_S

    def model(self, node_id: int, view: int, map_id: str = "") -> np.ndarray:
        """The (N, 2, 3) float32 segments of model (node, view) of map ``map_id``, from the
        planner (cached per map)."""
        key = (map_id, node_id, view)
        seg = self._models.get(key)
        if seg is not None:
            self._models.move_to_end(key)
            return seg
        msg = self._fetch(node_id, view)
        self.models_fetched += 1
        seg = msg.segments_cam_m
        self._models[key] = seg
        while len(self._models) > self._max_models:
            self._models.popitem(last=False)
        return seg

    def _fetch(self, node_id: int, view: int) -> StereoModel:
        retry = Retry(self._stop, window_s=self.retry_window_s)
        while True:
            try:
                return request(self._session, keys.planner_model(node_id, view), None,
                               StereoModel, timeout_s=MODEL_TIMEOUT_S)
            except ServiceError as e:
                if e.code not in _MISSING:
                    raise
                log.warning("model %d/%d: the planner did not answer (%s); retrying", node_id,
                            view, e.message)
                if not retry.wait():
                    raise

    def database(self, node_id: int, view: int, angle_deg: float,
                 map_id: str = "") -> ScaledModelDatabase:
        return self.databases.get(
            (map_id, node_id, view), angle_deg,
            lambda: build_model_database(self.model(node_id, view, map_id), angle_deg,
                                         self.database_params, rig=self.rig),
        )

    def results(self, job: RecognitionJob) -> list[dict[str, Any]]:
        """The results at every angle of the job: the scene's PGHs built once for all of
        them, position and scale for the best-scoring one only (or none) when the job asks."""
        t0 = time.perf_counter()
        try:
            params = recognition_params(job.params)
            angles = (job.angle_rad, *job.more_angles_rad)
            dbs = [self.database(job.node_id, job.view, angle_deg_of(a), job.map_id)
                   for a in angles]
            scene = np.asarray(job.scene_lines_px, dtype=np.float64)
            scale_range = (job.scale_range[0], job.scale_range[1]) if job.scale_range else None
            return [r.as_dict() for r in run_jobs(scene, dbs, params, scale_range=scale_range,
                                                  locate_all=not job.locate_best_only,
                                                  scores_only=job.scores_only)]
        finally:
            self.job_times.observe(time.perf_counter() - t0)

    def __call__(self, job: RecognitionJob) -> dict[str, Any]:
        return self.results(job)[0]


def run(settings: ServiceSettings, stop_event: threading.Event) -> None:
    """Serve recognition jobs as worker ``settings.instance`` until ``stop_event`` is set."""
    with open_session(settings.bus) as session:
        handler = RecognitionHandler(session, stop=stop_event)
        stats = WorkerStats()
        metrics = MetricsPublisher(
            session, "recognition", settings.instance, histograms=[handler.job_times],
            counts=[lambda: (stats.served + stats.rejected + stats.failed, stats.rejected)],
        ).start()
        token = declare_service_token(session, "recognition", settings.instance)
        try:
            serve_worker(session, settings.instance, handler.results, stop_event, stats=stats)
        finally:
            token.undeclare()
            metrics.close()
        log.info("worker %s: %s, %d models fetched", settings.instance, stats,
                 handler.models_fetched)
