"""Stereo images of the wire-frame world (DESIGN §10, the rendering; issue #24 item 2).

A rectified 8-bit grey pair as the simulated head would see it, for the stereo front end to
run on instead of the line-level perturbations of DESIGN §3. Painted far to near
(:mod:`shared.sim.painter`), every shape anti-aliased by OpenCV (``LINE_AA``):

1. the backdrop: the ceiling's grey, and the floor's below the horizon (faces bound the
   space, so a ray that meets no face meets the floor or the ceiling), then the floor and
   ceiling panel edges as thin dark lines: nothing lies below the floor or above the
   ceiling, so whatever is painted over them later is in front of them;
2. the opaque faces that the camera sees, far to near, each shaded by an albedo drawn once
   per world and a Lambert term, so neighbouring faces of a solid differ and their common
   edge is an intensity step; right after each face, the lines that lie on it and bound no
   face (wall items; an obstacle's inner edges), and the wall items that lie on no face
   take their own place in the order;
3. lens blur, vignetting (a map made once per rig) and sensor noise.

The rig that renders is the *true* one, calibration error included (perturbation source 8);
the front end triangulates with the nominal rig. A thin line gives an edge on each side, so
a wall item's outline comes back as pairs of segments about a pixel apart. People and other
robots (profile ``crowded``) come in as `obstacles`: solids, their faces painted like the
world's, their inner edges (waist, shoulders, legs, bumper) as lines.

:mod:`shared.sim.stereo_images_reference` is the first, exact-depth renderer, several times
slower: the tests compare the two.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from shared.method.camera import CameraPose, StereoRig, camera_pose
from shared.method.geometry import Pose2D
from shared.sim.crowd import Solid, with_obstacles
from shared.sim.painter import painter_order
from shared.sim.render import _clip_z
from shared.sim.world import CEILING, FLOOR, WALL_ITEM, World

#: the direction light comes from (world frame), for the Lambert term of the faces
LIGHT_DIRECTION = np.array([0.3, 0.5, 0.81]) / np.linalg.norm([0.3, 0.5, 0.81])
#: fixed-point bits of the coordinates handed to OpenCV's drawing (1/16 px)
SHIFT = 4
#: how far OpenCV's anti-aliased polygon fill reaches beyond the outline [px] (measured: a
#: filled band comes out 1.4 px wider than it is, at any sub-pixel position and slope)
AA_SPREAD_PX = 0.7


@dataclass(frozen=True)
class ImageParams:
    """How the images look. Grey levels 0-255, lengths in px."""

    #: the reference renderer's supersampling
    supersample: int = 2
    #: the fast renderer's canvas, relative to the image: 1 paints with OpenCV's
    #: anti-aliasing; 2 or more fills exactly and area-averages (about twice the cost)
    paint_scale: int = 1
    albedo_lo: float = 70.0
    albedo_hi: float = 200.0
    #: share of a face's shade that does not depend on its normal
    ambient: float = 0.55
    floor_grey: float = 60.0
    ceiling_grey: float = 185.0
    line_grey: float = 30.0
    blur_sigma_px: float = 0.6
    #: darkening at the image corners (cos⁴-like falloff, approximated quadratically)
    vignetting: float = 0.25
    noise_sigma: float = 1.5

    def __post_init__(self) -> None:
        if not 1 <= self.supersample <= 4:
            raise ValueError(f"supersample must be 1-4, got {self.supersample}")
        if not 1 <= self.paint_scale <= 4:
            raise ValueError(f"paint_scale must be 1-4, got {self.paint_scale}")


def face_shades(world: World, params: ImageParams) -> np.ndarray:
    """The grey level (M,) of each face: an albedo drawn from the world's seed, lit."""
    albedo = np.random.default_rng(world.seed).uniform(params.albedo_lo, params.albedo_hi,
                                                       len(world.faces))
    lit = params.ambient + (1.0 - params.ambient) * np.abs(world.face_normals @ LIGHT_DIRECTION)
    return albedo * lit


def drawn_as_lines(world: World, n_lined: int | None = None) -> np.ndarray:
    """(N,) bool: the segments drawn as thin lines, those that bound no face: wall items,
    floor and ceiling panel edges, and from index `n_lined` on (an obstacle's segments) those
    that lie on a single face."""
    drawn = np.isin(world.segment_labels, (WALL_ITEM, FLOOR, CEILING))
    if n_lined is not None:
        drawn[n_lined:] = (world.segment_faces[n_lined:] >= 0).sum(axis=1) == 1
    return drawn


@lru_cache(maxsize=16)
def vignetting_map(width_px: int, height_px: int, cx_px: float, cy_px: float,
                   vignetting: float) -> np.ndarray:
    """(H, W) float32 gain, 1 at the principal point, falling quadratically in the radius."""
    yy, xx = np.mgrid[0:height_px, 0:width_px].astype(np.float32)
    r2 = ((xx - cx_px) ** 2 + (yy - cy_px) ** 2) / (cx_px ** 2 + cy_px ** 2)
    gain = (1.0 - vignetting * r2).astype(np.float32)
    gain.flags.writeable = False
    return gain


def sensor_effects(image: np.ndarray, rig: StereoRig, rng: np.random.Generator,
                   params: ImageParams) -> np.ndarray:
    """Blur, vignetting and noise on a (H, W) image of grey levels -> uint8."""
    image = image.astype(np.float32, copy=False)
    if params.blur_sigma_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), params.blur_sigma_px)
    image = image * vignetting_map(rig.width_px, rig.height_px, rig.cx_px, rig.cy_px,
                                   params.vignetting)
    if params.noise_sigma > 0:
        # OpenCV's generator, seeded from `rng`: a quarter of numpy's cost for 0.3 Mpx
        noise = np.empty_like(image)
        cv2.setRNGSeed(int(rng.integers(2**31)))
        cv2.randn(noise, np.zeros(1), np.full(1, params.noise_sigma))
        image += noise
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def _fixed(points_px: np.ndarray, scale: int) -> np.ndarray:
    """Image points (..., 2) px (pixel centres at integers) -> OpenCV fixed point int32 on a
    canvas `scale` times the image's size."""
    return np.rint(((points_px + 0.5) * scale - 0.5) * (1 << SHIFT)).astype(np.int32)


def _floor_polygon(rig: StereoRig, cam: CameraPose) -> np.ndarray:
    """(K, 2) px: the part of the image rectangle below the horizon (rays that go down)."""
    up = cam.R_wc[:, 2]  # world z in camera axes: a ray's world z is ray · up

    def goes_up(q: np.ndarray) -> float:
        return float(up[0] * (q[0] - rig.cx_px) / rig.fx_px
                     + up[1] * (q[1] - rig.cy_px) / rig.fy_px + up[2])

    # a margin beyond the image, so that insetting the outline leaves no gap at the borders
    w, h = rig.width_px + 2.0, rig.height_px + 2.0
    rect = [np.array(c) for c in ((-3.0, -3.0), (w, -3.0), (w, h), (-3.0, h))]
    out = []
    for i, a in enumerate(rect):  # Sutherland-Hodgman against goes_up < 0
        b = rect[(i + 1) % 4]
        ga, gb = goes_up(a), goes_up(b)
        if ga < 0:
            out.append(a)
        if (ga < 0) != (gb < 0):
            out.append(a + ga / (ga - gb) * (b - a))
    return np.array(out) if out else np.zeros((0, 2))


def _project_lines(segments: np.ndarray, rig: StereoRig, cam: CameraPose
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(L, 2, 3) world segments -> which survive clipping to the near and far planes (L,)
    bool, and their (L', 2, 2) px."""
    seg = cam.to_camera(segments.reshape(-1, 2, 3))
    t0, t1 = _clip_z(seg[:, 0], seg[:, 1], rig.near_m, rig.far_m)
    ok = t1 > t0
    d = seg[ok, 1] - seg[ok, 0]
    ends = np.stack([seg[ok, 0] + t0[ok, None] * d, seg[ok, 0] + t1[ok, None] * d], axis=1)
    return ok, np.stack([rig.fx_px * ends[..., 0] / ends[..., 2] + rig.cx_px,
                         rig.fy_px * ends[..., 1] / ends[..., 2] + rig.cy_px], axis=-1)


def _beside(lines_px: np.ndarray, rig: StereoRig) -> np.ndarray:
    """(L,) bool: lines (L, 2, 2) px wholly beside the image (OpenCV would clip them away
    one by one)."""
    x, y = lines_px[..., 0], lines_px[..., 1]
    return (np.all(x < -1, axis=1) | np.all(x > rig.width_px, axis=1)
            | np.all(y < -1, axis=1) | np.all(y > rig.height_px, axis=1))


def _draw_lines(canvas: np.ndarray, fixed_lines: np.ndarray, grey: int, scale: int) -> None:
    """Anti-aliased lines (L, 2, 2) in fixed point, an image pixel wide, in one call."""
    if len(fixed_lines):
        cv2.polylines(canvas, list(fixed_lines), False, grey, scale, cv2.LINE_AA, SHIFT)


def render_image(world: World, rig: StereoRig, cam: CameraPose, rng: np.random.Generator,
                 params: ImageParams | None = None, n_lined: int | None = None) -> np.ndarray:
    """The (H, W) uint8 image camera `cam` of `rig` takes of `world` (steps 1-3). Segments
    from index `n_lined` on are obstacles' (see :func:`drawn_as_lines`)."""
    p = params or ImageParams()
    # OpenCV anti-aliases only on 8-bit images: paint in grey levels, effects in float
    s = p.paint_scale
    # OpenCV's anti-aliased fill spreads a polygon by AA_SPREAD_PX on every side (its outline
    # is drawn over it), so outlines are inset by as much; on a larger canvas the faces are
    # filled exactly and area-averaged instead
    fill = cv2.LINE_AA if s == 1 else cv2.LINE_8
    inset = AA_SPREAD_PX if s == 1 else 0.0
    canvas = np.full((rig.height_px * s, rig.width_px * s), int(round(p.ceiling_grey)), np.uint8)
    floor = _floor_polygon(rig, cam)
    if len(floor) >= 3:
        floor = inset_outlines(np.concatenate([floor, np.repeat(floor[-1:], 5 - len(floor), 0)])[None],
                               inset)[0]
        cv2.fillConvexPoly(canvas, _fixed(floor, s), int(round(p.floor_grey)), fill, SHIFT)
    drawn = drawn_as_lines(world, n_lined)
    line_grey = int(round(p.line_grey))
    # step 1: the floor and ceiling panel edges, under everything else
    backdrop = np.isin(world.segment_labels, (FLOOR, CEILING)) & drawn
    if n_lined is not None:
        backdrop[n_lined:] = False
    backdrop_px = _project_lines(world.segments[backdrop], rig, cam)[1]
    _draw_lines(canvas, _fixed(backdrop_px[~_beside(backdrop_px, rig)], s), line_grey, s)
    # step 2: faces far to near, each with the lines on it; free lines in their own place
    on_faces = drawn & ~backdrop
    host = np.where(on_faces[:, None], world.segment_faces, -1)
    free = on_faces & np.all(host < 0, axis=1)
    painted = painter_order(world.faces, world.face_normals, rig, cam, world.segments[free])
    position = np.full(len(world.faces), -1)
    position[painted.index[~painted.is_line]] = np.flatnonzero(~painted.is_line)
    # a line on several faces goes right after the last of them painted
    seg_i, slot = np.nonzero(host >= 0)
    after = np.full(len(world.segments), -1)
    np.maximum.at(after, seg_i, position[host[seg_i, slot]])
    hosted = np.flatnonzero(after >= 0)
    hosted = hosted[np.argsort(after[hosted], kind="stable")]
    kept, lines_px = _project_lines(world.segments[hosted], rig, cam)
    shown = ~_beside(lines_px, rig)
    lines_fixed = _fixed(lines_px[shown], s)
    starts = np.searchsorted(after[hosted][kept][shown], np.arange(len(painted) + 1)).tolist()
    shades = np.rint(face_shades(world, p)).astype(int)[painted.index].tolist()
    polygons = _fixed(inset_outlines(painted.polygons_px, inset), s)
    for k, is_line in enumerate(painted.is_line.tolist()):
        if is_line:
            _draw_lines(canvas, polygons[k:k + 1, :2], line_grey, s)
            continue
        cv2.fillConvexPoly(canvas, polygons[k], shades[k], fill, SHIFT)
        if starts[k + 1] > starts[k]:
            _draw_lines(canvas, lines_fixed[starts[k]:starts[k + 1]], line_grey, s)
    # step 3: blur, vignetting, noise
    image = canvas if s == 1 else cv2.resize(canvas, (rig.width_px, rig.height_px),
                                              interpolation=cv2.INTER_AREA)
    return sensor_effects(np.asarray(image), rig, rng, p)


def render_stereo_pair(world: World, true_rig: StereoRig, robot: Pose2D, pan_rad: float,
                       rng: np.random.Generator, params: ImageParams | None = None, *,
                       obstacles: Solid | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The rectified pair the head of `true_rig` takes at the robot's true pose and pan, with
    the people and robots of `obstacles` (world frame) in view if any."""
    n_lined = None
    if obstacles is not None and len(obstacles.faces):
        n_lined = len(world.segments)
        world = with_obstacles(world, obstacles)
    cam = camera_pose(robot, true_rig, pan_rad)
    left = render_image(world, true_rig, cam, rng, params, n_lined)
    right = render_image(world, true_rig, cam.right(true_rig.baseline_m), rng, params, n_lined)
    return left, right


def inset_outlines(polygons_px: np.ndarray, inset_px: float) -> np.ndarray:
    """Convex outlines (F, 5, 2) px (padded by repeating the last vertex) with every edge moved
    `inset_px` inwards; an outline too thin for it is left as it is."""
    out = polygons_px.copy()
    distinct = np.concatenate([np.ones((len(out), 1), bool),
                               np.any(np.diff(out, axis=1) != 0, axis=-1)], axis=1)
    count = distinct.sum(axis=1)
    for m in (3, 4, 5):
        rows = np.flatnonzero(count == m)
        if len(rows) == 0:
            continue
        v = out[rows, :m]  # (G, m, 2), the padding at the end
        e = np.roll(v, -1, axis=1) - v  # edge i from vertex i to i + 1
        length = np.linalg.norm(e, axis=-1, keepdims=True)
        area = 0.5 * np.sum(v[..., 0] * np.roll(v[..., 1], -1, 1)
                            - np.roll(v[..., 0], -1, 1) * v[..., 1], axis=1)
        # inward normal: left of the edge for a counter-clockwise (positive area) outline
        sign = np.where(area >= 0, 1.0, -1.0)[:, None, None]
        n = sign * np.stack([-e[..., 1], e[..., 0]], axis=-1) / np.maximum(length, 1e-12)
        n_prev = np.roll(n, 1, axis=1)
        miter = (n + n_prev) / np.maximum(1.0 + np.sum(n * n_prev, axis=-1, keepdims=True), 0.1)
        moved = v + inset_px * miter
        perimeter = length.sum(axis=(1, 2))
        thick = np.abs(area) > 2.0 * inset_px * perimeter  # an inscribed width of 4 insets
        out[rows[thick], :m] = moved[thick]
        out[rows[thick], m:] = moved[thick, -1:]
    return out
