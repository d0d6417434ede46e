"""Recognition (paper §3.2): a sampled scene against the scaled model databases of a node.

One module per step, as DESIGN §4 mends them:

====  ==========================================  =====================================
step  what                                        module
====  ==========================================  =====================================
1     scaled model database (Fig. 2), labelling   :mod:`~shared.method.recognition.model_database`
2     out-of-plane orientation search (Eq. 3/4)   :mod:`~shared.method.recognition.out_of_plane`
3     model position: 2D Hough of ellipses        :mod:`~shared.method.recognition.position_hough`
4     model scale: 1D Hough, joint refinement     :mod:`~shared.method.recognition.scale_hough`
1-4   the job (steps 1, 3, 4 on one database)     :mod:`~shared.method.recognition.job`
====  ==========================================  =====================================

beside the model views (:mod:`~shared.method.recognition.projection`: clip, project, rotate out of
plane), the line geometry and the reference point (:mod:`~shared.method.recognition.lines`) and the
job's settings (:mod:`~shared.method.recognition.params`).

Conventions. Lines are ``(N, 4)`` x1, y1, x2, y2 px; d_i is measured along the left normal
``n = (-u_y, u_x)`` of the model line's *stored* direction u (endpoint 1 → 2). ``scale`` is
the size of the scene over the size of the model: > 1 when the robot is nearer than the node.
Everything here is pure: numpy in, frozen dataclasses out; randomness comes in as a Generator
or from ``RecognitionParams.seed``.

The names the services and the navigator use are re-exported here.
"""

from shared.method.recognition.job import (
    PreparedScene,
    RecognitionResult,
    as_unlocated,
    best_scoring,
    prepare_scene,
    run_job,
    run_jobs,
)
from shared.method.recognition.model_database import (
    DatabaseParams,
    PGHParams,
    ScaledModelDatabase,
    build_database,
    build_model_database,
)
from shared.method.recognition.params import RecognitionParams
from shared.method.recognition.projection import clip_to_view, model_view, project_segments

__all__ = [
    "DatabaseParams",
    "PGHParams",
    "PreparedScene",
    "RecognitionParams",
    "RecognitionResult",
    "ScaledModelDatabase",
    "as_unlocated",
    "best_scoring",
    "build_database",
    "build_model_database",
    "clip_to_view",
    "model_view",
    "prepare_scene",
    "project_segments",
    "run_job",
    "run_jobs",
]
