"""Faces and occlusion: which opaque faces each segment lies on (DESIGN §3).

A face never hides its own segments, so the renderer needs, for every segment, the faces it
lies on (`World.segment_faces`); faces bound closed solids, so back-face culling is exact.
"""

from __future__ import annotations

import numpy as np

from shared.method.geometry import clip_interval

ON_FACE_M = 0.03  #: a segment this close in front of a face (or 1 cm behind) lies on it [m]


def supporting_faces(segments: np.ndarray, faces: np.ndarray, normals: np.ndarray,
                     chunk: int = 512) -> np.ndarray:
    """(N, K) int32 indices of the faces each segment lies on, padded with -1.

    A segment lies on a face when both endpoints are within [-0.01, ON_FACE_M] m of the face's
    plane (along its outward normal) and a stretch of it (> 1 mm) falls inside the quad
    (1 mm margin): box edges lie on their two faces, posters on their wall, a carton's
    bottom edges on the cupboard it stands on."""
    n_seg = len(segments)
    if n_seg == 0 or len(faces) == 0:
        return np.full((n_seg, 1), -1, np.int32)
    offset = np.einsum("mj,mj->m", normals, faces[:, 0])  # (M,)
    edges = np.roll(faces, -1, axis=1) - faces  # (M, 4, 3)
    inward = np.cross(normals[:, None, :], edges)  # (M, 4, 3), in-plane normals of the edges
    centre = faces.mean(1)
    sign = np.sign(np.einsum("mkj,mkj->mk", inward, centre[:, None] - faces))
    inward = inward * sign[..., None]
    inward /= np.maximum(np.linalg.norm(inward, axis=-1, keepdims=True), 1e-12)
    rows, cols = [], []
    for lo in range(0, n_seg, chunk):
        seg = segments[lo:lo + chunk]
        dist = seg @ normals.T - offset  # (C, 2, M)
        cand = np.all((dist >= -0.01) & (dist <= ON_FACE_M), axis=1)  # (C, M)
        si, fi = np.nonzero(cand)
        if len(si) == 0:
            continue
        p0, d = seg[si, 0], seg[si, 1] - seg[si, 0]  # (P, 3)
        m, v = inward[fi], faces[fi]  # (P, 4, 3)
        alpha = np.einsum("pkj,pkj->pk", m, p0[:, None] - v) + 1e-3  # >= 0 inside
        beta = np.einsum("pkj,pj->pk", m, d)
        t_lo, t_hi = clip_interval(alpha, beta)
        keep = (t_hi - t_lo) * np.linalg.norm(d, axis=1) > 1e-3
        rows.append(si[keep] + lo)
        cols.append(fi[keep])
    r_all = np.concatenate(rows) if rows else np.zeros(0, np.int64)
    c_all = np.concatenate(cols) if cols else np.zeros(0, np.int64)
    counts = np.bincount(r_all, minlength=n_seg)
    out = np.full((n_seg, max(1, int(counts.max(initial=0)))), -1, np.int32)
    order = np.lexsort((c_all, r_all))
    r_all, c_all = r_all[order], c_all[order]
    slot = np.arange(len(r_all)) - np.concatenate([[0], np.cumsum(counts)])[r_all]
    out[r_all, slot] = c_all
    return out
