"""What the simulated stereo head delivers: sampled scenes and 3D stereo edge models.

Two rigs are in play (perturbation source 8): the *true* rig forms the images, the robot
triangulates and reprojects with the *nominal* one it believes in.

- A sampled scene is the left view at the robot's true pose, perturbed by sources 1–5.
- A 3D stereo edge model is triangulated from the perturbed left view and its stereo
  correspondences: each perturbed left endpoint is traced back to the 3D point it images
  (`source_t` along its source piece, perspective-correct), projected into the true right
  camera for its true disparity, which sources 6–7 then perturb; triangulation uses the
  nominal rig. The right view therefore shares the left view's line-level perturbations:
  its own endpoint errors are what source 6 (corner match along the epipolar line) models.
"""

from __future__ import annotations

import numpy as np

from shared.method.camera import StereoRig, camera_pose, triangulate
from shared.method.geometry import Pose2D
from shared.method.topomap import StereoModel
from shared.sim.perturbation import PerturbationProfile, perturb_disparity, perturb_lines
from shared.sim.render import render_view
from shared.sim.world import World

#: disparities below this are treated as unusable matches (a point at > 60 m for the default rig)
MIN_DISPARITY_PX = 1.0


def capture_scene(
    world: World,
    true_rig: StereoRig,
    robot: Pose2D,
    profile: PerturbationProfile,
    rng: np.random.Generator,
    pan_rad: float = 0.0,
) -> np.ndarray:
    """The sampled scene (K, 4) px seen from the robot's true pose (sources 1–5 applied)."""
    view = render_view(world, true_rig, camera_pose(robot, true_rig, pan_rad))
    return perturb_lines(view.lines_px, profile, rng).lines_px


def capture_model(
    world: World,
    true_rig: StereoRig,
    nominal_rig: StereoRig,
    robot: Pose2D,
    pan_rad: float,
    profile: PerturbationProfile,
    rng: np.random.Generator,
) -> StereoModel:
    """A 3D stereo edge model at the robot's true pose and head pan (sources 1–8)."""
    view = render_view(world, true_rig, camera_pose(robot, true_rig, pan_rad))
    pert = perturb_lines(view.lines_px, profile, rng)
    if len(pert.lines_px) == 0:
        return StereoModel(np.zeros((0, 2, 3), np.float32), pan_rad)
    # step 1: the 3D point behind each perturbed endpoint, perspective-correct along its piece
    src = view.endpoints_cam[pert.source_index]  # (M, 2, 3)
    za, zb = src[:, 0, 2:3], src[:, 1, 2:3]  # (M, 1)
    t = np.clip(pert.source_t, 0.0, 1.0)[..., None]  # (M, 2, 1) image-space fraction
    s = t * za[:, None] / (t * za[:, None] + (1.0 - t) * zb[:, None])  # 3D fraction
    points = src[:, :1] + s * (src[:, 1:2] - src[:, :1])  # (M, 2, 3)
    # step 2: the true disparity in the true rig, then stereo errors (sources 6, 7)
    disparity = true_rig.fx_px * true_rig.baseline_m / points[..., 2]
    measured = perturb_disparity(disparity, profile, rng, min_disparity_px=MIN_DISPARITY_PX)
    # step 3: triangulate with the nominal rig, dropping pieces with an unusable match
    left = pert.lines_px.reshape(-1, 2, 2)
    ok = np.all(measured.valid, axis=1)
    segments = triangulate(left[ok], measured.disparity_px[ok], nominal_rig)
    keep = np.all((segments[..., 2] > nominal_rig.near_m) &
                  (segments[..., 2] < 2.0 * nominal_rig.far_m), axis=1)
    return StereoModel(segments[keep].astype(np.float32), pan_rad)
