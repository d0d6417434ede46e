"""Which opaque faces one camera sees, in an order to paint them far to near (DESIGN §10).

The fast renderer of :mod:`shared.sim.stereo_images` draws the faces one after another with
OpenCV's anti-aliased polygon fill instead of resolving every pixel's depth, so each face
must be drawn after every face it hides. A depth sort of the faces' centres is not enough: a
long side wall's centre can lie nearer than a cabinet standing in front of its far end.
The order here is exact for faces that do not cross each other (the world's faces bound
disjoint closed solids), by Newell's plane tests on every pair whose outlines overlap in the
image (image boxes first, then the separating-axis test: constraints on pairs that do not
overlap are not needed, and they can make cycles):

- face B lies wholly behind face A's plane (on the side away from the camera), or
- face A lies wholly on the camera's side of face B's plane

and A may then be painted over B. The camera-facing faces of one convex solid pass both tests
both ways: they never overlap in the image, so either order is right. A pair that neither test
orders (faces that straddle each other's planes) is ordered by the depth of the two planes
along the ray through the middle of the overlap of their image boxes. The order is a
topological sort of these constraints, farthest face first among those free to go; a cycle
(which plane tests on crossing faces could make) is broken by taking the farthest face left.

Lines that lie on no face (some wall items) take part as items without a plane of their own:
only the faces' plane tests order them.

Culling is :func:`shared.sim.render.depth_buffer`'s: back faces, faces beyond the near/far
planes or wholly beside the frustum; faces crossing the near plane are clipped to it.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from shared.method.camera import CameraPose, StereoRig
from shared.sim.render import _clip_near, _clip_z

#: a vertex this close to a plane counts as lying on it [m]
PLANE_EPS_M = 1e-4


@dataclass(frozen=True, eq=False)
class PaintedFaces:
    """The faces (and free lines) one camera sees, far to near.

    index: (F,) in painting order, each item's index into the faces, or into the lines where
      `is_line`.
    is_line: (F,) bool.
    polygons_px: (F, 5, 2) each face's near-clipped outline (a line's two near-clipped
      endpoints), image px, padded by repeating the last vertex (a quad clipped by one plane
      has at most 5).
    """

    index: np.ndarray
    is_line: np.ndarray
    polygons_px: np.ndarray

    def __len__(self) -> int:
        return len(self.index)


def _visible_faces(faces: np.ndarray, normals: np.ndarray, rig: StereoRig, cam: CameraPose
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Culled faces: world indices (F,), near-clipped camera-frame outlines (F, 5, 3), their
    normals (F, 3) and plane offsets n . p (F,) in the camera frame."""
    fx, fy, cx, cy = rig.fx_px, rig.fy_px, rig.cx_px, rig.cy_px
    fc = cam.to_camera(faces)  # (M, 4, 3)
    nc = normals @ cam.R_wc.T
    offset = np.einsum("ij,ij->i", nc, fc[:, 0])  # < 0 when the face looks at the camera
    z, xr, yr = fc[..., 2], fc[..., 0], fc[..., 1]
    keep = (offset < -1e-9) & (z.max(1) >= rig.near_m) & (z.min(1) <= rig.far_m)
    keep &= ~np.all(xr * fx < -cx * z, axis=1) & ~np.all(xr * fx > (rig.width_px - cx) * z, axis=1)
    keep &= ~np.all(yr * fy < -cy * z, axis=1) & ~np.all(yr * fy > (rig.height_px - cy) * z, axis=1)
    idx = np.flatnonzero(keep)
    polys = np.concatenate([fc[idx], fc[idx, 3:]], axis=1)  # (F, 5, 3), last vertex repeated
    for k in np.flatnonzero(polys[..., 2].min(1) < rig.near_m):
        clipped = _clip_near(fc[idx[k]], rig.near_m)
        if len(clipped) < 3:
            keep[idx[k]] = False
            continue
        polys[k] = np.concatenate([clipped, np.repeat(clipped[-1:], 5 - len(clipped), axis=0)])
    alive = keep[idx]
    return idx[alive], polys[alive], nc[idx[alive]], offset[idx[alive]]


def _project(points: np.ndarray, rig: StereoRig) -> np.ndarray:
    return np.stack([rig.fx_px * points[..., 0] / points[..., 2] + rig.cx_px,
                     rig.fy_px * points[..., 1] / points[..., 2] + rig.cy_px], axis=-1)


def _visible_lines(lines: np.ndarray, rig: StereoRig, cam: CameraPose
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Lines (L, 2, 3) world m clipped to the near and far planes: indices (V,) of those left
    and their camera-frame endpoints (V, 5, 3), padded by repeating the second."""
    seg = cam.to_camera(lines.reshape(-1, 2, 3))
    t0, t1 = _clip_z(seg[:, 0], seg[:, 1], rig.near_m, rig.far_m)
    ok = np.flatnonzero(t1 > t0)
    d = seg[ok, 1] - seg[ok, 0]
    a, b = seg[ok, 0] + t0[ok, None] * d, seg[ok, 0] + t1[ok, None] * d
    return ok, np.stack([a, b, b, b, b], axis=1)


def painter_order(faces: np.ndarray, normals: np.ndarray, rig: StereoRig, cam: CameraPose,
                  lines: np.ndarray | None = None) -> PaintedFaces:
    """The faces (M, 4, 3) world m with outward normals (M, 3) that camera `cam` of `rig` sees,
    in an order to paint them (see the module docstring). `lines` (L, 2, 3) world m that lie
    on no face are ordered with them: a line has no plane of its own, so only the faces'
    plane tests order it."""
    idx, polys, n, off = _visible_faces(faces, normals, rig, cam)
    is_line = np.zeros(len(idx), bool)
    if lines is not None and len(lines):
        lidx, lpolys = _visible_lines(lines, rig, cam)
        idx = np.concatenate([idx, lidx])
        polys = np.concatenate([polys, lpolys])
        n = np.concatenate([n, np.zeros((len(lidx), 3))])
        off = np.concatenate([off, np.zeros(len(lidx))])
        is_line = np.concatenate([is_line, np.ones(len(lidx), bool)])
    f = len(idx)
    if f == 0:
        return PaintedFaces(np.zeros(0, np.int64), np.zeros(0, bool), np.zeros((0, 5, 2)))
    has_plane = ~is_line
    px = _project(polys, rig)  # (F, 5, 2)
    # step 1: pairs whose image boxes overlap (within the image)
    lo = np.maximum(px.min(1), 0.0)
    hi = np.minimum(px.max(1), [rig.width_px, rig.height_px])
    overlap = ((lo[:, None, 0] < hi[None, :, 0]) & (lo[None, :, 0] < hi[:, None, 0])
               & (lo[:, None, 1] < hi[None, :, 1]) & (lo[None, :, 1] < hi[:, None, 1]))
    ia, ib = np.nonzero(overlap)
    ia, ib = ia[ia < ib], ib[ia < ib]
    # boxes overlap where the outlines need not: a pair that does not overlap needs no order,
    # and ordering it anyway can make cycles
    touch = _outlines_overlap(px[ia], px[ib])
    ia, ib = ia[touch], ib[touch]
    # step 2: Newell's plane tests; dist[k, j] = signed distance of pair k's face-b vertex j
    # to face a's plane, positive on the camera's side (the camera is at the origin)
    d_ab = np.einsum("kj,kvj->kv", n[ia], polys[ib]) - off[ia, None]  # b's vertices, a's plane
    d_ba = np.einsum("kj,kvj->kv", n[ib], polys[ia]) - off[ib, None]  # a's vertices, b's plane
    pa, pb = has_plane[ia], has_plane[ib]
    a_over_b = ((pa & np.all(d_ab <= PLANE_EPS_M, axis=1))
                | (pb & np.all(d_ba >= -PLANE_EPS_M, axis=1)))
    b_over_a = ((pb & np.all(d_ba <= PLANE_EPS_M, axis=1))
                | (pa & np.all(d_ab >= -PLANE_EPS_M, axis=1)))
    # step 3: the pairs neither test orders: the nearer plane along the ray through the
    # middle of the boxes' overlap is painted over the farther (two lines: either order)
    open_ = np.flatnonzero(~a_over_b & ~b_over_a & (pa | pb))
    if len(open_):
        mid = 0.5 * (np.maximum(lo[ia[open_]], lo[ib[open_]])
                     + np.minimum(hi[ia[open_]], hi[ib[open_]]))
        ray = np.column_stack([(mid[:, 0] - rig.cx_px) / rig.fx_px,
                               (mid[:, 1] - rig.cy_px) / rig.fy_px, np.ones(len(mid))])
        # the ray's z is 1, so its parameter at a plane is that point's depth; a line's own
        # depth is its middle's
        mid_z = 0.5 * (polys[:, 0, 2] + polys[:, 1, 2])
        with np.errstate(divide="ignore", invalid="ignore"):
            t_a = np.where(pa[open_], off[ia[open_]] / np.einsum("kj,kj->k", n[ia[open_]], ray),
                           mid_z[ia[open_]])
            t_b = np.where(pb[open_], off[ib[open_]] / np.einsum("kj,kj->k", n[ib[open_]], ray),
                           mid_z[ib[open_]])
        nearer_a = np.nan_to_num(t_a, nan=np.inf) < np.nan_to_num(t_b, nan=np.inf)
        a_over_b[open_], b_over_a[open_] = nearer_a, ~nearer_a
    # step 4: before[k] is painted before after[k] wherever only one order is right
    only_a = a_over_b & ~b_over_a
    only_b = b_over_a & ~a_over_b
    before = np.concatenate([ib[only_a], ia[only_b]])
    after = np.concatenate([ia[only_a], ib[only_b]])
    order = _topological_far_first(f, before, after, polys[..., 2].max(1))
    return PaintedFaces(idx[order], is_line[order], px[order])


def _outlines_overlap(pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
    """(P,) bool: whether the convex outlines (P, 5, 2) px of each pair overlap (by more than
    a hundredth of a pixel), by the separating axis test on every edge of both. A line's
    outline is its two endpoints: its own direction's normal is its one axis."""
    overlap = np.ones(len(pa), bool)
    for poly in (pa, pb):
        edges = np.roll(poly, -1, axis=1) - poly  # (P, 5, 2); repeated vertices give zeros
        axes = np.stack([-edges[..., 1], edges[..., 0]], axis=-1)
        axes /= np.maximum(np.linalg.norm(axes, axis=-1, keepdims=True), 1e-12)
        proj_a = axes @ pa.transpose(0, 2, 1)  # (P, 5 axes, 5 vertices)
        proj_b = axes @ pb.transpose(0, 2, 1)
        apart = ((proj_a.max(-1) < proj_b.min(-1) + 0.01)
                 | (proj_b.max(-1) < proj_a.min(-1) + 0.01))
        used = np.linalg.norm(edges, axis=-1) > 1e-9
        overlap &= ~np.any(apart & used, axis=1)
    return overlap


def _topological_far_first(count: int, before: np.ndarray, after: np.ndarray,
                           depth: np.ndarray) -> np.ndarray:
    """A topological order of `count` items under edges before[k] -> after[k]; among the
    items free to go the farthest (largest `depth`) first; a cycle is broken by the farthest
    item left."""
    indegree = np.bincount(after, minlength=count)
    by_item = np.argsort(before, kind="stable")
    starts = np.searchsorted(before[by_item], np.arange(count + 1))
    successors = after[by_item]
    ready = [(-float(depth[i]), int(i)) for i in np.flatnonzero(indegree == 0)]
    heapq.heapify(ready)
    left = [(-float(depth[i]), int(i)) for i in range(count)]
    heapq.heapify(left)
    done = np.zeros(count, bool)
    out: list[int] = []
    deg = indegree.tolist()
    while len(out) < count:
        if ready:
            _, i = heapq.heappop(ready)
            if done[i]:
                continue
        else:  # a cycle: the farthest item not yet painted goes next
            while done[left[0][1]]:
                heapq.heappop(left)
            _, i = heapq.heappop(left)
        done[i] = True
        out.append(i)
        for j in successors[starts[i]:starts[i + 1]].tolist():
            deg[j] -= 1
            if deg[j] == 0 and not done[j]:
                heapq.heappush(ready, (-float(depth[j]), j))
    return np.array(out, np.int64)
