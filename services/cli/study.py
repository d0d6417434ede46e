"""The study behind `stereonav tune` (docs/tuning.md): objectives, pruning, the resumable Optuna
study, the choice on the Pareto front, the validation beside the defaults and the figures.

Each trial draws a setting from the declared search space (`shared.experiments.search_space`)
and runs `experiments` navigation experiments in every tune world, each experiment one task of
the runner (`services.cli.ray_runner.RayRunner`, or the evaluation's process pool). The first
`prune_worlds` worlds run first: a setting that fails to reach a target there, or whose
residuals are over twice their bounds, is pruned before it costs the other worlds.

Objectives, several at once (the Pareto front is reported): accuracy, as the mean and the p95
residuals in units of their bounds (the worst of |ΔX|, |ΔY|, |Δθ|; ≤ 1 meets the mean bound)
and the reached rate; efficiency, as control steps per approached node and compute seconds per
approached node. The study lives in its storage (an SQLite file: optuna-dashboard reads it; a
run killed and started again resumes it, finished trials are not repeated). The first trial of
a new study is the method's defaults.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import optuna

from services.cli.evaluate import EvalConfig, as_results, evaluate_worlds
from shared.experiments.accuracy_goals import MEAN_BOUNDS, compare, recommended
from shared.experiments.search_space import defaults, method_setting, suggest
from shared.experiments.table1 import summary
from shared.method.topomap import TopologicalMap

#: (name, direction) of every objective, in the order of a trial's values
OBJECTIVES: tuple[tuple[str, str], ...] = (
    ("residual_mean", "minimize"),
    ("residual_p95", "minimize"),
    ("reached_rate", "maximize"),
    ("steps_per_approach", "minimize"),
    ("compute_s_per_approach", "minimize"),
)
#: an early world's mean residual over this many times its bound prunes the setting
PRUNE_RESIDUAL = 2.0


@dataclass(frozen=True)
class TuneConfig:
    tune_worlds: tuple[int, ...]
    validate_worlds: tuple[int, ...]
    trials: int
    experiments: int  #: per world
    profile: str = "paper"
    base_noise: str = "biased"
    seed: int = 0  #: the sampler's, and the start/target pairs'
    storage: str = "sqlite:///stereonav-tune.db"
    study_name: str = "stereonav"
    prune_worlds: int = 1
    min_path_nodes: int = 10
    #: trials run at once (0: as many as the runner's CPUs keep busy on the early worlds)
    parallel_trials: int = 0

    def __post_init__(self) -> None:
        if set(self.tune_worlds) & set(self.validate_worlds):
            raise ValueError("the validation worlds must be worlds the study never sees: "
                             f"{sorted(set(self.tune_worlds) & set(self.validate_worlds))} "
                             "are in both")
        if self.trials < 1 or self.experiments < 1:
            raise ValueError("--trials and --experiments must be at least 1")

    def eval_config(self, worlds: tuple[int, ...], values: dict | None) -> EvalConfig:
        return EvalConfig(worlds, self.experiments, self.profile, seed=self.seed,
                          base_noise=self.base_noise, min_path_nodes=self.min_path_nodes,
                          setting=None if values is None else method_setting(values))


class Runner(Protocol):
    concurrent: bool

    def evaluate(self, config: EvalConfig, maps: dict[int, TopologicalMap],
                 on_result: Callable[[list[dict], int], None] | None = None,
                 progress: bool = True) -> tuple[list[dict], float]: ...


class PoolRunner:
    """The evaluation's own process pool (`--runner pool`): one evaluation at a time."""

    concurrent = False

    def __init__(self, jobs: int) -> None:
        self.jobs = jobs

    def evaluate(self, config: EvalConfig, maps: dict[int, TopologicalMap],
                 on_result: Callable[[list[dict], int], None] | None = None,
                 progress: bool = True) -> tuple[list[dict], float]:
        return evaluate_worlds(replace(config, jobs=self.jobs), maps, on_result=on_result)


def objective_values(raw: list[dict]) -> tuple[float, ...]:
    """A trial's objectives (OBJECTIVES' order) from its experiments' results."""
    s = summary(as_results(raw))
    approaches = [a for r in raw for a in r["approaches"]]
    if not approaches:
        return (math.inf, math.inf, s["reached_rate"], math.inf, math.inf)
    return (max(s[k]["mean"] / b for k, b in MEAN_BOUNDS.items()),
            max(s[k]["p95"] / b for k, b in MEAN_BOUNDS.items()),
            s["reached_rate"],
            sum(a["steps"] for a in approaches) / len(approaches),
            sum(r["wall_s"] for r in raw) / len(approaches))


def prune_reason(raw: list[dict]) -> str | None:
    """Why a setting is not worth the other worlds after these (None: it is)."""
    values = objective_values(raw)
    reached = sum(r["reached"] for r in raw)
    if reached < len(raw):
        return f"reached {reached} of {len(raw)} targets on the early worlds"
    if values[0] > PRUNE_RESIDUAL:
        return f"mean residual {values[0]:.2f}× its bound on the early worlds"
    return None


def open_study(config: TuneConfig) -> optuna.Study:
    """The study in `config.storage`, created (its first trial the defaults) or resumed.

    A heartbeat marks a trial whose process died (a killed run) as failed once the next run
    starts, so it is neither counted as finished nor left running for ever. A study made
    for other worlds, experiments or profile is refused: its trials would not compare."""
    # the heartbeat and the metric names are "experimental" in Optuna since 2.9 and 3.2
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    storage: str | optuna.storages.BaseStorage = config.storage
    if config.storage.startswith(("sqlite:", "postgresql:", "mysql:")):
        storage = optuna.storages.RDBStorage(config.storage, heartbeat_interval=5,
                                             grace_period=20)
    study = optuna.create_study(
        storage=storage, study_name=config.study_name, load_if_exists=True,
        directions=[d for _, d in OBJECTIVES],  # type: ignore[misc]
        sampler=optuna.samplers.TPESampler(seed=config.seed, constant_liar=True))
    what = {"tune_worlds": list(config.tune_worlds), "experiments": config.experiments,
            "profile": config.profile, "base_noise": config.base_noise, "seed": config.seed,
            "min_path_nodes": config.min_path_nodes}
    if not study.trials:
        study.set_metric_names([n for n, _ in OBJECTIVES])
        for k, v in what.items():
            study.set_user_attr(k, v)
        study.enqueue_trial(defaults())
    else:
        had = {k: study.user_attrs.get(k) for k in what}
        if had != what:
            raise ValueError(f"the study {config.study_name!r} in {config.storage} was made "
                             f"for {had}, not {what}: name another --storage or study")
    return study


FINISHED = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)


def finished_trials(study: optuna.Study) -> int:
    return len(study.get_trials(deepcopy=False, states=FINISHED))


def make_objective(config: TuneConfig, runner: Runner, maps: dict[int, TopologicalMap]
                   ) -> Callable[[optuna.Trial], tuple[float, ...]]:
    early = config.tune_worlds[:config.prune_worlds]
    rest = config.tune_worlds[config.prune_worlds:]
    waves = [w for w in (early, rest) if w]

    def objective(trial: optuna.Trial) -> tuple[float, ...]:
        values = suggest(trial)
        raw: list[dict] = []
        for i, worlds in enumerate(waves):
            got, _ = runner.evaluate(config.eval_config(worlds, values), maps, progress=False)
            raw += got
            reason = prune_reason(got) if i < len(waves) - 1 else None
            if reason is not None:
                trial.set_user_attr("pruned", reason)
                raise optuna.TrialPruned(reason)
        trial.set_user_attr("summary", summary(as_results(raw)))
        return objective_values(raw)

    return objective


def choose(study: optuna.Study) -> optuna.trial.FrozenTrial | None:
    """On the Pareto front: the highest reached rate, then the lowest mean residual, then
    the fewest steps per approach."""
    front = [t for t in study.best_trials if t.values is not None]
    if not front:
        return None
    return min(front, key=lambda t: (-t.values[2], t.values[0], t.values[3]))


def validate(config: TuneConfig, runner: Runner, maps: dict[int, TopologicalMap],
             chosen: dict) -> dict:
    """The chosen setting and the defaults on the validation worlds, side by side."""
    runs = {"chosen": chosen, "defaults": None}

    def run(values: dict | None) -> list[dict]:
        return runner.evaluate(config.eval_config(config.validate_worlds, values), maps)[0]

    if runner.concurrent:  # both at once on Ray
        with ThreadPoolExecutor(len(runs)) as pool:
            raw = dict(zip(runs, pool.map(run, runs.values()), strict=True))
    else:  # a process pool forks from the main thread only
        raw = {k: run(v) for k, v in runs.items()}
    stats = {k: summary(as_results(v)) for k, v in raw.items()}
    rows = compare(stats["chosen"], stats["defaults"])
    return {"worlds": list(config.validate_worlds), **stats,
            "objectives": {k: dict(zip((n for n, _ in OBJECTIVES), objective_values(v),
                                       strict=True)) for k, v in raw.items()},
            "goals": rows, "recommended": recommended(rows)}


def trial_doc(t: optuna.trial.FrozenTrial) -> dict:
    return {"number": t.number, "state": t.state.name, "params": t.params,
            "values": t.values, "user_attrs": t.user_attrs,
            "duration_s": t.duration.total_seconds() if t.duration else None}


def write_figures(study: optuna.Study, out_dir: Path) -> list[Path]:
    """The Pareto front (mean residual against steps per approach, the reached rate as
    colour) and the parameters' importances for the mean residual."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    done = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    front = {t.number for t in study.best_trials}
    written = []
    fig, ax = plt.subplots(figsize=(6, 4.5))
    xs = [t.values[3] for t in done]
    ys = [t.values[0] for t in done]
    sc = ax.scatter(xs, ys, c=[t.values[2] for t in done], cmap="viridis", vmin=0, vmax=1,
                    s=[40 if t.number in front else 12 for t in done],
                    edgecolors=["red" if t.number in front else "none" for t in done])
    fig.colorbar(sc, ax=ax, label="reached rate")
    ax.set_xlabel("control steps per approached node")
    ax.set_ylabel("mean residual / its bound (worst axis)")
    ax.set_title(f"{study.study_name}: {len(done)} trials, Pareto front in red")
    path = out_dir / "pareto_front.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    written.append(path)
    try:
        with warnings.catch_warnings():  # its note that low values count as good: they do
            warnings.simplefilter("ignore", UserWarning)
            importances = optuna.importance.get_param_importances(
                study, target=lambda t: t.values[0])
    except (RuntimeError, ValueError):  # too few finished trials to tell
        importances = {}
    if importances:
        names = list(importances)[::-1]
        fig, ax = plt.subplots(figsize=(7, 0.3 * len(names) + 1.2))
        ax.barh(names, [importances[n] for n in names])
        ax.set_xlabel("importance for the mean residual (Optuna's default evaluator)")
        path = out_dir / "param_importances.png"
        fig.savefig(path, dpi=120, bbox_inches="tight")
        plt.close(fig)
        written.append(path)
    return written


def run_study(config: TuneConfig, runner: Runner, maps: dict[int, TopologicalMap],
              concurrency: int) -> optuna.Study:
    """The study, resumed where it stopped, until it holds `config.trials` finished ones."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = open_study(config)
    objective = make_objective(config, runner, maps)
    # the enqueued defaults run alone: on SQLite two threads can pop the same waiting trial
    # (it has no row locks), and the second to finish it fails
    waiting = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.WAITING,))
    first = min(len(waiting), config.trials - finished_trials(study))
    if first > 0:
        study.optimize(objective, n_trials=first, n_jobs=1, catch=(), callbacks=[_report])
    remaining = config.trials - finished_trials(study)
    if remaining > 0:
        study.optimize(objective, n_trials=remaining, n_jobs=max(1, min(concurrency, remaining)),
                       catch=(), callbacks=[_report])
    return study


def _report(study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
    values = ("pruned: " + str(trial.user_attrs.get("pruned")) if trial.values is None
              else ", ".join(f"{n} {v:.3g}" for (n, _), v in zip(OBJECTIVES, trial.values,
                                                                  strict=True)))
    print(f"trial {trial.number}: {values}", flush=True)


