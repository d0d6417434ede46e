"""The first renderer of stereo images, kept as the test oracle of the fast one.

Exact per-pixel occlusion, several times slower than the fast one: the faces rasterised with
their exact depth into a supersampled buffer (:func:`shared.sim.render.depth_buffer`), the
lines that bound no face drawn where :func:`shared.sim.render.render_view` finds them
visible, then area-averaged to the image size. Blur, vignetting and noise are the fast
renderer's (:mod:`shared.sim.stereo_images`), so the two differ only in how they draw.
"""

from __future__ import annotations

import cv2
import numpy as np

from shared.method.camera import CameraPose, StereoRig
from shared.sim.render import RenderParams, depth_buffer, render_view
from shared.sim.stereo_images import ImageParams, drawn_as_lines, face_shades, sensor_effects
from shared.sim.world import World


def render_image_reference(world: World, rig: StereoRig, cam: CameraPose,
                           rng: np.random.Generator, params: ImageParams | None = None,
                           n_lined: int | None = None) -> np.ndarray:
    """The (H, W) uint8 image camera `cam` of `rig` takes of `world`. Segments from index
    `n_lined` on are obstacles': those that lie on one face are drawn as lines."""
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
    drawn = drawn_as_lines(world, n_lined)[view.source_index]
    shift = 4  # fixed-point bits of cv2.line's coordinates
    for line in view.lines_px[drawn]:
        q = np.rint(((line.reshape(2, 2) + 0.5) * s - 0.5) * (1 << shift)).astype(np.int32)
        cv2.line(fine, (int(q[0, 0]), int(q[0, 1])), (int(q[1, 0]), int(q[1, 1])),
                 p.line_grey, s, cv2.LINE_AA, shift)
    # step 4: to the sensor's size, then blur, vignetting, noise
    image = cv2.resize(fine, (rig.width_px, rig.height_px), interpolation=cv2.INTER_AREA)
    return sensor_effects(image, rig, rng, p)
