"""The `stereonav` command line: thin argument parsing over the library and services.

Exit status, the same for every command and service (:mod:`services.common.entry`): 0 done,
1 a failure while running (the system did not come up, the bus is unreachable), 2 a usage or
configuration error (bad arguments, settings or input files), 130 interrupted by Ctrl-C."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

from tqdm import tqdm

from services.cli import extras, tune
from services.common.entry import EXIT_CONFIG, EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK
from services.common.settings import LOG_FORMATS, LOG_LEVELS
from services.common.version import package_version
from shared.method.compass_dead_reckoning import HEADING_REFERENCES
from shared.sim.base import NOISE_MODELS
from shared.sim.profiles import SIM_PROFILE_NAMES


def _progress_bar(desc: str, total: int | None = None):
    bar = tqdm(total=total, desc=desc, unit="node", file=sys.stderr, dynamic_ncols=True)

    def update(done: int, total_: int) -> None:
        bar.total = total_
        bar.n = done
        bar.refresh()

    return bar, update


def cmd_map_build(args: argparse.Namespace) -> int:
    from shared.method.teaching import ExplorationParams
    from shared.sim.mapbuild import build_map, save_built

    bar, update = _progress_bar("exploring")
    with bar:
        tmap = build_map(args.world_seed, args.profile, base_noise=args.base_noise,
                         params=ExplorationParams(heading_reference=args.heading_reference),
                         jobs=args.jobs, progress=update, sensor=args.sensor)
    save_built(tmap, args.out)
    s = tmap.summary()
    print(f"wrote {args.out}: {s['nodes']} nodes × {s['models_per_node']} models, "
          f"{s['edges']} edges, world of {s['segments']} segments")
    return 0


def cmd_map_info(args: argparse.Namespace) -> int:
    from shared.method.topomap import load_map

    s = load_map(args.path).summary()
    if args.json:
        print(json.dumps(s, indent=2))
    else:
        for k, v in s.items():
            print(f"{k:>22}: {v}")
    return 0


def cmd_map_show(args: argparse.Namespace) -> int:
    from services.cli.figures import draw_map
    from shared.method.topomap import load_map
    from shared.sim.world import generate_world

    tmap = load_map(args.path)
    world = generate_world(int(tmap.meta.get("world_seed", 0)))
    draw_map(tmap, world, args.png)
    print(f"wrote {args.png}")
    return 0


def cmd_map_path(args: argparse.Namespace) -> int:
    import json

    from shared.sim.exploration import exploration_path
    from shared.sim.world import generate_world

    # the simulated world's predefined path, for a teach job's request (a robot is told it)
    path = exploration_path(generate_world(args.world_seed))
    print(json.dumps([[round(float(x), 4), round(float(y), 4)] for x, y in path]))
    return 0


def cmd_map_check(args: argparse.Namespace) -> int:
    from services.cli.map_check import check_map, report, write_json
    from shared.method.teaching import ExplorationParams
    from shared.sim.capture_truth import has_truth, truth_path
    from shared.sim.mapbuild import load_or_build

    bar, update = _progress_bar("map (built once, then cached)")
    with bar:
        tmap = load_or_build(args.world_seed, args.profile, map_path=args.map,
                             base_noise=args.base_noise,
                             params=ExplorationParams(heading_reference=args.heading_reference),
                             progress=update)
    if not has_truth(tmap):
        print(f"error: {args.map} has no truth sidecar ({truth_path(args.map).name}): only a map "
              "the simulator built can be checked against its truth", file=sys.stderr)
        return 2
    check = check_map(tmap)
    h, n = check.hop_error_cm, check.node_error_m
    print(f"world {args.world_seed}, profile {args.profile}: {check.nodes} nodes, "
          f"{check.edges_directed} directed edges\n"
          f"  hop error  (cm): median {h.median:.1f}, p95 {h.p95:.1f}, max {h.max:.1f} "
          f"(edge {check.worst_edge})\n"
          f"  node error (m):  median {n.median:.2f}, p95 {n.p95:.2f}, max {n.max:.2f}")
    if args.json:
        write_json(args.json, report(check, tmap, args.command_line))
        print(f"wrote {args.json}")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    import os

    from services.cli.evaluate import (
        EvalConfig,
        as_results,
        evaluate_worlds,
        load_maps,
        write_figures,
        write_json,
    )
    from shared.experiments.table1 import parse_world_seeds, summary, summary_table, table

    seeds = (parse_world_seeds(args.world_seeds) if args.world_seeds is not None
             else [args.world_seed])
    if args.range_study:
        from services.cli import range_study

        return range_study.main(args, seeds)
    config = EvalConfig(tuple(seeds), args.experiments, args.profile, seed=args.seed,
                        jobs=args.jobs, paper_mode=args.paper_mode, base_noise=args.base_noise,
                        mcap_dir=args.mcap, mcap_ros2=_ros2_schemas(args, args.mcap, "--mcap"),
                        min_path_nodes=args.min_path_nodes, sensor=args.sensor)
    if args.mcap:
        args.mcap.mkdir(parents=True, exist_ok=True)
    from shared.sim.mapbuild import cached_map_path

    # how much of the wall time is building maps: a cold cache costs ~10 s a world
    built = [] if args.map else [ws for ws in seeds
                                 if not cached_map_path(ws, args.profile, args.base_noise,
                                                        sensor=args.sensor).exists()]
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    bar, update = _progress_bar("maps (built once, then cached)")
    with bar:
        maps = load_maps(config, map_path=args.map, progress=update)
    maps_s = time.perf_counter() - t0

    def meta(planned: int, finished: int) -> dict:
        doc = {"world_seeds": seeds, "profile": args.profile, "paper_mode": args.paper_mode,
               "sensor": args.sensor,
               "base_noise": args.base_noise, "seed": args.seed, "jobs": args.jobs,
               "wall_s": time.perf_counter() - t0, "maps_s": maps_s, "maps_built": built,
               "load_avg_before": list(load_before),
               "load_avg_after": list(os.getloadavg()),
               "command": args.command_line,
               # a long run stopped early keeps what finished: `complete` false until the
               # last, and the longest experiments run first, so a partial file is no sample
               "complete": finished == planned, "experiments_planned": planned}
        if len(seeds) == 1:
            doc["world_seed"] = seeds[0]
        return doc

    def keep(finished: list[dict], planned: int) -> None:
        if args.json and len(finished) < planned:
            write_json(args.json, finished, meta(planned, len(finished)))

    if args.runner == "ray" or args.ray_address:
        extras.require("tune", "eval --runner ray")
        from services.cli.ray_runner import RayRunner

        with RayRunner(args.ray_address, num_cpus=args.jobs) as ray_runner:
            raw, _ = ray_runner.evaluate(config, maps, on_result=keep)
    else:
        raw, _ = evaluate_worlds(config, maps, map_path=args.map, on_result=keep)
    wall_s = time.perf_counter() - t0
    mode = ", paper mode" if args.paper_mode else ""
    for ws in seeds:
        mine = as_results([r for r in raw if r["world_seed"] == ws])
        print(f"\nTable 1 — world seed {ws}, profile {args.profile}{mode}, "
              f"{len(mine)} experiments")
        print(table(mine))
    results = as_results(raw)
    stats = summary(results)
    label = f"{args.profile}{' paper-mode' if args.paper_mode else ''}"
    print(f"\n{len(seeds)} world(s), {len(results)} experiments, {wall_s:.0f} s wall "
          f"(maps included: {maps_s:.0f} s, {len(built)} built), base noise "
          f"{args.base_noise}, {args.jobs} jobs")
    print(summary_table([(label, stats, wall_s)]))
    if args.json:
        write_json(args.json, raw, {**meta(len(raw), len(raw)), "wall_s": wall_s})
        print(f"wrote {args.json}")
    if args.mcap:
        print(f"wrote {len(results)} recordings into {args.mcap}")
    if args.png:
        first = [r for r, d in zip(results, raw, strict=True) if d["world_seed"] == seeds[0]]
        for path in write_figures(args.png, maps[seeds[0]], seeds[0], args.profile, first,
                                  args.seed):
            print(f"wrote {path}")
    return 0 if all(r.reached for r in results) else 1


def cmd_fleet_eval(args: argparse.Namespace) -> int:
    """The fleet on one map, kinematically (shared.experiments.fleet): with traffic control,
    and with it off (``--compare``) for the conflicts it prevents."""
    import json

    from shared.experiments.fleet import FleetConfig, run_fleet
    from shared.method.topomap import load_map
    from shared.sim.capture_truth import attach_truth, load_truth
    from shared.sim.mapbuild import load_or_build

    # the fleet is simulated: the map's true capture poses from its truth sidecar
    tmap = (attach_truth(load_map(args.map), load_truth(args.map)) if args.map
            else load_or_build(args.world_seed, args.profile))
    runs = [True, False] if args.compare else [not args.no_traffic]
    results = []
    for traffic in runs:
        config = FleetConfig(robots=args.robots, goals=args.goals, traffic=traffic,
                             speed_mps=args.speed, wait_bound_s=args.wait_bound,
                             seed=args.seed, parking=not args.no_parking)
        result = {"world_seed": args.world_seed, "profile": args.profile,
                  **run_fleet(tmap, config)}
        results.append(result)
        print(f"traffic control {'on ' if traffic else 'off'}: {result['succeeded']}/"
              f"{result['goals']} goals, {result['collisions']} collisions, "
              f"{result['node_conflicts']} node conflicts, {result['deadlocks']} deadlocks "
              f"({result['unresolved_deadlocks']} unresolved), wait mean "
              f"{result['wait_s']['mean']:.1f} s p95 {result['wait_s']['p95']:.1f} s, "
              f"{result['throughput_goals_per_min']:.2f} goals/min, {result['parks']} parks, "
              f"{result['yields']} yields")
    if args.json:
        args.json.write_text(json.dumps(results[0] if len(results) == 1 else
                                        {"on": results[0], "off": results[1]}, indent=2))
    return 0


def cmd_localize_eval(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from services.cli.localize_eval import LocalizeEvalConfig, evaluate, write_json
    from shared.method.relocalisation import RelocalisationParams

    params = RelocalisationParams(confirm_views=args.confirm_views, shortlist=args.shortlist,
                                  retries=args.retries,
                                  margin_over_trust=not args.margin_over_floor)
    if args.probe_steps is not None:
        params = replace(params, probe_steps=args.probe_steps)
    if args.looks_after_miss is not None:
        params = replace(params, looks_after_miss=args.looks_after_miss)
    if args.no_probe_far:
        params = replace(params, probe_far=False)
    config = LocalizeEvalConfig(args.world_seed, args.trials, args.profile, seed=args.seed,
                                jobs=args.jobs, map_path=args.map, params=params,
                                sensor=args.sensor)

    def progress(r: dict) -> None:
        print(f"trial from node {r['start_node']:>2}: {r['outcome']:<7} node {r['node']} "
              f"confidence {r['confidence']:.2f}, {r['compute_s']:.1f} s", flush=True)

    doc = evaluate(config, progress)
    print(f"\n{doc['trials']} trials, world {args.world_seed}, profile {args.profile}: "
          f"correct {doc['correct_rate']:.3f}, lost {doc['lost_rate']:.3f}, "
          f"wrong {doc['wrong_rate']:.3f}, first look {doc['first_look_rate']:.3f}; "
          f"compute median {doc['median_s']:.2f} s "
          f"(p95 {doc['p95_s']:.2f} s) a trial; {doc['wall_s']:.0f} s wall, load "
          f"{doc['load_avg_before'][0]:.1f} -> {doc['load_avg_after'][0]:.1f}")
    if args.json:
        write_json(args.json, doc, args.command_line)
        print(f"wrote {args.json}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from services.cli.bench.run import run_benchmarks

    figures = run_benchmarks(args.world_seed, quick=args.quick)
    text = json.dumps(figures, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text)
    return 0


def _system_config(args: argparse.Namespace):
    from services.cli.launcher import SystemConfig
    from services.common.config import CONFIG_ENV, SERVICES, resolve

    extra_env = {}
    if args.config is not None:  # checked here: a bad file stops `up` before anything starts
        extra_env[CONFIG_ENV] = str(args.config.resolve())
        for service in SERVICES:
            resolve(service, extra_env)
    return SystemConfig(extra_env=extra_env, workers=args.workers, robots=args.robots, clock=args.clock,
                        port=args.port, zenoh_listen=args.zenoh_listen,
                        zenoh_connect=args.zenoh_connect, secure_bus=args.secure_bus,
                        map_path=str(args.map) if args.map else None,
                        world_seed=args.world_seed, profile=args.profile,
                        base_noise=args.base_noise, sensor=args.sensor, log_dir=args.log_dir,
                        state_dir=args.state_dir, reset_state=args.reset_state,
                        foxglove_port=args.foxglove,
                        record_path=str(args.record) if args.record else None,
                        record_ros2=_ros2_schemas(args, args.record, "--record"),
                        start_unknown=args.start_unknown,
                        ros_domain=_ros_domain(args), ros_camera=_ros_camera(args),
                        log_level=args.log_level,
                        log_format=args.log_format)


def _ros2_schemas(args: argparse.Namespace, recording: object, option: str) -> bool:
    """``--ros2-schemas``, which needs a recording to write the twin of."""
    if args.ros2_schemas and not recording:
        raise SystemExit(f"stereonav: --ros2-schemas needs {option}: it writes the ROS 2 twin "
                         "of a recording")
    return bool(args.ros2_schemas)


def _ros_camera(args: argparse.Namespace) -> tuple[str, ...]:
    """The robots whose camera is a ROS 2 one: the bridge brings it, their front end reads it."""
    if args.ros_camera and not (args.ros2 and args.sensor == "images"):
        raise SystemExit("stereonav: --ros-camera needs --ros2 (the bridge brings the camera) "
                         "and --sensor images (a front end makes the scenes)")
    robots = [f"robot-{k + 1}" for k in range(args.robots)]
    unknown = sorted(set(args.ros_camera) - set(robots))
    if unknown:
        raise SystemExit(f"stereonav: --ros-camera {', '.join(unknown)}: this system's robots "
                         f"are {', '.join(robots)}")
    return tuple(dict.fromkeys(args.ros_camera))


def _ros_domain(args: argparse.Namespace) -> int | None:
    """The ros2 bridge's ROS domain (None: no bridge); it has no role on a secure bus."""
    if not args.ros2:
        return None
    if args.secure_bus:
        raise SystemExit("stereonav: --ros2 cannot join a --secure-bus: the bridge has no "
                         "role in the bus's access control (ROS keys are outside stereonav/)")
    if args.ros_domain is not None:
        return args.ros_domain
    try:
        return _domain_id(os.environ.get("ROS_DOMAIN_ID", "").strip() or "0")
    except argparse.ArgumentTypeError as e:
        raise SystemExit(f"stereonav: ROS_DOMAIN_ID={e}") from None


def _start_system(args: argparse.Namespace):
    from services.cli.launcher import ROUTER, LocalSystem, prepare_map

    config = _system_config(args)
    if config.record_path and Path(config.record_path).exists():
        raise FileExistsError(f"{config.record_path} exists: choose another recording file")
    if config.record_path and config.record_ros2:
        from services.viz.ros2_recording import ros2_path

        if ros2_path(config.record_path).exists():
            raise FileExistsError(f"{ros2_path(config.record_path)} exists: choose another "
                                  "recording file")
    bar, update = _progress_bar("map (built once, then cached)")
    with bar:
        config.map_path, n_nodes = prepare_map(config, progress=update)
    # the supervisor's restarts and crash-loop reports (warnings) on stderr, nothing chattier
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr,
                        format="%(asctime)s stereonav %(levelname)s: %(message)s")
    system = LocalSystem(config, n_nodes)
    kids = sum(c.name != ROUTER for c in system.plan_children())  # the router is named apart
    bus = (f"joining the zenoh router at {config.zenoh_connect}" if config.zenoh_connect else
           f"starting a {'secure ' if config.secure_bus else ''}zenoh router on "
           f"{config.zenoh_listen}")
    print(f"{bus} and {kids} services (logs in {system.log_dir}, goals in "
          f"{config.resolved_state_dir()}) ...", flush=True)
    if system.token_path is not None:  # no STEREONAV_API_TOKEN: the state folder's token
        print(f"operator token (kept in {system.token_path}; STEREONAV_API_TOKEN overrides it):"
              f"\n  {system.api_token}", flush=True)
    t0 = time.monotonic()
    try:
        system.start()
    except BaseException:
        system.stop()
        raise
    print(f"ready in {time.monotonic() - t0:.1f} s: gateway at {system.gateway_url} "
          f"(API docs at {system.gateway_url}/docs; a child that exits is restarted)",
          flush=True)
    if system.api_token:  # the console takes the token from the URL's fragment, then drops it
        print(f"console: {system.gateway_url}/ui/#token={system.api_token}", flush=True)
    if config.foxglove_port is not None:
        print(f"Foxglove: open ws://127.0.0.1:{config.foxglove_port} "
              "(layout: deploy/foxglove-layout.json)", flush=True)
    if config.record_path:
        print(f"recording the bus into {config.record_path}", flush=True)
    return system


def cmd_up(args: argparse.Namespace) -> int:
    from services.cli.launcher import wait_for_signal

    system = _start_system(args)
    try:
        print("press Ctrl-C to stop", flush=True)
        status = wait_for_signal(system)
    finally:
        codes = system.stop()
        print(f"stopped {len(codes)} services", flush=True)
    return status


def cmd_router(args: argparse.Namespace) -> int:
    import os

    from services.router.service import RouterSettings, serve

    return serve(RouterSettings.from_namespace(args, os.environ), os.environ)


def cmd_workers(args: argparse.Namespace) -> int:
    from services.cli.launcher import LocalSystem, SystemConfig, wait_for_signal

    system = LocalSystem(SystemConfig(workers=args.count, zenoh_connect=args.zenoh_connect,
                                      workers_only=True, log_dir=args.log_dir,
                                      log_level=args.log_level, log_format=args.log_format),
                         n_nodes=0)
    print(f"starting {args.count} recognition workers on the router at {args.zenoh_connect} "
          f"(logs in {system.log_dir}) ...", flush=True)
    try:
        system.start()
        print(f"{args.count} workers on the bus: {', '.join(system.worker_ids())}; "
              "press Ctrl-C to stop", flush=True)
        return wait_for_signal(system)
    finally:
        system.stop()


def cmd_settings(args: argparse.Namespace) -> int:
    from services.common.config import markdown

    print(markdown(), end="")
    return EXIT_OK


def cmd_demo(args: argparse.Namespace) -> int:
    from services.cli.demo import run_demo

    system = _start_system(args)
    try:
        return run_demo(system.gateway_url, target=args.target, token=system.api_token)
    finally:
        system.stop()
        print("stopped every service", flush=True)


def cmd_soak(args: argparse.Namespace) -> int:
    """Goals without pause, a random service SIGKILLed every --kill-every s, then the store
    checked: every accepted goal final, none lost, none duplicated, the file intact."""
    import json

    from services.cli.soak import run_soak

    if args.minutes <= 0 or args.kill_every <= 0:
        raise SystemExit("stereonav: --minutes and --kill-every must be positive")
    system = _start_system(args)
    result = run_soak(system, minutes=args.minutes, kill_every_s=args.kill_every,
                      seed=args.seed, drain_s=args.drain)
    store = result["store"]
    killed = ", ".join(f"{n} {k}" for n, k in sorted(result["killed"].items())) or "none"
    ended = ", ".join(f"{n} {state}" for state, n in sorted(result["states"].items()))
    print(f"soak: {result['time_s']:.0f} s, {result['robots']} robots, {result['kills']} kills "
          f"({killed}); {store['accepted']} goals accepted ({ended}), "
          f"{store['traffic_goals']} traffic goals; lost {len(store['lost'])}, not final "
          f"{len(store['not_final'])}, duplicated {len(store['duplicated'])}; integrity "
          f"{', '.join(store['integrity'])}: {'ok' if result['ok'] else 'FAILED'}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return 0 if result["ok"] else 1


def cmd_replay(args: argparse.Namespace) -> int:
    import threading

    from services.cli.launcher import SystemConfig, install_stop_signals
    from services.cli.replay import run_replay

    config = SystemConfig(port=args.port, zenoh_listen=args.zenoh_listen,
                          foxglove_port=args.foxglove, log_dir=args.log_dir)
    stop = threading.Event()
    with install_stop_signals(stop):
        run_replay(args.path, speed=args.speed, config=config, gateway=not args.no_gateway,
                   stop_event=stop, hold=not args.exit)
    return 0


def _add_viz_args(p: argparse.ArgumentParser) -> None:
    from services.viz import DEFAULT_PORT

    p.add_argument("--foxglove", type=int, nargs="?", const=DEFAULT_PORT, default=None,
                   metavar="PORT", help=f"serve a live Foxglove view (default port "
                   f"{DEFAULT_PORT}; open it in Foxglove with deploy/foxglove-layout.json)")


def _domain_id(text: str) -> int:
    """A ROS 2 domain id, 0..232 (argparse's type)."""
    from shared.bus.rmw_zenoh import MAX_DOMAIN_ID

    try:
        value = int(text, 10)
    except ValueError:
        value = -1
    if not 0 <= value <= MAX_DOMAIN_ID:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a ROS domain id 0..{MAX_DOMAIN_ID}")
    return value
def _add_log_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--log-dir", type=Path, default=None)
    p.add_argument("--log-level", choices=LOG_LEVELS, type=str.upper,
                   default=os.environ.get("STEREONAV_LOG_LEVEL", "").strip().upper() or "INFO",
                   help="the services' log level (default: $STEREONAV_LOG_LEVEL, else INFO)")
    p.add_argument("--log-format", choices=LOG_FORMATS,
                   default=os.environ.get("STEREONAV_LOG_FORMAT", "").strip() or "text",
                   help="the services' log lines: text, or json (one object a line, with "
                        "the service and instance ids; default: $STEREONAV_LOG_FORMAT, else "
                        "text)")


def _add_system_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, default=None, metavar="FILE.toml",
                   help="a TOML file of settings for every service (docs/configuration.md); "
                        "the environment overrides it")
    p.add_argument("--workers", type=int, default=2, help="recognition workers")
    p.add_argument("--robots", type=int, default=1)
    p.add_argument("--clock", default="lockstep", choices=("lockstep", "realtime"))
    p.add_argument("--port", type=int, default=8000, help="the gateway's HTTP port")
    p.add_argument("--zenoh-listen", default="tcp/127.0.0.1:7447",
                   help="the embedded router's endpoint")
    p.add_argument("--zenoh-connect", default=None, metavar="ENDPOINT",
                   help="join this router (stereonav router) instead of embedding one")
    p.add_argument("--secure-bus", action="store_true",
                   help="the embedded router with per-service users and access control")
    p.add_argument("--map", type=Path, default=None, help="a map file (default: cached map)")
    p.add_argument("--world-seed", type=int, default=0)
    p.add_argument("--profile", default="paper", choices=SIM_PROFILE_NAMES)
    p.add_argument("--base-noise", default="biased", choices=NOISE_MODELS,
                   help="the simulated bases' noise model")
    p.add_argument("--sensor", default="lines", choices=("lines", "images"),
                   help="lines: the sensors give perturbed line segments; images: they render "
                        "stereo pairs and a front end per robot makes the scenes from them")
    _add_log_args(p)
    p.add_argument("--state-dir", type=Path, default=None,
                   help="the controller's goal store lives here (default: $STEREONAV_STATE_DIR, "
                        "else ~/.local/state/stereonav)")
    p.add_argument("--reset-state", action="store_true",
                   help="a corrupt goal store is moved aside (named with the time) and the "
                        "controller starts empty, instead of refusing to start")
    # (the children's start is the launcher's to set, so the kidnapped robot's variable is
    # read here, where a user who sets it for `stereonav up` expects it to act)
    p.add_argument("--start-unknown", action="store_true",
                   default=os.environ.get("STEREONAV_START_UNKNOWN", "0").strip() == "1",
                   help="the simulated bases report their odometry in an arbitrary frame "
                        "(the kidnapped robot): the controller relocalises each robot before "
                        "its first goal (default: $STEREONAV_START_UNKNOWN=1)")
    _add_viz_args(p)
    p.add_argument("--ros2", action="store_true",
                   help="the ros2 bridge: each robot's topics on rmw_zenoh's keys, goal poses "
                        "from ROS 2 (docs/ros2.md)")
    p.add_argument("--ros-domain", type=_domain_id, default=None, metavar="N",
                   help="the ROS 2 domain the bridge joins (default: $ROS_DOMAIN_ID, else 0)")
    p.add_argument("--ros-camera", action="append", default=[], metavar="ROBOT",
                   help="with --ros2 and --sensor images: this robot's camera is a ROS 2 "
                        "stereo camera (sensor_msgs/Image and CameraInfo, docs/ros2.md), not "
                        "the simulated one (repeatable)")
    p.add_argument("--record", type=Path, default=None, metavar="FILE.mcap",
                   help="record every bus message and the Foxglove topics into an MCAP file")
    _add_ros2_schemas_arg(p, "--record")


def _add_sensor_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sensor", default="lines", choices=("lines", "images"),
                   help="the stereo head: perturbed lines (DESIGN §3), or rendered images "
                        "through the stereo front end (docs/stereo-front-end.md); the map "
                        "is taught the same way")


def _add_ros2_schemas_arg(p: argparse.ArgumentParser, recording: str) -> None:
    p.add_argument("--ros2-schemas", action="store_true",
                   help=f"with {recording}: also write each recording's ROS 2 twin, "
                        "NAME.ros2.mcap (ros2 profile, ros2msg schemas, CDR), which "
                        "`ros2 bag` and rosbags read (docs/ros2.md)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="stereonav", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"stereonav {package_version()}")
    sub = p.add_subparsers(dest="command", required=True)

    m = sub.add_parser("map", help="build, inspect and draw topological maps")
    msub = m.add_subparsers(dest="map_command", required=True)
    b = msub.add_parser("build", help="explore a seeded world into a 72-node map")
    b.add_argument("--world-seed", type=int, default=0)
    b.add_argument("--out", type=Path, required=True)
    b.add_argument("--profile", default="paper", choices=("none", "paper", "double"))
    b.add_argument("--jobs", type=int, default=None, help="capture processes (default: 2)")
    b.add_argument("--base-noise", default="biased", choices=NOISE_MODELS,
                   help="the base the map is taught under (white: the first model, for "
                        "comparison only)")
    b.add_argument("--heading-reference", default="compass", choices=HEADING_REFERENCES,
                   help="the teach run's heading: the compass (DESIGN §9) or odometry (the "
                        "first teach, for comparison only)")
    _add_sensor_arg(b)
    b.set_defaults(func=cmd_map_build)
    i = msub.add_parser("info", help="summarise a map file")
    i.add_argument("path", type=Path)
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_map_info)
    s = msub.add_parser("show", help="draw the floor plan, nodes and edges (Figure 7)")
    s.add_argument("path", type=Path)
    s.add_argument("--png", type=Path, required=True)
    s.set_defaults(func=cmd_map_show)
    pth = msub.add_parser("path", help="a simulated world's exploration path, as JSON [[x, y], "
                          "...] m (the `path` of POST /api/v1/maps/teach)")
    pth.add_argument("--world-seed", type=int, default=0)
    pth.set_defaults(func=cmd_map_path)
    c = msub.add_parser("check", help="a map's node poses against the simulator's truth")
    c.add_argument("--world-seed", type=int, default=0)
    c.add_argument("--profile", default="paper", choices=SIM_PROFILE_NAMES)
    c.add_argument("--map", default=None, help="a map file (default: the cached default map)")
    c.add_argument("--base-noise", default="biased", choices=NOISE_MODELS,
                   help="the default map taught under this base model")
    c.add_argument("--heading-reference", default="compass", choices=HEADING_REFERENCES,
                   help="the default map taught with this heading")
    c.add_argument("--json", type=Path, default=None)
    c.set_defaults(func=cmd_map_check)

    e = sub.add_parser("eval", help="navigation experiments: the paper's Table 1 (and Figs 8-9)")
    e.add_argument("--world-seed", type=int, default=0)
    e.add_argument("--world-seeds", default=None,
                   help="several worlds: a range (100-119) or a list (1,2,5); overrides --world-seed")
    e.add_argument("--experiments", type=int, default=4, help="start/target pairs per world")
    e.add_argument("--profile", default="paper", choices=SIM_PROFILE_NAMES)
    e.add_argument("--paper-mode", action="store_true",
                   help="the paper's own scheme: none of the README's additions")
    e.add_argument("--base-noise", default="biased", choices=NOISE_MODELS,
                   help="the base's noise model (white: the first one, for comparison)")
    e.add_argument("--seed", type=int, default=0, help="chooses the start/target pairs")
    e.add_argument("--map", default=None, help="a map file (default: the cached default map)")
    e.add_argument("--json", type=Path, default=None)
    e.add_argument("--png", type=Path, default=None, help="a folder for the figures")
    e.add_argument("--jobs", type=int, default=2,
                   help="experiment processes (or the local Ray's CPUs)")
    e.add_argument("--min-path-nodes", type=int, default=10,
                   help="the shortest A* path (nodes) of a start/target pair")
    e.add_argument("--runner", default="pool", choices=("pool", "ray"),
                   help="the process pool (default), or Ray tasks (docs/tuning.md)")
    e.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="run on this Ray cluster (HEAD:PORT; implies --runner ray)")
    e.add_argument("--mcap", type=Path, default=None, metavar="DIR",
                   help="record each experiment into an MCAP file in DIR")
    _add_ros2_schemas_arg(e, "--mcap")
    _add_sensor_arg(e)
    e.add_argument("--range-study", action="store_true",
                   help="instead of experiments: the recognition's trust and scale reading "
                        "0-1.5 m behind sampled node views (docs/evaluation.md)")
    e.add_argument("--views-per-world", type=int, default=20,
                   help="--range-study: the (node, view) pairs sampled in each world")
    e.set_defaults(func=cmd_eval)
    tune.add_parser(sub, SIM_PROFILE_NAMES, NOISE_MODELS)

    fe = sub.add_parser("fleet-eval", help="a fleet on one map, driven kinematically: traffic "
                        "control's collisions, node conflicts, deadlocks, waits, throughput")
    fe.add_argument("--world-seed", type=int, default=0)
    fe.add_argument("--profile", default="paper", choices=SIM_PROFILE_NAMES,
                    help="the profile the map was taught under")
    fe.add_argument("--map", default=None, help="a map file (default: the cached default map)")
    fe.add_argument("--robots", type=int, default=8)
    fe.add_argument("--goals", type=int, default=40, help="in all, dealt to the robots in turn")
    fe.add_argument("--seed", type=int, default=0, help="chooses the starts and the targets")
    fe.add_argument("--speed", type=float, default=0.5, help="driving speed [m/s]")
    fe.add_argument("--wait-bound", type=float, default=60.0,
                    help="a refused robot re-plans after this long [s]")
    fe.add_argument("--no-parking", action="store_true",
                    help="robots at rest neither park nor move aside (traffic control on)")
    traffic = fe.add_mutually_exclusive_group()
    traffic.add_argument("--no-traffic", action="store_true", help="traffic control off")
    traffic.add_argument("--compare", action="store_true",
                         help="run with traffic control and without; --json holds both")
    fe.add_argument("--json", type=Path, default=None)
    fe.set_defaults(func=cmd_fleet_eval)

    lo = sub.add_parser("localize-eval",
                        help="kidnapped-robot trials: relocalise from random poses near nodes")
    lo.add_argument("--world-seed", type=int, default=0)
    lo.add_argument("--trials", type=int, default=100)
    lo.add_argument("--profile", default="paper", choices=SIM_PROFILE_NAMES)
    lo.add_argument("--seed", type=int, default=0, help="draws the start poses")
    lo.add_argument("--map", default=None, help="a map file (default: the cached default map)")
    lo.add_argument("--jobs", type=int, default=2, help="trial processes")
    lo.add_argument("--confirm-views", type=int, default=12,
                    help="models confirmed per shortlisted node (the shortlist's best)")
    lo.add_argument("--shortlist", type=int, default=3,
                    help="nodes of the shortlist confirmed with the full recognition")
    lo.add_argument("--retries", type=int, default=1,
                    help="looks again after a step towards the hint when lost")
    lo.add_argument("--probe-steps", type=int, default=None,
                    help="a lost robot servos onto its best candidate for at most this many "
                         "control steps before it looks again (0: steps towards it instead; "
                         "default: RelocalisationParams.probe_steps)")
    lo.add_argument("--looks-after-miss", type=int, default=None,
                    help="a named node the approach does not reach: look again from there "
                         "this many times before the robot is lost (default: "
                         "RelocalisationParams.looks_after_miss)")
    lo.add_argument("--no-probe-far", action="store_true",
                    help="a candidate whose views put the robot beyond the 2 m guard is not "
                         "probed: the robot is lost after that look")
    lo.add_argument("--margin-over-floor", action="store_true",
                    help="a trusted view adds its margin over the floor, not over the trust "
                         "threshold (DESIGN §8's wording; more answers, some wrong)")
    lo.add_argument("--json", type=Path, default=None)
    _add_sensor_arg(lo)
    lo.set_defaults(func=cmd_localize_eval)

    bn = sub.add_parser("bench", help="benchmarks, measured side by side in one run")
    bn.add_argument("--world-seed", type=int, default=0)
    bn.add_argument("--json", type=Path, default=None)
    bn.add_argument("--quick", action="store_true", help="fewer repetitions (for tests)")
    bn.set_defaults(func=cmd_bench)

    u = sub.add_parser("up", help="the whole system locally: router + every service")
    _add_system_args(u)
    u.set_defaults(func=cmd_up)
    r = sub.add_parser("router", help="a standalone zenoh router (link several for many hosts)")
    from services.router.service import add_router_args

    add_router_args(r)
    r.set_defaults(func=cmd_router)
    w = sub.add_parser("workers", help="recognition workers only, on an existing router")
    w.add_argument("--count", type=int, default=2)
    w.add_argument("--zenoh-connect", required=True, metavar="ENDPOINT")
    _add_log_args(w)
    w.set_defaults(func=cmd_workers)
    st = sub.add_parser("settings", help="every setting of every service (docs/configuration.md)")
    st.add_argument("--markdown", action="store_true", help="as Markdown (the only format)")
    st.set_defaults(func=cmd_settings)
    d = sub.add_parser("demo", help="up, one goal over REST with a progress bar, residuals, down")
    _add_system_args(d)
    d.add_argument("--target", type=int, default=None, help="target node (default: 12 hops)")
    d.set_defaults(func=cmd_demo)

    so = sub.add_parser("soak", help="up, goals without pause while a random service is "
                        "SIGKILLed every few seconds; then nothing lost, duplicated or corrupt")
    _add_system_args(so)
    so.add_argument("--minutes", type=float, default=10.0, help="how long goals are sent")
    so.add_argument("--kill-every", type=float, default=30.0, metavar="S",
                    help="a random supervised service (the router included) every S seconds")
    so.add_argument("--seed", type=int, default=0, help="chooses the targets and the victims")
    so.add_argument("--drain", type=float, default=600.0, metavar="S",
                    help="how long the end waits for the accepted goals to end [s]")
    so.add_argument("--json", type=Path, default=None)
    so.set_defaults(func=cmd_soak)

    r = sub.add_parser("replay", help="put a recording back on a bus (viewers, no simulation)")
    r.add_argument("path", type=Path, metavar="FILE.mcap")
    r.add_argument("--speed", type=float, default=1.0, help="× the recorded pace")
    r.add_argument("--port", type=int, default=8000, help="the gateway's HTTP port")
    r.add_argument("--no-gateway", action="store_true", help="start no gateway")
    r.add_argument("--zenoh-listen", default="tcp/127.0.0.1:7447")
    r.add_argument("--log-dir", type=Path, default=None)
    r.add_argument("--exit", action="store_true",
                   help="stop after the last message (default: keep the viewers up)")
    _add_viz_args(r)
    r.set_defaults(func=cmd_replay)

    from services.cli.calibrate import add_calibrate_parser
    from services.cli.camera import add_camera_parser
    from services.cli.certs import add_certs_parser
    from services.cli.edges import add_edges_parser

    add_edges_parser(sub)
    add_calibrate_parser(sub)
    add_camera_parser(sub)
    add_certs_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    from services.viz.replay import RecordingError
    from shared.method.topomap import MapFormatError

    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    # what the JSON files say produced them: this call's words (sys.argv is the caller's
    # when main is called in-process, e.g. from a test)
    args.command_line = " ".join(["stereonav", *argv])
    try:
        return int(args.func(args) or EXIT_OK)
    except (MapFormatError, RecordingError, FileExistsError) as e:
        print(f"stereonav: {e}", file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except Exception as e:  # launch failures and bad settings: one clear line, no traceback
        from services.cli.launcher import LaunchError
        from shared.bus.session import BusUnavailableError

        if isinstance(e, LaunchError | BusUnavailableError):
            print(f"stereonav: {e}", file=sys.stderr)
            return EXIT_FAILURE
        if isinstance(e, ValueError):  # ConfigError included: settings that cannot work
            print(f"stereonav: configuration error: {e}", file=sys.stderr)
            return EXIT_CONFIG
        raise


if __name__ == "__main__":
    sys.exit(main())
