"""Simulation profiles: what a run perturbs, beyond the image noise of `shared.sim.perturbation`.

A profile names a perturbation profile (DESIGN §3), how noisy the base is and who else is
in the scene:

| profile | image perturbations | base noise | moving obstacles |
|---|---|---|---|
| `none` | none | DESIGN §3's | – |
| `paper` | paper | DESIGN §3's | – |
| `double` | double | every term ×2 | – |
| `crowded` | paper | DESIGN §3's | 6 people + the fleet's other robots (DESIGN §7) |

Maps are taught in an empty world under the profile's image perturbations, so `crowded`
uses `paper`'s maps (`map_profile`).
"""

from __future__ import annotations

from dataclasses import dataclass

from shared.sim.base import BaseParams
from shared.sim.crowd import N_PEOPLE
from shared.sim.perturbation import PROFILE_NAMES, PerturbationProfile
from shared.sim.perturbation import profile as perturbation_profile

SIM_PROFILE_NAMES: tuple[str, ...] = (*PROFILE_NAMES, "crowded")


@dataclass(frozen=True)
class SimProfile:
    name: str
    perturbation: PerturbationProfile
    #: people walking through the scenes (0: an empty world)
    people: int = 0
    #: whether the fleet's other robots are rendered into a robot's scenes
    robots_visible: bool = False

    @property
    def map_profile(self) -> str:
        """The profile the maps of this profile are built with (taught with nobody there)."""
        return self.perturbation.name

    def base_params(self, noise_model: str = "biased") -> BaseParams:
        return BaseParams.for_profile(self.perturbation.name, noise_model)


def sim_profile(name: str = "paper") -> SimProfile:
    """The named simulation profile (see the module docstring); ValueError for others."""
    if name == "crowded":
        return SimProfile(name, perturbation_profile("paper"), people=N_PEOPLE,
                          robots_visible=True)
    if name not in PROFILE_NAMES:
        raise ValueError(f"unknown profile {name!r}: expected one of {', '.join(SIM_PROFILE_NAMES)}")
    return SimProfile(name, perturbation_profile(name))
