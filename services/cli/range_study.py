"""`stereonav eval --range-study`: the recognition's working range (issue #23 item 4;
`shared.experiments.range_study`), per distance behind a node, on sampled views of each world.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import time
from pathlib import Path

import numpy as np

from shared.experiments.range_study import (
    DISTANCES_M,
    as_dicts,
    sample_views,
    study_view,
    summarise,
)
from shared.experiments.search_space import MethodSetting
from shared.method.local_navigation import LocalNavigator
from shared.sim.mapbuild import load_or_build
from shared.sim.perturbation import DetectorNoise
from shared.sim.profiles import sim_profile
from shared.sim.world import generate_world


def run(seeds: list[int], profile: str, views_per_world: int, seed: int,
        setting: MethodSetting | None = None) -> tuple[list, list[dict]]:
    """The placements of every sampled view of every world under `setting` (default: the
    method's defaults), and the per-distance summary."""
    sim = sim_profile(profile)
    setting = setting or MethodSetting()
    placements = []
    for ws in seeds:
        world, tmap = generate_world(ws), load_or_build(ws, profile)
        views = sample_views(tmap, views_per_world, np.random.default_rng([seed, ws, 11]))
        for node, view in views:
            navigator = functools.partial(
                LocalNavigator, rng=np.random.default_rng([seed, ws, node, view, 6]),
                line_noise=DetectorNoise(sim.perturbation), params=setting.navigator,
                database_params=setting.database, recognition_params=setting.recognition)
            placements += study_view(tmap, world, node, view, sim.perturbation, navigator,
                                     seed=seed * 1000 + ws)
    return placements, summarise(placements)


def table(rows: list[dict]) -> str:
    head = (f"{'behind (m)':>10} {'looks':>6} {'trusted':>8} {'|scale err| med':>16} "
            f"{'p95':>7} {'≤5 % & trusted':>15} {'z/(z+d) spread':>15}")
    lines = [head]
    for r in rows:
        def pct(v: float) -> str:
            return "   -" if math.isnan(v) else f"{100 * v:5.1f} %"
        lines.append(f"{r['distance_m']:>10.2f} {r['placements']:>6} {pct(r['trusted_fraction']):>8} "
                     f"{pct(r['scale_error_median']):>16} {pct(r['scale_error_p95']):>7} "
                     f"{pct(r['within_tolerance_fraction']):>15} "
                     f"{pct(r['depth_ratio_spread_median']):>15}")
    return "\n".join(lines)


def main(args: argparse.Namespace, seeds: list[int]) -> int:
    t0 = time.perf_counter()
    placements, rows = run(seeds, args.profile, args.views_per_world, args.seed)
    wall = time.perf_counter() - t0
    print(f"range study — worlds {seeds}, profile {args.profile}, "
          f"{args.views_per_world} views a world, {wall:.0f} s")
    print(table(rows))
    if args.json:
        body = {"command": args.command_line, "world_seeds": seeds, "profile": args.profile,
                "views_per_world": args.views_per_world, "distances_m": list(DISTANCES_M),
                "wall_s": wall, "summary": rows, "placements": as_dicts(placements)}
        Path(args.json).write_text(json.dumps(body, indent=1))
        print(f"wrote {args.json}")
    return 0
