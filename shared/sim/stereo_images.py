"""Stereo images of the wire-frame world (DESIGN §10, the rendering; issue #24 item 2).

A rectified 8-bit grey pair as the simulated head would see it, for the stereo front end to
run on instead of the line-level perturbations of DESIGN §3:

1. the opaque faces rasterised with their exact depth (:func:`shared.sim.render.depth_buffer`,
   supersampled), each shaded by an albedo drawn once per world and a Lambert term, so
   neighbouring faces of a solid differ and their common edge is an intensity step;
2. where no face is hit the ray meets the floor (looking down) or the ceiling (looking up):
   faces bound the space, so nothing lies beyond them;
3. segments that bound no face (wall items, floor and ceiling panel edges) drawn as thin dark
   lines where they are visible (:func:`shared.sim.render.render_view`'s occlusion);
4. area-averaged to the image size (anti-aliased edges), then lens blur, vignetting and
   sensor noise.

The rig that renders is the *true* one, calibration error included (perturbation source 8);
the front end triangulates with the nominal rig. A thin line gives an edge on each side, so
a wall item's outline comes back as pairs of segments about a pixel apart. People and robots
(profile ``crowded``) are not rendered yet.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from shared.method.camera import CameraPose, StereoRig, camera_pose
from shared.method.geometry import Pose2D
from shared.sim.render import RenderParams, depth_buffer, render_view
from shared.sim.world import CEILING, FLOOR, WALL_ITEM, World

#: the direction light comes from (world frame), for the Lambert term of the faces
LIGHT_DIRECTION = np.array([0.3, 0.5, 0.81]) / np.linalg.norm([0.3, 0.5, 0.81])


@dataclass(frozen=True)
class ImageParams:
    """How the images look. Grey levels 0-255, lengths in px."""

    supersample: int = 2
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


def face_shades(world: World, params: ImageParams) -> np.ndarray:
    """The grey level (M,) of each face: an albedo drawn from the world's seed, lit."""
    albedo = np.random.default_rng(world.seed).uniform(params.albedo_lo, params.albedo_hi,
                                                       len(world.faces))
    lit = params.ambient + (1.0 - params.ambient) * np.abs(world.face_normals @ LIGHT_DIRECTION)
    return albedo * lit


def render_image(world: World, rig: StereoRig, cam: CameraPose, rng: np.random.Generator,
                 params: ImageParams | None = None) -> np.ndarray:
    """The (H, W) uint8 image camera `cam` of `rig` takes of `world` (steps 1-4)."""
    p = params or ImageParams()
    s = p.supersample
    # step 1: faces, shaded, with exact occlusion
    buf = depth_buffer(world, rig, cam, RenderParams(buffer_scale=float(s)))
    hb, wb = buf.face_id.shape
    fine = np.empty((hb, wb), np.float32)
    hit = buf.face_id >= 0
    fine[hit] = face_shades(world, p)[buf.world_face[buf.face_id[hit]]]
    # step 2: floor below the horizon, ceiling above, where no face is hit
    u = ((np.arange(wb) + 0.5) / s - 0.5 - rig.cx_px) / rig.fx_px
    v = ((np.arange(hb) + 0.5) / s - 0.5 - rig.cy_px) / rig.fy_px
    up = cam.R_wc[:, 2]  # world z in camera axes: a ray's world z is ray · up
    ray_up = up[0] * u[None, :] + up[1] * v[:, None] + up[2]
    fine[~hit] = np.where(ray_up[~hit] < 0.0, p.floor_grey, p.ceiling_grey)
    # step 3: the visible segments that bound no face, as thin dark lines
    view = render_view(world, rig, cam)
    drawn = np.isin(world.segment_labels[view.source_index], (WALL_ITEM, FLOOR, CEILING))
    shift = 4  # fixed-point bits of cv2.line's coordinates
    for line in view.lines_px[drawn]:
        q = np.rint(((line.reshape(2, 2) + 0.5) * s - 0.5) * (1 << shift)).astype(np.int32)
        cv2.line(fine, (int(q[0, 0]), int(q[0, 1])), (int(q[1, 0]), int(q[1, 1])),
                 p.line_grey, s, cv2.LINE_AA, shift)
    # step 4: to the sensor's size, blur, vignetting, noise
    image = cv2.resize(fine, (rig.width_px, rig.height_px), interpolation=cv2.INTER_AREA)
    if p.blur_sigma_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), p.blur_sigma_px)
    yy, xx = np.mgrid[0:rig.height_px, 0:rig.width_px]
    r2 = ((xx - rig.cx_px) ** 2 + (yy - rig.cy_px) ** 2) / (rig.cx_px ** 2 + rig.cy_px ** 2)
    image = image * (1.0 - p.vignetting * r2) + rng.normal(0.0, p.noise_sigma, image.shape)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def render_stereo_pair(world: World, true_rig: StereoRig, robot: Pose2D, pan_rad: float,
                       rng: np.random.Generator, params: ImageParams | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """The rectified pair the head of `true_rig` takes at the robot's true pose and pan."""
    cam = camera_pose(robot, true_rig, pan_rad)
    left = render_image(world, true_rig, cam, rng, params)
    right = render_image(world, true_rig, cam.right(true_rig.baseline_m), rng, params)
    return left, right
