"""The simulated stereo head in sensor mode ``images`` (DESIGN §10): scenes and models from
rendered pairs through the method's own front end, not from perturbed lines.

Mode ``lines`` (:mod:`shared.sim.stereo_head`) hands the method the visible pieces of the
world's segments with DESIGN §3's eight perturbation sources on top. Here the pixels make
their own errors, so seven of the eight are not added again:

| # | source | under ``images`` |
|---|---|---|
| 1 | image noise | the sensor noise, blur and quantisation of the rendered pixels |
| 2 | lateral edge shifting | where LSD puts a blurred, noisy, anti-aliased step |
| 3 | edge detection loss | LSD's own misses and breaks (low contrast, clutter, occlusion) |
| 4 | geometric approximation | LSD's own fit and splits of long or curved runs |
| 5 | corner detection loss | LSD's own endpoints, short of or past the true corners |
| 6 | corner match error | the disparity fit along each segment (no corner is matched) |
| 7 | stereo match error | SGBM's errors and mismatches, left to the robust fit |
| 8 | camera calibration error | **kept**: the true rig renders, the nominal one triangulates |

Source 8 is a property of the rig, not of the image processing: a robot whose calibration is
off sees correct pixels and triangulates them with the wrong rig, which no image can undo.

A scene needs the left image only (the segments of :func:`~shared.method.stereo.scene_lines`);
a model needs the pair (:func:`~shared.method.stereo.stereo_model`). People and robots
(``crowded``) are in the scene's image, never in a model's (a map is taught when nobody is
there, DESIGN §7).
"""

from __future__ import annotations

import numpy as np

from shared.method.camera import StereoRig, camera_pose
from shared.method.geometry import Pose2D
from shared.method.stereo import (
    DisparityParams,
    FrontEndParams,
    RigCalibration,
    scene_lines,
    stereo_model,
)
from shared.method.topomap import StereoModel
from shared.sim.crowd import Solid, with_obstacles
from shared.sim.stereo_images import ImageParams, render_image, render_stereo_pair
from shared.sim.world import World

SENSOR_MODES: tuple[str, ...] = ("lines", "images")

#: the search range covers points from f·B/96 = 0.63 m on for the default rig (nearer than
#: that, a wall fills the view and the node is no use for recognition anyway)
FRONT_END = FrontEndParams(disparity=DisparityParams(num_disparities=96))


def check_sensor(sensor: str) -> str:
    """`sensor` if it is a sensor mode, or a ValueError naming them."""
    if sensor not in SENSOR_MODES:
        raise ValueError(f"unknown sensor mode {sensor!r}: one of {SENSOR_MODES}")
    return sensor


def nominal_calibration(nominal_rig: StereoRig) -> RigCalibration:
    """The rig the robot believes in, as the front end's calibration."""
    return RigCalibration(nominal_rig.fx_px, nominal_rig.cx_px, nominal_rig.cy_px,
                          nominal_rig.baseline_m, width_px=nominal_rig.width_px,
                          height_px=nominal_rig.height_px)


def capture_scene_images(world: World, true_rig: StereoRig, robot: Pose2D,
                         rng: np.random.Generator, pan_rad: float = 0.0, *,
                         obstacles: Solid | None = None, params: ImageParams | None = None,
                         front_end: FrontEndParams = FRONT_END) -> np.ndarray:
    """The sampled scene (K, 4) px: the segments of the left image the head of `true_rig`
    takes at the robot's true pose, with `obstacles` (people, robots) in view."""
    n_lined = None
    if obstacles is not None and len(obstacles.faces):
        n_lined = len(world.segments)
        world = with_obstacles(world, obstacles)
    left = render_image(world, true_rig, camera_pose(robot, true_rig, pan_rad), rng, params,
                        n_lined)
    return scene_lines(left, front_end)


def capture_model_images(world: World, true_rig: StereoRig, nominal_rig: StereoRig,
                         robot: Pose2D, pan_rad: float, rng: np.random.Generator, *,
                         params: ImageParams | None = None,
                         front_end: FrontEndParams = FRONT_END) -> StereoModel:
    """A 3D stereo edge model at the robot's true pose and head pan: the pair `true_rig`
    renders, through the front end with the nominal rig."""
    left, right = render_stereo_pair(world, true_rig, robot, pan_rad, rng, params)
    return stereo_model(left, right, nominal_calibration(nominal_rig), pan_rad, front_end)
