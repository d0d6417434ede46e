"""A pose graph over a teach run's nodes, solved by sparse least squares (DESIGN §9).

The unknowns are the node poses (x, y, θ) in the map frame. What the robot has to tie them:

- **relative poses** i → j: node j's pose in node i's frame, with standard deviations. The
  teach run's odometry legs between consecutive stops are such measurements
  (:func:`odometry_legs`), and so is a visual relative pose read at one node of a
  neighbour's model (the three constraints of a recognition) or driven by visual servoing
  onto a neighbour's capture pose;
- **heading priors**: the compass at a node, an absolute heading whose error is bounded
  (white noise averaged at rest, plus the magnetic distortion where the node is);
- **pose priors**: where the teach run started (the map's frame is the one it starts in).

Each measurement's residual is divided by its standard deviation (its information
weight), and the sum of squares is minimised by `scipy.optimize.least_squares` (trust
region reflective) with the Jacobian's sparsity given, so the cost stays that of a banded
problem however long the run. Pure functions: poses in, poses out.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from shared.method.geometry import Pose2D, relative_pose


@dataclass(frozen=True)
class RelativePose:
    """Node `j`'s pose measured in node `i`'s frame [m, m, rad], with standard deviations."""

    i: int
    j: int
    dx_m: float
    dy_m: float
    dtheta_rad: float
    sigma_xy_m: float
    sigma_theta_rad: float


@dataclass(frozen=True)
class HeadingPrior:
    """Node `i`'s heading in the map frame measured absolutely (the compass) [rad]."""

    i: int
    theta_rad: float
    sigma_rad: float


@dataclass(frozen=True)
class PosePrior:
    """Node `i`'s pose known in the map frame (where the teach run started)."""

    i: int
    pose: Pose2D
    sigma_xy_m: float
    sigma_theta_rad: float


@dataclass(frozen=True)
class PoseGraphSolution:
    poses: tuple[Pose2D, ...]
    #: half the sum of the squared weighted residuals at the solution
    cost: float
    #: the solver converged (scipy's status > 0)
    converged: bool


@dataclass(frozen=True)
class OdometryNoise:
    """How far a teach run's dead-reckoned leg is trusted."""

    #: position error per metre driven (speed noise and scale error) [m/m]
    xy_per_m: float = 0.02
    #: position error of any leg, however short [m]
    xy_floor_m: float = 0.005
    #: heading error of a leg [rad]
    theta_rad: float = math.radians(0.5)


def odometry_legs(believed: Sequence[Pose2D],
                  noise: OdometryNoise | None = None) -> list[RelativePose]:
    """The relative pose of each stop from the one before, as the teach run believed it."""
    noise = noise or OdometryNoise()
    legs = []
    for k in range(1, len(believed)):
        rel = relative_pose(believed[k - 1], believed[k])
        dist = math.hypot(rel.x_m, rel.y_m)
        legs.append(RelativePose(k - 1, k, rel.x_m, rel.y_m, rel.theta_rad,
                                 noise.xy_floor_m + noise.xy_per_m * dist, noise.theta_rad))
    return legs


def _check(n: int, relative: Sequence[RelativePose], headings: Sequence[HeadingPrior],
           anchors: Sequence[PosePrior]) -> None:
    named = [(m.i, m.j) for m in relative] + [(h.i,) for h in headings] + [(a.i,) for a in anchors]
    bad = sorted({k for ids in named for k in ids if not 0 <= k < n})
    if bad:
        raise ValueError(f"measurements name nodes {bad} of a graph of {n} nodes")
    sigmas = ([s for m in relative for s in (m.sigma_xy_m, m.sigma_theta_rad)]
              + [h.sigma_rad for h in headings]
              + [s for a in anchors for s in (a.sigma_xy_m, a.sigma_theta_rad)])
    if not all(s > 0.0 and math.isfinite(s) for s in sigmas):
        raise ValueError("every standard deviation must be finite and > 0")
    if not anchors:
        raise ValueError("a pose graph needs at least one pose prior (its frame)")


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def jacobian_sparsity(n: int, relative: Sequence[RelativePose],
                      headings: Sequence[HeadingPrior], anchors: Sequence[PosePrior]):
    """Which unknowns (3 per node: x, y, θ) each residual row depends on, in the rows'
    order: 3 per relative pose, 1 per heading prior, 3 per pose prior."""
    rows = 3 * len(relative) + len(headings) + 3 * len(anchors)
    s = lil_matrix((rows, 3 * n), dtype=np.int8)
    r = 0
    for m in relative:
        # x, y of the displacement depend on both positions and on θ_i; Δθ on both θ
        for k in range(2):
            s[r + k, 3 * m.i:3 * m.i + 3] = 1
            s[r + k, 3 * m.j:3 * m.j + 2] = 1
        s[r + 2, 3 * m.i + 2] = 1
        s[r + 2, 3 * m.j + 2] = 1
        r += 3
    for h in headings:
        s[r, 3 * h.i + 2] = 1
        r += 1
    for a in anchors:
        for k in range(3):
            s[r + k, 3 * a.i + k] = 1
        r += 3
    return s


def solve(initial: Sequence[Pose2D], relative: Sequence[RelativePose],
          headings: Sequence[HeadingPrior] = (), anchors: Sequence[PosePrior] = (), *,
          loss: str = "linear", f_scale: float = 1.0) -> PoseGraphSolution:
    """The node poses that best agree with every measurement, from `initial` (N poses).

    `loss`/`f_scale` as `scipy.optimize.least_squares` (e.g. "soft_l1" with `f_scale` 3:
    a visual constraint more than ~3 sigma off weighs less than its square). Raises
    ValueError for measurements naming nodes outside the graph, non-positive standard
    deviations or no pose prior."""
    n = len(initial)
    x0 = np.array([q.as_array() for q in initial], np.float64).ravel()
    result = least_squares(residual_function(n, relative, headings, anchors), x0,
                           jac_sparsity=jacobian_sparsity(n, relative, headings, anchors),
                           method="trf", loss=loss, f_scale=f_scale)
    poses = tuple(Pose2D(float(x), float(y), math.remainder(float(t), math.tau))
                  for x, y, t in result.x.reshape(n, 3))
    return PoseGraphSolution(poses, float(result.cost), bool(result.status > 0))


def residual_function(n: int, relative: Sequence[RelativePose],
                      headings: Sequence[HeadingPrior], anchors: Sequence[PosePrior]
                      ) -> Callable[[np.ndarray], np.ndarray]:
    """The weighted residuals of the measurements as a function of the 3N unknowns, rows in
    :func:`jacobian_sparsity`'s order. Raises ValueError as :func:`solve` does."""
    _check(n, relative, headings, anchors)
    ri = np.array([m.i for m in relative], np.int64)
    rj = np.array([m.j for m in relative], np.int64)
    rz = np.array([[m.dx_m, m.dy_m, m.dtheta_rad] for m in relative], np.float64).reshape(-1, 3)
    rs = np.array([[m.sigma_xy_m, m.sigma_xy_m, m.sigma_theta_rad] for m in relative],
                  np.float64).reshape(-1, 3)
    hi = np.array([h.i for h in headings], np.int64)
    hz = np.array([h.theta_rad for h in headings], np.float64)
    hs = np.array([h.sigma_rad for h in headings], np.float64)
    ai = np.array([a.i for a in anchors], np.int64)
    az = np.array([a.pose.as_array() for a in anchors], np.float64).reshape(-1, 3)
    as_ = np.array([[a.sigma_xy_m, a.sigma_xy_m, a.sigma_theta_rad] for a in anchors],
                   np.float64).reshape(-1, 3)

    def residuals(x: np.ndarray) -> np.ndarray:
        p = x.reshape(n, 3)
        d = p[rj, :2] - p[ri, :2]
        c, s = np.cos(p[ri, 2]), np.sin(p[ri, 2])
        rel = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1],
                        _wrap(p[rj, 2] - p[ri, 2] - rz[:, 2])], axis=1)
        rel[:, :2] -= rz[:, :2]
        anchor = p[ai] - az
        anchor[:, 2] = _wrap(anchor[:, 2])
        return np.concatenate([(rel / rs).ravel(), _wrap(p[hi, 2] - hz) / hs,
                               (anchor / as_).ravel()])

    return residuals
