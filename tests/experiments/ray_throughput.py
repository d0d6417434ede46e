"""The Ray runner's throughput against the process pool on the same tasks, in one run
(issue #27: goal ≥ 0.9× on one machine). Not a test: a measurement, printed as JSON.

    python -m tests.experiments.ray_throughput --worlds 0-1 --experiments 4 --jobs 2 --tiny

`--tiny` runs one-hop experiments on the three-node maps of the tests (a few seconds a task, so
Ray's per-task cost shows most); without it, the worlds' real maps and 10-node pairs. The pool
runs first, then Ray (its start-up timed apart), each on the same tasks.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--worlds", default="0-1")
    ap.add_argument("--experiments", type=int, default=4)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--tiny", action="store_true")
    args = ap.parse_args()
    from shared.experiments.table1 import parse_world_seeds

    worlds = tuple(parse_world_seeds(args.worlds))
    if args.tiny:
        from tests.experiments.tiny_maps import write_tiny_cache

        cache = write_tiny_cache(Path(tempfile.mkdtemp(prefix="tiny-maps")), worlds)
        os.environ["STEREONAV_CACHE_DIR"] = str(cache)
    from services.cli.evaluate import EvalConfig, evaluate_worlds, load_maps
    from services.cli.ray_runner import RayRunner

    config = EvalConfig(worlds, args.experiments, jobs=args.jobs,
                        min_path_nodes=2 if args.tiny else 10)
    maps = load_maps(config)
    load_before = os.getloadavg()
    pool, pool_s = evaluate_worlds(config, maps)
    t0 = time.perf_counter()
    with RayRunner(num_cpus=args.jobs) as runner:
        start_s = time.perf_counter() - t0
        on_ray, ray_s = runner.evaluate(config, maps)
    tasks = len(pool)
    print(json.dumps({
        "tasks": tasks, "jobs": args.jobs, "worlds": list(worlds), "tiny": args.tiny,
        "pool_wall_s": pool_s, "ray_wall_s": ray_s, "ray_start_s": start_s,
        "pool_tasks_per_s": tasks / pool_s, "ray_tasks_per_s": tasks / ray_s,
        "ray_over_pool": pool_s / ray_s, "ray_over_pool_with_start": pool_s / (ray_s + start_s),
        "task_s_pool": sum(r["wall_s"] for r in pool) / tasks,
        "task_s_ray": sum(r["wall_s"] for r in on_ray) / tasks,
        "load_avg_before": list(load_before), "load_avg_after": list(os.getloadavg()),
    }, indent=1))


if __name__ == "__main__":
    main()
