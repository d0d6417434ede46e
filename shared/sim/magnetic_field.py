"""Indoor magnetic distortion of the compass (DESIGN §3, "base noise").

Steel in walls, desks and cable runs bends the earth's field indoors, so a compass reads a
heading error that depends on where the robot stands, not when: a smooth field over the floor.
It is modelled as a stationary Gaussian random field (squared-exponential correlation
exp(-r² / 2ℓ²), ℓ = `correlation_m`) by random Fourier features: the sum of `n_waves` cosines
with wave vectors drawn from N(0, 1/ℓ²) and uniform phases. The draw is seeded with the world
(one world, one field, whichever robot reads it) and scaled so that its RMS over the floor
rectangle is exactly `amplitude_rad`: a finite sum of waves has a random variance of its own,
and the stated amplitude is what the tests measure.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np


class MagneticDistortion:
    """The compass's heading error [rad] as a smooth function of the floor position."""

    def __init__(
        self,
        seed: int,
        *,
        amplitude_rad: float = math.radians(1.0),
        correlation_m: float = 3.0,
        bounds_m: tuple[float, float] = (20.0, 15.0),
        n_waves: int = 64,
    ) -> None:
        if not correlation_m > 0.0:
            raise ValueError(f"correlation_m must be > 0, got {correlation_m}")
        if amplitude_rad < 0.0:
            raise ValueError(f"amplitude_rad must be >= 0, got {amplitude_rad}")
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 77])
        self.amplitude_rad = float(amplitude_rad)
        self.correlation_m = float(correlation_m)
        self._k = rng.normal(0.0, 1.0 / correlation_m, size=(n_waves, 2))  # wave vectors [1/m]
        self._phase = rng.uniform(0.0, 2.0 * math.pi, size=n_waves)
        self._gain = 1.0
        # normalise to the stated RMS over the floor (a 0.25 m grid over the bounds: ℓ is 12 cells)
        gx, gy = np.meshgrid(np.arange(0.0, bounds_m[0], 0.25), np.arange(0.0, bounds_m[1], 0.25))
        raw = self.at(np.stack([gx.ravel(), gy.ravel()], axis=1))
        rms = float(np.sqrt(np.mean(raw**2)))
        self._gain = amplitude_rad / rms if rms > 0.0 else 0.0

    def at(self, xy_m: np.ndarray | tuple[float, float]) -> np.ndarray:
        """The heading error [rad] at (..., 2) floor points (a scalar array for one point)."""
        p = np.asarray(xy_m, dtype=np.float64)
        waves = np.cos(p @ self._k.T + self._phase)  # (..., n_waves)
        return self._gain * math.sqrt(2.0 / len(self._phase)) * waves.sum(axis=-1)

    def heading_error_rad(self, x_m: float, y_m: float) -> float:
        return float(self.at((x_m, y_m)))


@lru_cache(maxsize=32)
def world_field(seed: int, amplitude_rad: float, correlation_m: float) -> MagneticDistortion:
    """The (read-only) field of a world, built once per process: every robot of the world
    reads the same one, and building it costs a floor-wide normalisation."""
    return MagneticDistortion(seed, amplitude_rad=amplitude_rad, correlation_m=correlation_m)
