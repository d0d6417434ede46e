"""A stateless recognition worker (DESIGN §5): any number of replicas, one job at a time.

Serves ``recognition_job(instance)`` through ``shared.bus.pool.serve_worker`` (with its
``recognition_alive`` token): a RecognitionJob (scene lines, node, view, out-of-plane angle,
params) -> RecognitionReply whose ``result`` is ``RecognitionResult.as_dict()``. Models come
from the planner (LRU-cached) and their scaled model databases are built per (node, view,
angle) (LRU-cached). Run with ``python -m services.recognition``.
"""

from services.recognition.service import RecognitionHandler, recognition_params, run

__all__ = ["RecognitionHandler", "recognition_params", "run"]
