"""Evaluation tasks on Ray (docs/tuning.md): one Ray task per (world, experiment, setting).

A local Ray starts in this process by default (`ray.init(num_cpus=...)`: nothing to start
beyond `make`); an address joins a running cluster (`ray start --head` on one host,
`ray start --address HEAD:PORT` on the others). Each world's map is put into the object store
once and every task of that world takes the reference: a worker deserialises a map once and
keeps it while tasks of that world come its way, and no worker builds a map. A task whose
worker dies (killed, out of memory, its node lost) is run again by Ray, up to `max_retries`
times; nothing else is lost. A task that raises is not retried: the same seeds would raise
again, and the error names the task.

Results are the process pool's (`services.cli.evaluate.evaluate_worlds`): the same
`run_task`, the same seeds, dicts in task order.
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable

import ray
from tqdm import tqdm

from services.cli.evaluate import EvalConfig, experiment_tasks, run_task
from shared.method.topomap import TopologicalMap
from shared.sim.world import World, generate_world

#: the map a worker deserialised last, per world: (object id, map)
_WORKER_MAPS: dict[int, tuple[str, TopologicalMap]] = {}


@functools.lru_cache(maxsize=4)
def _world(world_seed: int) -> World:
    return generate_world(world_seed)


def _map(world_seed: int, ref: ray.ObjectRef) -> TopologicalMap:
    held = _WORKER_MAPS.get(world_seed)
    if held is None or held[0] != ref.hex():
        _WORKER_MAPS[world_seed] = (ref.hex(), ray.get(ref))
    return _WORKER_MAPS[world_seed][1]


def evaluation_task(config: EvalConfig, world_seed: int, map_ref: list[ray.ObjectRef],
                    k: int, start: int, target: int) -> dict:
    """One experiment on a Ray worker. The map's reference comes wrapped in a list, so that
    Ray hands over the reference rather than a fresh copy of the map per task."""
    return run_task(config, _world(world_seed), _map(world_seed, map_ref[0]), k, start,
                    target, world_seed)


class RayRunner:
    """Runs evaluations as Ray tasks, on a local Ray (address None) or a cluster."""

    #: several evaluations may run at once, from threads (a study's parallel trials)
    concurrent = True

    def __init__(self, address: str | None = None, *, num_cpus: int | None = None,
                 max_retries: int = 3) -> None:
        #: this runner started Ray (and `shutdown` stops it); else it joined the caller's
        self.started = not ray.is_initialized()
        if self.started:
            # one BLAS thread per task: the tasks are the parallelism
            env = {"env_vars": {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}}
            if address is None:
                ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False,
                         runtime_env=env)
            else:
                ray.init(address=address, log_to_driver=False, runtime_env=env)
        self._task = ray.remote(max_retries=max_retries, retry_exceptions=False)(
            evaluation_task)
        self._maps: dict[tuple[int, int], ray.ObjectRef] = {}

    @property
    def cpus(self) -> int:
        """The CPUs the cluster offers (a study's concurrency can follow it)."""
        return int(ray.cluster_resources().get("CPU", 1))

    def map_ref(self, world_seed: int, tmap: TopologicalMap) -> ray.ObjectRef:
        """The object-store copy of a world's map, put once per map object."""
        key = (world_seed, id(tmap))
        if key not in self._maps:
            self._maps[key] = ray.put(tmap)
        return self._maps[key]

    def evaluate(self, config: EvalConfig, maps: dict[int, TopologicalMap],
                 on_result: Callable[[list[dict], int], None] | None = None,
                 progress: bool = True) -> tuple[list[dict], float]:
        """As `evaluate_worlds`: the results in task order and the wall seconds."""
        tasks = experiment_tasks(config, maps)
        t0 = time.perf_counter()
        pending = {self._task.remote(config, ws, [self.map_ref(ws, maps[ws])], k, s, t): i
                   for i, (ws, k, s, t) in enumerate(tasks)}
        raw: list[dict | None] = [None] * len(tasks)
        bar = tqdm(total=len(tasks), desc=f"eval on Ray ({config.profile})", unit="experiment",
                   file=sys.stderr, disable=not progress)
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    raw[pending.pop(ref)] = ray.get(ref)
                    bar.update(1)
                if on_result is not None:
                    on_result([r for r in raw if r is not None], len(tasks))
        except BaseException:
            for ref in pending:  # a failure (or Ctrl-C) leaves no task running for nobody
                ray.cancel(ref, force=True)
            raise
        finally:
            bar.close()
        return [r for r in raw if r is not None], time.perf_counter() - t0

    @property
    def nodes(self) -> int:
        """The cluster's live nodes."""
        return sum(1 for n in ray.nodes() if n.get("Alive"))

    def shutdown(self) -> None:
        """Disconnect (and stop the local Ray this runner started)."""
        ray.shutdown()

    def __enter__(self) -> RayRunner:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.started:
            self.shutdown()
