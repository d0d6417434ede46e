"""`stereonav tune`: the paper's Monte-Carlo optimisation, an Optuna study over Ray (docs/tuning.md).

The study runs on the tune worlds (`services.cli.study`); then once, on validation worlds the
study never saw, the chosen setting (on the Pareto front: every target reached, then the lowest
mean residual) runs beside the defaults and each accuracy goal is compared side by side. The
command says whether the setting may become the default (no worse on every goal); it edits no
default. The study's own modules are imported when the command runs, not when the CLI starts.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from contextlib import ExitStack
from dataclasses import asdict
from pathlib import Path

from services.cli import extras


def _json_safe(obj):
    """NaN and infinities as null: the file is standard JSON."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    return obj


def cmd_tune(args: argparse.Namespace) -> int:
    extras.require("tune", "stereonav tune")
    from services.cli.evaluate import EvalConfig, load_maps
    from services.cli.study import (
        OBJECTIVES,
        PoolRunner,
        Runner,
        TuneConfig,
        choose,
        finished_trials,
        run_study,
        trial_doc,
        validate,
        write_figures,
    )
    from shared.experiments.search_space import SEARCH_SPACE
    from shared.experiments.table1 import parse_world_seeds

    config = TuneConfig(
        tuple(parse_world_seeds(args.tune_worlds)), tuple(parse_world_seeds(args.validate_worlds)),
        args.trials, args.experiments, args.profile, base_noise=args.base_noise, seed=args.seed,
        storage=args.storage, study_name=args.study_name, prune_worlds=args.prune_worlds,
        min_path_nodes=args.min_path_nodes, parallel_trials=args.parallel_trials)
    t0 = time.perf_counter()
    load_before = os.getloadavg()
    maps = load_maps(EvalConfig(config.tune_worlds + config.validate_worlds, 1, config.profile))
    with ExitStack() as stack:
        runner: Runner
        if args.runner == "ray" or args.ray_address:
            from services.cli.ray_runner import RayRunner

            ray_runner = stack.enter_context(RayRunner(args.ray_address, num_cpus=args.jobs))
            per_trial = len(config.tune_worlds[:config.prune_worlds]) * config.experiments
            concurrency = config.parallel_trials or max(1, ray_runner.cpus // per_trial)
            runner, cluster = ray_runner, {"nodes": ray_runner.nodes, "cpus": ray_runner.cpus}
        else:
            if config.parallel_trials > 1:
                raise ValueError("--runner pool runs one trial at a time: use --runner ray")
            runner, concurrency, cluster = PoolRunner(args.jobs), 1, None
        study = run_study(config, runner, maps, concurrency)
        chosen = choose(study)
        doc: dict = {
            "command": args.command_line, "config": asdict(config), "runner": args.runner,
            "ray_address": args.ray_address, "ray_cluster": cluster,
            "parallel_trials": concurrency,
            "objectives": [{"name": n, "direction": d} for n, d in OBJECTIVES],
            "search_space": [asdict(p) for p in SEARCH_SPACE],
            "trials": [trial_doc(t) for t in study.trials],
            "finished_trials": finished_trials(study),
            "pareto_front": [t.number for t in study.best_trials],
            "chosen": None if chosen is None else {"trial": chosen.number,
                                                   "params": chosen.params},
        }
        if chosen is None:
            print("no trial completed: nothing to validate")
        else:
            print(f"\nchosen: trial {chosen.number} of the Pareto front "
                  f"({len(doc['pareto_front'])} trials); validating on worlds "
                  f"{args.validate_worlds} beside the defaults")
            doc["validation"] = validate(config, runner, maps, chosen.params)
            _print_validation(doc["validation"])
    doc["wall_s"] = time.perf_counter() - t0
    doc["load_avg_before"], doc["load_avg_after"] = list(load_before), list(os.getloadavg())
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.json.with_name(f".{args.json.name}.tmp")
        tmp.write_text(json.dumps(_json_safe(doc), indent=1, allow_nan=False))
        os.replace(tmp, args.json)
        print(f"wrote {args.json}")
    if args.png:
        for path in write_figures(study, args.png):
            print(f"wrote {path}")
    return 0


def _print_validation(v: dict) -> None:
    print(f"{'goal':<34}{'chosen':>10}{'defaults':>10}   no worse")
    for row in v["goals"]:
        print(f"{row['goal']:<34}{_num(row['chosen']):>10}{_num(row['defaults']):>10}   "
              f"{'yes' if row['no_worse'] else 'NO'}")
    print("recommended as the default: " + ("yes" if v["recommended"] else
          "no (worse than the defaults on a goal above)"))


def _num(v: float) -> str:
    return f"{v:.3f}" if math.isfinite(v) else "-"


def add_parser(sub, profiles: tuple[str, ...], noise_models: tuple[str, ...]) -> None:
    """`stereonav tune` and its options."""
    t = sub.add_parser("tune", help="Monte-Carlo optimisation of the method's parameters "
                       "(an Optuna study on Ray), validated on held-out worlds")
    t.add_argument("--tune-worlds", default="0-9", help="worlds the study runs on (0-9)")
    t.add_argument("--validate-worlds", default="10-14",
                   help="held-out worlds the chosen setting is validated on (10-14)")
    t.add_argument("--trials", type=int, default=200, help="finished trials the study holds")
    t.add_argument("--experiments", type=int, default=2, help="start/target pairs per world")
    t.add_argument("--profile", default="paper", choices=profiles)
    t.add_argument("--base-noise", default="biased", choices=noise_models)
    t.add_argument("--seed", type=int, default=0, help="the sampler's and the pairs' seed")
    t.add_argument("--storage", default="sqlite:///stereonav-tune.db",
                   help="the study's database URL (an SQLite file resumes after a kill)")
    t.add_argument("--study-name", default="stereonav")
    t.add_argument("--prune-worlds", type=int, default=1,
                   help="the first N tune worlds run first; a setting failing them is pruned")
    t.add_argument("--min-path-nodes", type=int, default=10,
                   help="the shortest A* path (nodes) of a start/target pair")
    t.add_argument("--runner", default="ray", choices=("ray", "pool"),
                   help="Ray tasks (default), or the evaluation's process pool")
    t.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="a running Ray cluster (HEAD:PORT); default: a local Ray in process")
    t.add_argument("--jobs", type=int, default=2,
                   help="CPUs of the local Ray (or the pool's processes)")
    t.add_argument("--parallel-trials", type=int, default=0,
                   help="trials at once (0: as many as keep the Ray CPUs busy)")
    t.add_argument("--json", type=Path, default=None)
    t.add_argument("--png", type=Path, default=None, metavar="DIR",
                   help="a folder for the Pareto front and parameter importances")
    t.set_defaults(func=cmd_tune)
