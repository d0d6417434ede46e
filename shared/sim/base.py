"""The simulated holonomic robot base (DESIGN §3).

Velocity commands (vx, vy, omega) in the robot frame are saturated, disturbed by actuation
noise and integrated exactly over the control period (constant robot-frame twist, so a constant
command traces an exact circle or straight line). Beside the ground truth the base keeps an
odometry estimate, the robot's belief, which integrates the saturated commands without noise
and so drifts from the truth; the compass reads the true heading plus its errors.

Two noise models (`BaseParams.noise_model`):

- ``biased`` (the default, DESIGN §3): a real base drifts, and a drift is a bias. Each robot
  draws once, at construction, a speed scale error N(0, `speed_scale_sigma_frac`) (wheel
  radius, tyre wear) and a heading-drift bias N(0, `heading_drift_radps`) (wheel imbalance);
  the drift also wanders as a random walk of `heading_walk_radps_per_sqrt_s`. The compass adds
  to its white noise the indoor magnetic distortion at the robot's position
  (`shared.sim.magnetic_field`), seeded with the world.
- ``white`` (the first implementation, kept for comparison): the heading drift is drawn afresh
  every command, so its heading error grows with the square root of time, and the compass has
  white noise only.

Decisions:
- Saturation clips the planar speed norm |(vx, vy)| to `max_speed_mps`, scaling vx and vy
  together so the direction of travel is kept; |omega| is clipped to `max_omega_radps`.
- Actuation noise, drawn once per command and held for its duration: the planar velocity gets
  isotropic Gaussian noise with per-axis sigma `speed_noise_frac` * |v| (2 % of the commanded
  speed, sideways as well as along — wheels slip both ways), omega gets sigma
  `speed_noise_frac` * |omega| plus the heading drift (white: a fresh N(0,
  `heading_drift_radps`) each command; biased: the robot's bias plus the random walk). The
  per-robot speed scale multiplies the planar velocity. A zero command leaves the base at rest:
  no noise, no drift (the random walk still ages with the time spent).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from shared.method.geometry import Pose2D, wrap_angle
from shared.method.ports import BaseLimits
from shared.sim.magnetic_field import MagneticDistortion, world_field

#: the base noise models (see the module docstring)
NOISE_MODELS: tuple[str, ...] = ("biased", "white")

#: the noise terms a profile scales (`BaseParams.scaled`)
_NOISE_TERMS = ("speed_noise_frac", "speed_scale_sigma_frac", "heading_drift_radps",
                "heading_walk_radps_per_sqrt_s", "compass_sigma_rad", "compass_distortion_rad")


@dataclass(frozen=True)
class BaseParams(BaseLimits):
    """The simulated base: a real base's limits (the method's `BaseLimits`) and the noise
    the simulator adds to its commands and compass. Defaults are DESIGN §3's."""

    speed_noise_frac: float = 0.02  #: actuation noise, fraction of the commanded speed
    #: white: sigma of the turn-rate drift of each command; biased: sigma of the per-robot
    #: drift bias drawn once [rad/s]
    heading_drift_radps: float = 0.002
    compass_sigma_rad: float = math.radians(0.5)  #: compass white noise [rad]
    noise_model: str = "biased"  #: one of NOISE_MODELS
    #: biased: sigma of the per-robot speed scale error drawn once (fraction)
    speed_scale_sigma_frac: float = 0.01
    #: biased: random walk of the heading drift [rad/s per sqrt(s)]
    heading_walk_radps_per_sqrt_s: float = 0.0005
    #: biased: RMS of the magnetic distortion over the floor [rad]
    compass_distortion_rad: float = math.radians(1.0)
    #: biased: correlation length of the magnetic distortion [m]
    compass_correlation_m: float = 3.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.compass_correlation_m > 0.0:
            raise ValueError(f"compass_correlation_m must be > 0, got {self.compass_correlation_m}")
        for name in _NOISE_TERMS:
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.noise_model not in NOISE_MODELS:
            raise ValueError(f"noise_model must be one of {NOISE_MODELS}, got {self.noise_model!r}")

    @staticmethod
    def noise_free(**changes: float) -> BaseParams:
        """The default limits with every noise term zero."""
        values: dict[str, float] = dict.fromkeys(_NOISE_TERMS, 0.0)
        values.update(changes)
        return BaseParams(**values)  # type: ignore[arg-type]

    @staticmethod
    def for_profile(profile_name: str, noise_model: str = "biased") -> BaseParams:
        """The base of a simulation profile: `double` doubles every noise term (as it doubles
        every perturbation), any other profile has DESIGN §3's."""
        params = BaseParams(noise_model=noise_model)
        return params.scaled(2.0) if profile_name == "double" else params

    def scaled(self, factor: float) -> BaseParams:
        """Every noise magnitude times `factor` (limits and the correlation length kept)."""
        return replace(self, **{name: getattr(self, name) * factor for name in _NOISE_TERMS})


@dataclass(frozen=True)
class Twist:
    """A robot-frame velocity: forward, left [m/s] and turn rate [rad/s]."""

    vx_mps: float
    vy_mps: float
    omega_radps: float


def integrate_twist(pose: Pose2D, twist: Twist, dt_s: float) -> Pose2D:
    """The pose after holding a constant robot-frame `twist` for `dt_s` seconds (exact)."""
    w = twist.omega_radps
    phi = w * dt_s
    # integral over [0, dt] of R(w t) dt, as dt * [[s, -c], [c, s]]
    if abs(phi) > 1e-6:
        s = math.sin(phi) / phi
        c = (1.0 - math.cos(phi)) / phi
    else:  # series, exact to rounding for tiny angles
        s = 1.0 - phi * phi / 6.0
        c = phi / 2.0 - phi**3 / 24.0
    dx_r = dt_s * (s * twist.vx_mps - c * twist.vy_mps)
    dy_r = dt_s * (c * twist.vx_mps + s * twist.vy_mps)
    ct, st = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    return Pose2D(
        pose.x_m + ct * dx_r - st * dy_r,
        pose.y_m + st * dx_r + ct * dy_r,
        float(wrap_angle(pose.theta_rad + phi)),
    )


class HolonomicBase:
    """State of the simulated base: ground truth, odometry and the clock."""

    def __init__(
        self,
        rng: np.random.Generator,
        params: BaseParams | None = None,
        pose: Pose2D | None = None,
        *,
        world_seed: int = 0,
        blocked: Callable[[Pose2D], bool] | None = None,
    ) -> None:
        """`world_seed` seeds the magnetic distortion (biased model): one world, one field.
        `blocked(true_pose)`: the robot would collide there (obstacles put in after the map
        was taught); a command that would take it into one is not applied — the bumper
        stops the base where it is, true pose and odometry alike."""
        self.params = params or BaseParams()
        self.blocked = blocked
        self._rng = rng
        p = self.params
        self.biased = p.noise_model == "biased"
        # the robot's own errors, drawn once: they stay through `reset` (same robot, new place)
        self.speed_scale = 1.0
        self.drift_bias_radps = 0.0
        self.field: MagneticDistortion | None = None
        if self.biased:
            self.speed_scale = 1.0 + float(rng.normal(0.0, p.speed_scale_sigma_frac))
            self.drift_bias_radps = float(rng.normal(0.0, p.heading_drift_radps))
            if p.compass_distortion_rad > 0.0:
                self.field = world_field(int(world_seed), p.compass_distortion_rad,
                                         p.compass_correlation_m)
        self.drift_walk_radps = 0.0  #: the random-walk part of the heading drift now
        self.reset(pose or Pose2D(0.0, 0.0, 0.0))

    @property
    def heading_drift_now_radps(self) -> float:
        """Biased model: the drift a moving robot's turn rate has now (bias + walk)."""
        return self.drift_bias_radps + self.drift_walk_radps

    def reset(self, pose: Pose2D) -> None:
        """Place the robot at `pose`; odometry starts there too, the clock at 0."""
        self._true = pose
        self._odometry = pose
        self._time_s = 0.0

    def restore(self, true_pose: Pose2D, odometry: Pose2D, time_s: float) -> None:
        """Resume a robot where a previous run of its simulation left it."""
        self._true, self._odometry, self._time_s = true_pose, odometry, float(time_s)

    @property
    def true_pose(self) -> Pose2D:
        """Ground truth (for simulation and evaluation only)."""
        return self._true

    @property
    def odometry(self) -> Pose2D:
        """The robot's belief: the integral of its saturated, noise-free commands."""
        return self._odometry

    @property
    def time_s(self) -> float:
        """Simulated time integrated since the last reset [s]."""
        return self._time_s

    def saturate(self, vx_mps: float, vy_mps: float, omega_radps: float) -> Twist:
        """The command clipped to the limits (planar speed norm, |omega|)."""
        p = self.params
        speed = math.hypot(vx_mps, vy_mps)
        scale = p.max_speed_mps / speed if speed > p.max_speed_mps else 1.0
        omega = max(-p.max_omega_radps, min(p.max_omega_radps, omega_radps))
        return Twist(vx_mps * scale, vy_mps * scale, omega)

    def command(
        self, vx_mps: float, vy_mps: float, omega_radps: float, dt_s: float | None = None
    ) -> Twist:
        """Hold a robot-frame velocity command for `dt_s` (default: one control period).

        Returns the saturated command that was applied (what odometry integrates).
        """
        if not all(math.isfinite(v) for v in (vx_mps, vy_mps, omega_radps)):
            raise ValueError(f"non-finite command {(vx_mps, vy_mps, omega_radps)}")
        dt = self.params.control_period_s if dt_s is None else float(dt_s)
        if not dt >= 0.0:
            raise ValueError(f"dt_s must be >= 0, got {dt_s}")
        cmd = self.saturate(vx_mps, vy_mps, omega_radps)
        if self.biased:
            true = integrate_twist(self._true, self._actuate_biased(cmd), dt)
            if self.params.heading_walk_radps_per_sqrt_s > 0.0 and dt > 0.0:
                self.drift_walk_radps += float(self._rng.normal(
                    0.0, self.params.heading_walk_radps_per_sqrt_s * math.sqrt(dt)))
        else:
            true = integrate_twist(self._true, self._actuate(cmd), dt)
        if self.blocked is not None and self.blocked(true) and not self.blocked(self._true):
            self._time_s += dt  # bumped: it stands (and may still back out of the way)
            return Twist(0.0, 0.0, 0.0)
        self._true = true
        self._odometry = integrate_twist(self._odometry, cmd, dt)
        self._time_s += dt
        return cmd

    def _actuate_biased(self, cmd: Twist) -> Twist:
        """Biased model: the robot's speed scale and drift, plus 2 % white per command."""
        if cmd.vx_mps == 0.0 and cmd.vy_mps == 0.0 and cmd.omega_radps == 0.0:
            return cmd
        p = self.params
        speed = math.hypot(cmd.vx_mps, cmd.vy_mps)
        ex, ey, ew = self._rng.standard_normal(3) if p.speed_noise_frac > 0.0 else (0.0,) * 3
        k, scale = p.speed_noise_frac, self.speed_scale
        return Twist(
            scale * cmd.vx_mps + k * speed * ex,
            scale * cmd.vy_mps + k * speed * ey,
            cmd.omega_radps + k * abs(cmd.omega_radps) * ew + self.heading_drift_now_radps,
        )

    def _actuate(self, cmd: Twist) -> Twist:
        """White model: the velocity the wheels really produce for a command."""
        p = self.params
        moving = cmd.vx_mps != 0.0 or cmd.vy_mps != 0.0 or cmd.omega_radps != 0.0
        if not moving or (p.speed_noise_frac == 0.0 and p.heading_drift_radps == 0.0):
            return cmd
        speed = math.hypot(cmd.vx_mps, cmd.vy_mps)
        ex, ey, ew, drift = self._rng.standard_normal(4)
        k = p.speed_noise_frac
        return Twist(
            cmd.vx_mps + k * speed * ex,
            cmd.vy_mps + k * speed * ey,
            cmd.omega_radps + k * abs(cmd.omega_radps) * ew + p.heading_drift_radps * drift,
        )

    def compass_distortion_rad(self) -> float:
        """The magnetic distortion where the robot stands (0 in the white model)."""
        if self.field is None:
            return 0.0
        return self.field.heading_error_rad(self._true.x_m, self._true.y_m)

    def compass_rad(self) -> float:
        """A compass reading: the true heading plus N(0, compass_sigma) and the distortion at
        the robot's position, wrapped to [-pi, pi)."""
        noise = self.compass_distortion_rad()
        if self.params.compass_sigma_rad > 0.0:
            noise += float(self._rng.normal(0.0, self.params.compass_sigma_rad))
        return float(wrap_angle(self._true.theta_rad + noise))
