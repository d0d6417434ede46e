"""How far 3D points lie from a set of 3D segments: where the front end's lifted endpoints land
against the world's own segments."""

from __future__ import annotations

import numpy as np


def distance_to_nearest_segment(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(P,) m: each point (P, 3) to the nearest of the segments (N, 2, 3)."""
    a, d = segments[:, 0], segments[:, 1] - segments[:, 0]
    dd = np.maximum((d * d).sum(axis=1), 1e-12)
    out = np.empty(len(points))
    for i, p in enumerate(points):
        t = np.clip(((p - a) * d).sum(axis=1) / dd, 0.0, 1.0)
        out[i] = np.min(np.linalg.norm(a + t[:, None] * d - p, axis=1))
    return out
