"""What the noise-free camera sees of the wire-frame world (DESIGN §3).

Each world segment is taken to the camera frame, clipped to the near and far planes,
projected, clipped to the image rectangle and tested against the opaque faces: a segment
behind a wall is not seen, a partly hidden one is split into its visible pieces, and pieces
shorter than `rig.min_length_px` are dropped.

Occlusion runs through a depth buffer at `buffer_scale` of the image resolution:
- every face that survives back-face and frustum culling (near-clipped where it crosses the
  near plane) is filled in with its exact per-pixel 1/z, which is affine in image
  coordinates for a plane (1/z = (n . ray) / (n . p0)), and its index;
- each projected segment is sampled every `step_px`; 1/z interpolates linearly along it in
  image space. A sample is hidden when the nearest face at its pixel lies in front of it by
  more than `rel_tol * z + abs_tol_m` plus that face's own depth change over the half pixel
  between pixel centre and sample, unless the segment lies on that face
  (`World.segment_faces`: box edges, posters on walls never hide behind their own face);
- runs of visible samples become the visible pieces. Where a run ends next to a sample
  hidden by a face, the piece ends exactly where the segment enters that face's outline
  (Cyrus-Beck against the projected polygon); elsewhere half-way between the samples.

Faces are one-sided (back faces are culled): every face must bound a closed solid.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from shared.method.camera import CameraPose, StereoRig
from shared.method.geometry import clip_interval
from shared.sim.world import World


@dataclass(frozen=True, eq=False)
class View:
    """The visible pieces of world segments in one (left) camera.

    lines_px: (K, 4) x1, y1, x2, y2 (px, image origin top-left).
    source_index: (K,) index of the world segment each piece comes from.
    endpoints_cam: (K, 2, 3) camera-frame 3D points of each piece's endpoints (m).
    cam: the camera pose the view was rendered from.
    """

    lines_px: np.ndarray
    source_index: np.ndarray
    endpoints_cam: np.ndarray
    cam: CameraPose

    def __len__(self) -> int:
        return len(self.lines_px)


@dataclass(frozen=True)
class RenderParams:
    """Occlusion settings (see the module docstring)."""

    buffer_scale: float = 1.0  #: depth-buffer resolution relative to the image
    step_px: float = 2.0  #: sample spacing along a projected segment [px]
    rel_tol: float = 0.002  #: depth tolerance, relative part
    abs_tol_m: float = 0.005  #: depth tolerance, absolute part [m]
    #: how far a sample may lie from its pixel's centre (half the diagonal) [buffer px]
    pixel_slack_px: float = 0.71


DEFAULT_PARAMS = RenderParams()


def _clip_z(p0: np.ndarray, p1: np.ndarray, near: float, far: float) -> tuple[np.ndarray, np.ndarray]:
    """Parameter interval [lo, hi] of each 3D segment p0 + t (p1 - p0) with near <= z <= far."""
    z0, dz = p0[:, 2], p1[:, 2] - p0[:, 2]
    # z - near >= 0 and far - z >= 0, along the segment
    return clip_interval(np.stack([z0 - near, far - z0], axis=1), np.stack([dz, -dz], axis=1))


def _clip_rect(q0: np.ndarray, q1: np.ndarray, w: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Parameter interval [lo, hi] of each 2D segment q0 + s (q1 - q0) inside [0, w] x [0, h]."""
    d = q1 - q0
    # x >= 0, w - x >= 0, y >= 0, h - y >= 0, along the segment
    g0 = np.stack([q0[:, 0], w - q0[:, 0], q0[:, 1], h - q0[:, 1]], axis=1)
    return clip_interval(g0, np.stack([d[:, 0], -d[:, 0], d[:, 1], -d[:, 1]], axis=1))


def _clip_near(poly: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a (k, 3) camera-frame polygon to z >= near."""
    out = []
    k = len(poly)
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


@dataclass(frozen=True, eq=False)
class DepthBuffer:
    """The rasterised faces of one view.

    inv_depth: (Hb, Wb) float32 1/z of the nearest face (1/m; 0 = nothing).
    face_id: (Hb, Wb) int32 index into `polygons` of that face (-1 = nothing).
    polygons: (F, 5, 2) each drawn face's near-clipped outline in full-resolution pixels,
      padded by repeating its last vertex (a quad clipped by one plane has at most 5).
    """

    inv_depth: np.ndarray
    face_id: np.ndarray
    polygons: np.ndarray
    #: (F,) index into `world.faces` of each drawn face
    world_face: np.ndarray
    #: (F,) |grad 1/z| of each drawn face per buffer pixel (1/m per px)
    gradient: np.ndarray


def depth_buffer(world: World, rig: StereoRig, cam: CameraPose,
                 params: RenderParams = DEFAULT_PARAMS) -> DepthBuffer:
    """Rasterise the faces that can be seen (back-face and frustum culled) into a buffer."""
    s = params.buffer_scale
    wb, hb = int(round(rig.width_px * s)), int(round(rig.height_px * s))
    buf = np.zeros((hb, wb), np.float32)
    ids = np.full((hb, wb), -1, np.int32)
    polys_px: list[np.ndarray] = []
    drawn: list[int] = []
    if len(world.faces) == 0:
        return DepthBuffer(buf, ids, np.zeros((0, 5, 2)), np.zeros(0, np.int64), np.zeros(0))
    fx, fy, cx, cy = rig.fx_px, rig.fy_px, rig.cx_px, rig.cy_px
    near, far = rig.near_m, rig.far_m
    fc = cam.to_camera(world.faces)  # (M, 4, 3)
    nc = world.face_normals @ cam.R_wc.T  # (M, 3)
    offset = np.einsum("ij,ij->i", nc, fc[:, 0])  # n . p0; < 0 when the face looks at us
    z = fc[..., 2]
    # step 1: back-face, near/far and frustum-side culling, all faces at once
    keep = (offset < -1e-9) & (z.max(1) >= near) & (z.min(1) <= far)
    xr, yr = fc[..., 0], fc[..., 1]
    keep &= ~np.all(xr * fx < -cx * z, axis=1) & ~np.all(xr * fx > (rig.width_px - cx) * z, axis=1)
    keep &= ~np.all(yr * fy < -cy * z, axis=1) & ~np.all(yr * fy > (rig.height_px - cy) * z, axis=1)
    idx = np.flatnonzero(keep)
    # 1/z = a u + b v + c at full-resolution pixel (u, v); in buffer pixels u = (x + .5)/s - .5
    n, d = nc[idx], offset[idx]
    a = n[:, 0] / (fx * d)
    b = n[:, 1] / (fy * d)
    c = (n[:, 2] - n[:, 0] * cx / fx - n[:, 1] * cy / fy) / d
    ab = a / s
    bb = b / s
    cb = c + (a + b) * (0.5 / s - 0.5)
    xs = np.arange(wb, dtype=np.float64)
    ys = np.arange(hb, dtype=np.float64)
    # step 2: project (near-clipping the few faces that cross the near plane)
    polys = fc[idx]
    crossing = polys[..., 2].min(1) < near
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([fx * polys[..., 0] / polys[..., 2] + cx,
                       fy * polys[..., 1] / polys[..., 2] + cy], axis=-1)
    iz = 1.0 / polys[..., 2]
    for k in range(len(idx)):
        if crossing[k]:
            poly = _clip_near(polys[k], near)
            if len(poly) < 3:
                continue
            pk = np.stack([fx * poly[:, 0] / poly[:, 2] + cx, fy * poly[:, 1] / poly[:, 2] + cy], -1)
            izk = 1.0 / poly[:, 2]
        else:
            pk, izk = uv[k], iz[k]
        pb = (pk + 0.5) * s - 0.5  # buffer pixel coordinates
        x0 = max(int(np.floor(pb[:, 0].min())), 0)
        x1 = min(int(np.ceil(pb[:, 0].max())) + 1, wb)
        y0 = max(int(np.floor(pb[:, 1].min())), 0)
        y1 = min(int(np.ceil(pb[:, 1].max())) + 1, hb)
        if x0 >= x1 or y0 >= y1:
            continue
        # step 3: fill the polygon with its exact 1/z, keep the nearest
        mask = np.zeros((y1 - y0, x1 - x0), np.float32)
        pts = np.round((pb - (x0, y0)) * 16.0).astype(np.int32)
        cv2.fillConvexPoly(mask, pts, 1.0, cv2.LINE_8, 4)
        patch = (ab[k] * xs[x0:x1] + cb[k])[None, :] + (bb[k] * ys[y0:y1])[:, None]
        np.clip(patch, izk.min(), izk.max(), out=patch)
        patch32 = patch.astype(np.float32) * mask
        view = buf[y0:y1, x0:x1]
        nearer = patch32 > view
        view[nearer] = patch32[nearer]
        ids[y0:y1, x0:x1][nearer] = len(polys_px)
        polys_px.append(np.concatenate([pk, np.repeat(pk[-1:], 5 - len(pk), axis=0)]))
        drawn.append(k)
    outlines = np.stack(polys_px) if polys_px else np.zeros((0, 5, 2))
    dk = np.array(drawn, np.int64)
    return DepthBuffer(buf, ids, outlines, idx[dk], np.hypot(ab[dk], bb[dk]))


def _polygon_span(poly: np.ndarray, q0: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cyrus-Beck: parameter interval [s_in, s_out] of the lines q0 + s dq (B, 2) inside the
    convex polygons (B, 5, 2) (padded by repeated vertices); s_in > s_out when they miss."""
    e = np.roll(poly, -1, axis=1) - poly  # (B, 5, 2) edges
    area = np.sum(poly[..., 0] * np.roll(poly[..., 1], -1, 1)
                  - np.roll(poly[..., 0], -1, 1) * poly[..., 1], axis=1)
    orient = np.sign(area)[:, None]  # inside: orient * cross(e, q - p) >= 0
    rel = q0[:, None, :] - poly
    alpha = orient * (e[..., 0] * rel[..., 1] - e[..., 1] * rel[..., 0])
    beta = orient * (e[..., 0] * dq[:, None, 1] - e[..., 1] * dq[:, None, 0])
    used = np.hypot(e[..., 0], e[..., 1]) > 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        r = -alpha / beta
    s_in = np.max(np.where(used & (beta > 0), r, -np.inf), axis=1)
    s_out = np.min(np.where(used & (beta < 0), r, np.inf), axis=1)
    miss = np.any(used & (beta == 0) & (alpha < 0), axis=1) | (orient[:, 0] == 0)
    return np.where(miss, np.inf, s_in), np.where(miss, -np.inf, s_out)


def render_view(world: World, rig: StereoRig, cam: CameraPose,
                params: RenderParams = DEFAULT_PARAMS) -> View:
    """The noise-free left view of `world` from camera `cam` (see the module docstring)."""
    fx, fy, cx, cy = rig.fx_px, rig.fy_px, rig.cx_px, rig.cy_px
    w, h = rig.width_px - 1.0, rig.height_px - 1.0
    # step 1: camera frame, near/far clipping
    seg = cam.to_camera(world.segments)  # (N, 2, 3)
    p0, p1 = seg[:, 0], seg[:, 1]
    t0, t1 = _clip_z(p0, p1, rig.near_m, rig.far_m)
    ok = np.flatnonzero(t1 > t0)
    d3 = p1[ok] - p0[ok]
    a3 = p0[ok] + t0[ok, None] * d3
    b3 = p0[ok] + t1[ok, None] * d3
    # step 2: projection and image-rectangle clipping
    qa = np.stack([fx * a3[:, 0] / a3[:, 2] + cx, fy * a3[:, 1] / a3[:, 2] + cy], -1)
    qb = np.stack([fx * b3[:, 0] / b3[:, 2] + cx, fy * b3[:, 1] / b3[:, 2] + cy], -1)
    s0, s1 = _clip_rect(qa, qb, w, h)
    length = np.linalg.norm(qb - qa, axis=1)
    ok2 = np.flatnonzero((s1 > s0) & ((s1 - s0) * length >= rig.min_length_px))
    src = ok[ok2]
    qa, qb, a3, b3 = qa[ok2], qb[ok2], a3[ok2], b3[ok2]
    s0, s1, length = s0[ok2], s1[ok2], length[ok2]
    iza, izb = 1.0 / a3[:, 2], 1.0 / b3[:, 2]
    # step 3: sample every step_px along the clipped projection
    n = np.maximum(np.ceil((s1 - s0) * length / params.step_px).astype(np.int64) + 1, 2)
    first = np.concatenate([[0], np.cumsum(n)[:-1]])
    seg_of = np.repeat(np.arange(len(n)), n)
    k = np.arange(int(n.sum())) - first[seg_of]
    frac = k / (n[seg_of] - 1.0)
    s = s0[seg_of] + (s1 - s0)[seg_of] * frac
    q = qa[seg_of] + s[:, None] * (qb - qa)[seg_of]
    iz = (1.0 - s) * iza[seg_of] + s * izb[seg_of]
    # step 4: compare with the depth buffer: hidden where the nearest face at the sample's
    # pixel is nearer (by the tolerance, and by its own depth change across the half pixel
    # between pixel centre and sample) and is not a face the segment lies on
    db = depth_buffer(world, rig, cam, params)
    sc = params.buffer_scale
    hb, wb = db.inv_depth.shape
    bx = np.clip(np.rint((q[:, 0] + 0.5) * sc - 0.5).astype(np.int64), 0, wb - 1)
    by = np.clip(np.rint((q[:, 1] + 0.5) * sc - 0.5).astype(np.int64), 0, hb - 1)
    fid = db.face_id[by, bx]
    visible = fid < 0
    cand = np.flatnonzero(~visible)
    if len(cand):
        f = fid[cand]
        lower = db.inv_depth[by[cand], bx[cand]] - params.pixel_slack_px * db.gradient[f]
        hidden = lower > iz[cand] * (1.0 + params.rel_tol + params.abs_tol_m * lower)
        own = world.segment_faces[src[seg_of[cand]]]  # (C, K)
        hidden &= ~np.any(own == db.world_face[f][:, None], axis=1)
        visible[cand] = ~hidden
    # step 5: runs of visible samples -> pieces; a run's end lies half-way to the hidden sample
    last = k == n[seg_of] - 1
    prev_vis = np.concatenate([[False], visible[:-1]]) & (k > 0)
    next_vis = np.concatenate([visible[1:], [False]]) & ~last
    starts = np.flatnonzero(visible & ~prev_vis)
    ends = np.flatnonzero(visible & ~next_vis)
    sid = seg_of[starts]
    half = 0.5 / (n[sid] - 1.0)
    fa = np.where(k[starts] > 0, frac[starts] - half, 0.0)
    fb = np.where(~last[ends], frac[ends] + half, 1.0)
    sa = s0[sid] + (s1 - s0)[sid] * fa
    sb = s0[sid] + (s1 - s0)[sid] * fb
    # step 5b: where a face's outline hides the next sample, end the piece on that outline
    ds = (s1 - s0)[sid] / (n[sid] - 1.0)  # sample spacing in s
    dq = qb - qa
    for is_start, at, beside in ((True, starts, starts - 1), (False, ends, ends + 1)):
        inner = np.flatnonzero((k[at] > 0) if is_start else ~last[at])
        if len(inner) == 0 or len(db.polygons) == 0:
            continue
        hid = beside[inner]  # the hidden sample next to the run's end
        face = db.face_id[by[hid], bx[hid]]
        inner, face = inner[face >= 0], face[face >= 0]
        seg_i = sid[inner]
        s_in, s_out = _polygon_span(db.polygons[face], qa[seg_i], dq[seg_i])
        edge = s_out if is_start else s_in
        near_s = s[at[inner]]
        ok = (s_in <= s_out) & (np.abs(edge - near_s) <= 2.0 * ds[inner])
        if is_start:
            sa[inner[ok]] = np.maximum(edge[ok], s0[seg_i[ok]])
        else:
            sb[inner[ok]] = np.minimum(edge[ok], s1[seg_i[ok]])
    keep = (sb - sa) * length[sid] >= rig.min_length_px
    sid, sa, sb = sid[keep], sa[keep], sb[keep]
    d2 = (qb - qa)[sid]
    lines = np.concatenate([qa[sid] + sa[:, None] * d2, qa[sid] + sb[:, None] * d2], axis=1)
    # step 6: perspective-correct 3D endpoints
    ends3 = []
    for sv in (sa, sb):
        izs = (1.0 - sv) * iza[sid] + sv * izb[sid]
        p = ((1.0 - sv)[:, None] * a3[sid] * iza[sid, None]
             + sv[:, None] * b3[sid] * izb[sid, None]) / izs[:, None]
        ends3.append(p)
    endpoints = np.stack(ends3, axis=1) if len(sid) else np.zeros((0, 2, 3))
    return View(lines_px=lines.reshape(-1, 4), source_index=src[sid].astype(np.int64),
                endpoints_cam=endpoints, cam=cam)


def right_projection(view: View, rig: StereoRig) -> np.ndarray:
    """(K, 4) right-camera lines of the left view's visible pieces (rectified rig:
    the right camera is `cam.right(rig.baseline_m)`, so p_right = p_left - (baseline, 0, 0))."""
    p = view.endpoints_cam - np.array([rig.baseline_m, 0.0, 0.0])
    uv = np.stack([rig.fx_px * p[..., 0] / p[..., 2] + rig.cx_px,
                   rig.fy_px * p[..., 1] / p[..., 2] + rig.cy_px], axis=-1)
    return uv.reshape(-1, 4)


def render_stereo(world: World, rig: StereoRig, cam: CameraPose,
                  params: RenderParams = DEFAULT_PARAMS) -> tuple[View, np.ndarray]:
    """The left view and the right camera's (K, 4) projection of its visible pieces.

    Corresponding endpoints share an image row; u_left - u_right is the true disparity
    fx * baseline / z. Occlusion is the left camera's (what stereo matching starts from)."""
    view = render_view(world, rig, cam, params)
    return view, right_projection(view, rig)
