"""The viz service and the recordings (issue #12).

Unit tests: the model placed over the scene at a step's alignment; a recording read back with
the `mcap` library alone; bad payloads recorded and skipped; the controller's step reports
sent only while something subscribes. System tests (real planner, base, sensor, workers and
controller on a short corridor map, the viz service in a thread): a Foxglove WebSocket client
sees the server info, the advertised channels and the robot's poses while it moves, and the
recording of that mission, replayed onto a fresh bus with nothing else on it, gives back the
very messages that were recorded.
"""

from __future__ import annotations

import json
import math
import struct
import threading
from collections import Counter
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path

import foxglove
import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader

from services import controller
from services.common import request
from services.common.model_overlay import aligned_model_lines
from services.common.step_reports import StepReports, step_report
from services.controller import ControllerParams
from services.viz.__main__ import viz_settings
from services.viz.bridge import BusDispatcher, FoxgloveBridge, robot_topics
from services.viz.recording import BusRecorder, LogClock, open_recording
from services.viz.replay import RecordingError, Replay, read_bus_messages
from services.viz.service import Viz, VizSettings
from services.viz.service import run as viz_run
from shared.bus import keys
from shared.bus.codec import decode, encode
from shared.bus.schemas import (
    GoalRequest,
    GoalStatus,
    NavigationStepReport,
    Odometry,
    TruthPose,
)
from shared.bus.session import open_session, start_router
from shared.method.local_navigation import LocalNavigator
from shared.method.navigation import MissionEvents
from shared.method.recognition import RecognitionResult, model_view
from tests.support.foxglove_client import FoxgloveClient
from tests.support.scripted_system import (
    ROBOT,
    StatusLog,
    real_services,
    recognition_result,
)
from tests.support.service_harness import GARBAGE, running, settings_for
from tests.support.wait import wait_until

WAIT_S = 30.0


def a_step_report(k: int = 1, **changes) -> NavigationStepReport:
    rng = np.random.default_rng(k)
    values = dict(
        robot_id=ROBOT, goal_id="g1", step=k, stamp_s=1000.0 + k, node_id=1, view=2,
        scene_lines_px=rng.uniform(0, 480, (30, 4)), trusted=True, reached=False,
        scale_error=0.01 * k, out_of_plane_deg=-0.5, position_error_px=3.0, u_x_mps=0.1,
        u_y_mps=-0.02, u_theta_radps=0.01, angle_deg=1.0, scale=0.95, position_x_px=330.0,
        position_y_px=250.0, model_ref_x_px=320.0, model_ref_y_px=240.0, confidence=0.8)
    values.update(changes)
    return NavigationStepReport(**values)


# --- the match: the model where the step's alignment puts it --------------------------------


def test_aligned_model_lines_apply_the_steps_similarity() -> None:
    rng = np.random.default_rng(0)
    model = np.concatenate([rng.uniform(-1.5, 1.5, (60, 2, 2)), np.full((60, 2, 1), 4.0)],
                           axis=2)
    identity = a_step_report(angle_deg=0.0, scale=1.0, position_x_px=320.0,
                             position_y_px=240.0)
    np.testing.assert_allclose(aligned_model_lines(model, identity), model_view(model, 0.0))
    moved = a_step_report()  # angle 1 deg, scale 0.95 about (320, 240), then to (330, 250)
    expected = model_view(model, 1.0)
    expected = np.array([330.0, 250.0] * 2) + 0.95 * (expected - np.array([320.0, 240.0] * 2))
    np.testing.assert_allclose(aligned_model_lines(model, moved), expected)
    # no finite alignment (an untrusted step): nothing to draw
    assert aligned_model_lines(model, a_step_report(position_x_px=math.nan)).shape == (0, 4)


# --- a recording, read back with the mcap library alone -------------------------------------


def record_some(path: Path) -> dict[str, list[bytes]]:
    """Odometry, truth, step reports and a goal status through the dispatcher into `path`."""
    ctx = foxglove.Context()
    writer = open_recording(path, ctx)
    dispatcher = BusDispatcher(FoxgloveBridge(ctx), lambda n, v: None, BusRecorder(ctx))
    sent: dict[str, list[bytes]] = {}
    clock = LogClock(iter(range(10**9, 2 * 10**9, 1000)).__next__)

    def put(key: str, msg) -> None:
        data = encode(msg)
        sent.setdefault(key, []).append(data)
        dispatcher.dispatch(key, data, clock())

    for k in range(5):
        put(keys.robot_odom(ROBOT), Odometry(x_m=0.1 * k, y_m=0.0, theta_rad=0.0, stamp_s=k))
        put(keys.sim_truth(ROBOT), TruthPose(x_m=0.1 * k + 0.01, y_m=0.0, theta_rad=0.0,
                                             stamp_s=k))
        put(keys.controller_step(ROBOT), a_step_report(k + 1))
    put(keys.controller_status("g1"), GoalStatus(
        goal_id="g1", robot_id=ROBOT, target_node=1, state="succeeded", created_at_s=1.0,
        updated_at_s=2.0, path_nodes=(0, 1)))
    writer.close()
    return sent


def test_recording_is_readable_by_the_mcap_library_alone(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    sent = record_some(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        schemas = {c.topic: summary.schemas[c.schema_id] for c in channels.values()}
        messages = list(reader.iter_messages(log_time_order=False))  # as written
    odom_key = keys.robot_odom(ROBOT)
    # bus channels: msgpack payloads under a schema naming the type and version
    assert channels[odom_key].message_encoding == "msgpack"
    assert schemas[odom_key].name == "stereonav.odometry.v1"
    assert json.loads(schemas[odom_key].data)["properties"]["type"]["const"] == "odometry"
    assert schemas[keys.controller_step(ROBOT)].name == "stereonav.navigation_step.v1"
    # and the Foxglove topics, in the standard schemas
    assert schemas["/tf"].name == "foxglove.FrameTransform"
    assert schemas[robot_topics(ROBOT)["pose"]].name == "foxglove.PoseInFrame"
    assert channels[robot_topics(ROBOT)["estimates"]].message_encoding == "json"
    counts = Counter(c.topic for _, c, _ in messages)
    for key, payloads in sent.items():
        assert counts[key] == len(payloads)
    assert counts["/tf"] == 10 and counts[robot_topics(ROBOT)["pose"]] == 5
    assert counts[robot_topics(ROBOT)["estimates"]] == 5 and counts["/goals"] == 1
    assert summary.statistics.message_count == len(messages)
    times = [m.log_time for _, _, m in messages]
    assert times == sorted(times)
    # a decoded message equals what was sent
    step_key = keys.controller_step(ROBOT)
    recorded = [m.data for _, c, m in messages if c.topic == step_key]
    assert decode(recorded[2], expected=NavigationStepReport) == a_step_report(3)
    estimates = [json.loads(m.data) for _, c, m in messages
                 if c.topic == robot_topics(ROBOT)["estimates"]]
    assert [e["step"] for e in estimates] == [1, 2, 3, 4, 5]
    assert estimates[1]["scale_error"] == pytest.approx(0.02)


def test_garbage_is_recorded_as_it_came_and_skipped_by_the_view(tmp_path: Path) -> None:
    ctx = foxglove.Context()
    path = tmp_path / "garbage.mcap"
    writer = open_recording(path, ctx)
    dispatcher = BusDispatcher(FoxgloveBridge(ctx), lambda n, v: None, BusRecorder(ctx))
    clock = LogClock()
    for data in GARBAGE:
        dispatcher.dispatch(keys.robot_odom(ROBOT), data, clock())
    dispatcher.dispatch(keys.controller_step(ROBOT), encode(Odometry(
        x_m=0.0, y_m=0.0, theta_rad=0.0, stamp_s=0.0)), clock())  # the wrong type
    dispatcher.dispatch(keys.robot_odom(ROBOT), encode(Odometry(
        x_m=1.0, y_m=0.0, theta_rad=0.0, stamp_s=0.0)), clock())
    writer.close()
    assert dispatcher.rejected[keys.robot_odom(ROBOT)] == len(GARBAGE)
    assert dispatcher.rejected[keys.controller_step(ROBOT)] == 1
    assert dispatcher.handled == Counter({"odom": 1})
    recorded = [m for m in read_bus_messages(path) if m.topic == keys.robot_odom(ROBOT)]
    assert [m.data for m in recorded[:len(GARBAGE)]] == list(GARBAGE)
    assert {m.type for m in recorded} == {"undecodable", "odometry"}
    with pytest.raises(FileExistsError):
        open_recording(path, foxglove.Context())


def test_an_unreadable_recording_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match="not a readable MCAP recording"):
        list(read_bus_messages(bad))
    with pytest.raises(RecordingError):
        list(read_bus_messages(tmp_path / "missing.mcap"))


def test_viz_settings_from_the_environment() -> None:
    assert viz_settings({}) == VizSettings()
    assert viz_settings({"STEREONAV_FOXGLOVE_PORT": "off",
                         "STEREONAV_RECORD_PATH": "/tmp/x.mcap"}).port is None
    with pytest.raises(ValueError, match="STEREONAV_FOXGLOVE_PORT"):
        viz_settings({"STEREONAV_FOXGLOVE_PORT": "eighty"})
    with pytest.raises(ValueError, match="needs a port to serve or a file"):
        viz_settings({"STEREONAV_FOXGLOVE_PORT": "off"})


# --- the controller's step reports ----------------------------------------------------------


def navigation_step():
    """A real LocalNavigator step over scripted recognition results."""
    results = [RecognitionResult.from_dict(recognition_result(a, 1.02)) for a in (-3, 0, 3)]
    return LocalNavigator().finish(results)


def test_step_reports_are_sent_only_while_something_subscribes() -> None:
    scene = np.random.default_rng(1).uniform(0, 400, (12, 4)).astype(np.float32)
    with start_router() as router, open_session(router.client_settings()) as ctl, \
            open_session(router.client_settings()) as viewer:
        reports = StepReports(ctl)
        events = reports.wrap(MissionEvents(), ROBOT, "g1", lambda: scene)
        events.on_node_start(4, 7)
        step = navigation_step()
        events.on_step(4, step)
        assert reports.published == 0  # nobody subscribed: nothing built, nothing sent
        got: list[NavigationStepReport] = []
        cond = threading.Condition()

        def on(sample: zenoh.Sample) -> None:
            with cond:
                got.append(decode(sample.payload.to_bytes(), expected=NavigationStepReport))
                cond.notify_all()

        sub = viewer.declare_subscriber(keys.CONTROLLER_STEP_ALL, on)
        pub = reports._publisher(ROBOT)
        # the router tells the publisher of the new subscriber
        wait_until(lambda: pub.matching_status.matching, 5.0, message="no matching subscriber")
        events.on_step(4, step)
        with cond:
            assert cond.wait_for(lambda: got, WAIT_S)
        assert reports.published == 1
        expected = step_report(ROBOT, "g1", 2, 4, 7, scene, step, stamp_s=got[0].stamp_s)
        assert got[0] == expected
        assert (got[0].node_id, got[0].view, got[0].step) == (4, 7, 2)
        assert got[0].scale_error == pytest.approx(1 / 1.02 - 1)
        np.testing.assert_array_equal(got[0].scene_lines_px, scene)
        sub.undeclare()
        reports.close()


# --- the live view and a recorded mission, replayed -----------------------------------------


@pytest.fixture(scope="module")
def recorded_mission(corridor_map, world0, tmp_path_factory):  # noqa: F811 - the fixture
    """A mission to node 1 watched by a Foxglove client and recorded; what both saw."""
    path = tmp_path_factory.mktemp("rec") / "mission.mcap"
    holder: dict = {}
    with ExitStack() as stack:  # (the robot stands on node 0 of the corridor)
        router, client = stack.enter_context(real_services(corridor_map, world0, "none"))
        stack.enter_context(running(client, controller.run, settings_for(router, "controller"),
                                    params=replace(ControllerParams(), job_timeout_s=30.0)))
        viz = stack.enter_context(running(
            client, viz_run, settings_for(router, "viz"),
            viz=VizSettings(port=0, record_path=str(path)),
            on_ready=lambda v: holder.setdefault("viz", v)))
        view: Viz = holder["viz"]
        ws = FoxgloveClient(view.port)
        stack.callback(ws.close)
        topics = robot_topics(ROBOT)
        ws.wait(lambda c: all(t in c.channels for t in [*topics.values(), "/map", "/world"]),
                what="the robot's channels advertised")
        ws.subscribe(topics["pose"], topics["estimates"], topics["match"], "/world", "/map")
        ws.wait(lambda c: c.received("/world") and c.received("/map"), what="map and world")
        poses_before = len(ws.received(topics["pose"]))
        status = StatusLog(client)
        goal = request(client, keys.CONTROLLER_GOAL_SUBMIT,
                       GoalRequest(robot_id=ROBOT, target_node=1), GoalStatus)
        final = status.wait(goal.goal_id, "succeeded", timeout_s=120.0)
        ws.wait(lambda c: any(json.loads(d)["reached"] for _, d in c.received(
            topics["estimates"])), what=lambda: (
                f"the reached step's estimates: {final.state}, view {view.dispatcher.handled},"
                f" client {ws.counts()}, dropped {view.dropped}"))
        status.sub.undeclare()
        viz.stop()
    yield {"path": path, "ws": ws, "final": final, "poses_before": poses_before,
           "counts": dict(view.recorder.counts)}


def test_live_foxglove_server_advertises_the_topics_and_streams_poses(recorded_mission) -> None:
    ws: FoxgloveClient = recorded_mission["ws"]
    assert ws.subprotocol in ("foxglove.sdk.v1", "foxglove.websocket.v1")
    assert ws.server_info is not None and ws.server_info["name"] == "stereonav"
    topics = robot_topics(ROBOT)
    schemas = {t: c["schemaName"] for t, c in ws.channels.items()}
    assert schemas["/map"] == schemas["/world"] == "foxglove.SceneUpdate"
    assert schemas["/tf"] == "foxglove.FrameTransform"
    assert schemas[topics["pose"]] == schemas[topics["pose_true"]] == "foxglove.PoseInFrame"
    assert schemas[topics["scene"]] == schemas[topics["match"]] == "foxglove.ImageAnnotations"
    assert schemas[topics["camera"]] == "foxglove.CompressedImage"
    assert ws.channels[topics["estimates"]]["encoding"] == "json"
    assert "/goals" in ws.channels
    assert not any(t.startswith("stereonav/") for t in ws.channels)  # raw bus: recording only
    # the robot moved to node 1 and the pose channel streamed it: each pose message holds
    # the odometry the base published (protobuf doubles, little-endian), and they changed
    poses = ws.received(topics["pose"])
    assert len(poses) > recorded_mission["poses_before"] + 5
    recorded_odom = [decode(m.data, expected=Odometry) for m in
                     read_bus_messages(recorded_mission["path"])
                     if m.topic == keys.robot_odom(ROBOT)]
    xs = {struct.pack("<d", o.x_m) for o in recorded_odom}
    with_x = [d for _, d in poses if any(x in d for x in xs)]
    assert len(with_x) >= len(poses) - 2  # (a pose or two may predate the recording)
    assert len({d for _, d in poses}) > 5
    steps = [json.loads(d) for _, d in ws.received(topics["estimates"])]
    assert [s["step"] for s in steps] == sorted(s["step"] for s in steps)
    assert steps[-1]["reached"] and steps[-1]["node"] == 1
    assert ws.received(topics["match"])  # the model over the scene, drawn


def test_recording_of_the_mission_holds_bus_and_foxglove_topics(recorded_mission) -> None:
    with open(recorded_mission["path"], "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = Counter()
        times = []
        for _, channel, message in reader.iter_messages(log_time_order=False):
            counts[channel.topic] += 1
            times.append(message.log_time)
    assert times == sorted(times)
    for key in (keys.robot_odom(ROBOT), keys.sim_truth(ROBOT), keys.controller_step(ROBOT),
                keys.PLANNER_NODES, keys.PLANNER_MAP):
        assert counts[key] > 0, key
    assert counts[keys.robot_odom(ROBOT)] == recorded_mission["counts"][keys.robot_odom(ROBOT)]
    assert counts["/world"] >= 1 and counts["/map"] >= 1
    assert counts[robot_topics(ROBOT)["estimates"]] == counts[keys.controller_step(ROBOT)]
    assert summary.statistics.message_count == sum(counts.values())


def test_replay_puts_back_exactly_the_recorded_messages(recorded_mission, tmp_path) -> None:
    """Replayed onto a fresh bus (no planner, no simulation) and recorded again."""
    path = recorded_mission["path"]
    original = [m for m in read_bus_messages(path) if m.kind == "put"]
    again = tmp_path / "replayed.mcap"
    holder: dict = {}
    with start_router() as router, open_session(router.client_settings()) as session:
        replay = Replay(session, path, speed=20.0)
        assert replay.serve_replies() >= 2  # the map summary, the nodes (and models)
        with running(session, viz_run, settings_for(router, "viz"),
                     viz=VizSettings(port=None, record_path=str(again)),
                     on_ready=lambda v: holder.setdefault("viz", v)) as viz:
            view: Viz = holder["viz"]
            stats = replay.run()
            # the replayed view found the map where the planner would have served it
            wait_until(lambda: view.bridge.has_map and
                       sum(view.recorder.counts.values()) >= len(original), 10.0,
                       message=lambda: f"map {view.bridge.has_map}, {view.recorder.counts}")
            viz.stop()
        replay.close()
    assert stats.published == len(original)
    assert stats.replies_served.get(keys.PLANNER_NODES, 0) >= 1
    replayed = [m for m in read_bus_messages(again) if m.kind == "put"]

    def by_key(msgs) -> dict[str, list[bytes]]:
        out: dict[str, list[bytes]] = {}
        for m in msgs:
            out.setdefault(m.topic, []).append(m.data)
        return out

    assert by_key(replayed) == by_key(original)


# --- the command line -----------------------------------------------------------------------


def test_up_plans_the_viz_service_first_when_asked() -> None:
    from services.cli.launcher import LocalSystem, SystemConfig

    plain = LocalSystem(SystemConfig(), n_nodes=8).plan_children()
    assert "viz" not in [c.name for c in plain]
    kids = LocalSystem(SystemConfig(foxglove_port=8781, record_path="r.mcap"),
                       n_nodes=8).plan_children()
    # right after the router it records through, before every other service
    assert [k.name for k in kids[:2]] == ["router", "viz"] and kids[1].args[-1] == "services.viz"
    assert kids[1].env["STEREONAV_FOXGLOVE_PORT"] == "8781"
    assert kids[1].env["STEREONAV_RECORD_PATH"] == str(Path("r.mcap").resolve())
    recorder_only = LocalSystem(SystemConfig(record_path="r.mcap"), n_nodes=8).plan_children()
    assert recorder_only[1].env["STEREONAV_FOXGLOVE_PORT"] == "off"


def test_stereonav_replay_command(recorded_mission, capsys) -> None:
    from services.cli.main import main
    from shared.bus.session import free_tcp_port

    n = sum(1 for m in read_bus_messages(recorded_mission["path"]) if m.kind == "put")
    code = main(["replay", str(recorded_mission["path"]), "--speed", "50", "--no-gateway",
                 "--exit", "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}"])
    assert code == 0
    assert f"replayed {n} messages" in capsys.readouterr().out
    assert main(["replay", str(recorded_mission["path"].with_name("none.mcap")),
                 "--exit"]) == 2
    # a recording is never overwritten: `up` refuses before it starts anything
    assert main(["up", "--record", str(recorded_mission["path"])]) == 2
    assert "exists: choose another recording file" in capsys.readouterr().err


def test_the_foxglove_layout_shows_topics_and_fields_the_viz_service_serves() -> None:
    from services.viz.bridge import ESTIMATES_SCHEMA

    layout = json.loads((Path(__file__).resolve().parents[3] / "deploy" /
                         "foxglove-layout.json").read_text())
    panels = layout["configById"]
    served = {*robot_topics(ROBOT).values(), FoxgloveBridge.MAP, FoxgloveBridge.WORLD,
              FoxgloveBridge.TF, FoxgloveBridge.GOALS}

    def leaves(node) -> list[str]:
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(
            node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)  # every panel placed, once
    kinds = Counter(p.split("!")[0] for p in panels)
    assert kinds["3D"] == 1 and kinds["Image"] == 1 and kinds["Plot"] == 3
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert set(three_d["topics"]) <= served and "/map" in three_d["topics"]
    image = next(v for k, v in panels.items() if k.startswith("Image!"))["imageMode"]
    assert image["imageTopic"] == robot_topics(ROBOT)["camera"]
    assert set(image["annotations"]) == {robot_topics(ROBOT)["scene"],
                                         robot_topics(ROBOT)["match"]}
    plotted = [path["value"] for k, v in panels.items() if k.startswith("Plot!")
               for path in v["paths"]]
    assert {p.partition(".")[0] for p in plotted} == {robot_topics(ROBOT)["estimates"]}
    assert sorted(p.partition(".")[2] for p in plotted) == sorted(
        ["scale_error", "out_of_plane_deg", "position_error_px"])
    assert all(p.partition(".")[2] in ESTIMATES_SCHEMA["properties"] for p in plotted)
    assert next(v for k, v in panels.items() if k.startswith("RawMessages!"))[
        "topicPath"] in served


# --- an evaluation experiment, recorded in process ------------------------------------------


def test_an_experiment_recorded_in_process_reads_like_a_live_one(tmp_path, world0) -> None:
    from services.cli.evaluate import recording_path
    from services.cli.experiment_recording import ExperimentRecording
    from shared.experiments.table1 import run_experiment
    from shared.sim.perturbation import profile
    from tests.support.service_harness import small_map

    tmap = small_map()
    path = recording_path(tmp_path, 0, 0, 1)
    rec = ExperimentRecording(path, tmap, world0, goal_id="experiment-1", target_node=1)
    result = run_experiment(tmap, world0, 0, 1, profile("none"), LocalNavigator(),
                            seed=3, observe=rec.observe)
    rec.close(result.reached, result.error)
    assert result.reached
    messages = list(read_bus_messages(path))
    by_key = Counter(m.topic for m in messages)
    # one odometry and one truth before the first command and after each command
    assert by_key[keys.robot_odom(ROBOT)] == by_key[keys.sim_truth(ROBOT)] == result.steps + 1
    truths = [decode(m.data, expected=TruthPose) for m in messages
              if m.topic == keys.sim_truth(ROBOT)]
    np.testing.assert_allclose([[t.x_m, t.y_m, t.theta_rad] for t in truths],
                               result.trajectory)
    steps = [decode(m.data, expected=NavigationStepReport) for m in messages
             if m.topic == keys.controller_step(ROBOT)]
    assert steps and steps[-1].reached and steps[-1].node_id == 1
    assert [s.step for s in steps] == list(range(1, len(steps) + 1))
    statuses = [decode(m.data, expected=GoalStatus) for m in messages
                if m.topic == keys.controller_status("experiment-1")]
    assert statuses[-1].state == "succeeded" and statuses[-1].path_nodes == tuple(result.path)
    assert [(r.node, r.dx_cm) for r in statuses[-1].residuals] == [
        (a["node"], pytest.approx(a["dx_cm"])) for a in result.approaches]
    replies = {m.topic for m in messages if m.kind == "reply"}
    assert {keys.PLANNER_MAP, keys.PLANNER_NODES,
            keys.planner_model(1, steps[-1].view)} <= replies
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        times = [m.log_time for _, _, m in reader.iter_messages(log_time_order=False)]
    assert times == sorted(times)  # as written
    topics = Counter(c.topic for c in summary.channels.values())
    assert {"/map", "/world", "/tf", robot_topics(ROBOT)["estimates"]} <= set(topics)
