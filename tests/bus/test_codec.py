"""Wire codec and message schemas: a round-trip table over every type, rejections, fuzzing."""

from __future__ import annotations

import contextlib
import dataclasses
import math

import msgpack
import numpy as np
import pytest

from shared.bus import codec
from shared.bus.codec import SCHEMA_VERSION, FieldError, WireError, decode, encode
from shared.bus.map_schemas import (
    MapActivateRequest,
    MapChunk,
    MapChunkReply,
    StoredMap,
    StoredMapList,
    TeachCancelRequest,
    TeachGetRequest,
    TeachRequest,
    TeachStatus,
)
from shared.bus.schemas import (
    CameraCalibration,
    CancelRequest,
    CaptureReply,
    CaptureRequest,
    CaptureTruths,
    Compass,
    ErrorReply,
    FloorPlan,
    GoalGetRequest,
    GoalListRequest,
    GoalRequest,
    GoalResidual,
    GoalStatus,
    GoalStatusList,
    HistogramSnapshot,
    LocalisationList,
    LocalisationStatus,
    LocalizeRequest,
    MapNodes,
    MapSummary,
    MetricsReport,
    NavigationStepReport,
    NodeInfo,
    Odometry,
    PauseRequest,
    Plan,
    PlanRequest,
    RecognitionJob,
    RecognitionReply,
    RenderedFrame,
    ResumeRequest,
    Scene,
    StereoFrame,
    StereoModel,
    StereoView,
    TrafficHold,
    TrafficState,
    TrafficWait,
    TruthPose,
    VelocityCommand,
)

_rng = np.random.default_rng(7)
_LINES = _rng.uniform(0, 640, size=(300, 4))
_SEGMENTS = _rng.normal(size=(50, 2, 3))

SCENE = Scene(robot_id="robot-1", stamp_s=12.5, pan_rad=-0.5236, lines_px=_LINES)
MODEL = StereoModel(
    robot_id="robot-1",
    stamp_s=3.0,
    pan_rad=1.047,
    segments_cam_m=_SEGMENTS,
    node_id=17,
    view=2,
)
# One entry per message type (the test below checks that none is missing).
EXAMPLES = {
    "error_reply": ErrorReply(code="not_found", message="no node 99"),
    "capture_request": CaptureRequest(robot_id="robot-1", pan_rad=0.5236, want_model=True),
    "scene": SCENE,
    "stereo_model": MODEL,
    "capture_reply": CaptureReply(scene=SCENE, model=MODEL),
    "velocity_command": VelocityCommand(
        vx_mps=0.3, vy_mps=-0.05, omega_radps=0.1, stamp_s=7.1, seq=71
    ),
    "odometry": Odometry(x_m=1.0, y_m=2.0, theta_rad=-3.1, stamp_s=7.2, cmd_seq=71),
    "compass": Compass(theta_rad=1.5, stamp_s=7.2),
    "truth_pose": TruthPose(x_m=1.01, y_m=1.98, theta_rad=-3.09, stamp_s=7.2),
    "capture_truths": CaptureTruths(x_m=(1.02, 0.0), y_m=(1.97, 0.01), theta_rad=(0.105, 0.0),
                                    map_fingerprint="0123456789abcdef"),
    "recognition_job": RecognitionJob(
        job_id="step12-a0",
        scene_lines_px=_LINES,
        node_id=5,
        view=11,
        angle_rad=math.radians(-3.0),
        params={"d_max_px": 150.0, "angle_bins": 16},
    ),
    "recognition_reply": RecognitionReply(
        job_id="step12-a0",
        worker_id="w0",
        result={
            "score": 0.93,
            "labels": np.arange(7, dtype=np.int64),
            "position_px": np.array([320.5, 241.0]),
            "matched": True,
            "n_votes": 312,
            "hist": np.ones((3, 16, 33), dtype=np.float32),
            "mask": np.array([True, False]),
            "no_peak": float("nan"),
        },
        elapsed_s=0.021,
    ),
    "plan_request": PlanRequest(start_node=0, target_node=71),
    "plan": Plan(start_node=0, target_node=71, path_nodes=(0, 1, 9, 71)),
    "goal_request": GoalRequest(robot_id="robot-1", target_node=42),
    "cancel_request": CancelRequest(goal_id="g-0001"),
    "pause_request": PauseRequest(goal_id="g-0001"),
    "resume_request": ResumeRequest(goal_id="g-0001"),
    "localize_request": LocalizeRequest(robot_id="robot-1"),
    "localisation_status": LocalisationStatus(robot_id="robot-1", state="localized", node=12,
                                              view=3, confidence=0.9, updated_at_s=1.7e9),
    "localisation_list": LocalisationList(robots=(
        LocalisationStatus(robot_id="robot-2", state="lost", confidence=0.2,
                           error="lost: the best candidate's summed trust margin 0.2"),)),
}
GOAL_STATUS = GoalStatus(
    goal_id="0f" * 16,
    robot_id="robot-1",
    target_node=42,
    state="active",
    created_at_s=1.7e9,
    updated_at_s=1.7e9 + 3.5,
    revision=7,
    path_nodes=(3, 4, 42),
    current_node=4,
    next_node=42,
    nodes_remaining=1,
    distance_remaining_m=0.8,
    eta_s=12.5,
    residuals=(GoalResidual(node=4, dx_cm=-1.5, dy_cm=0.7, dtheta_deg=0.2),),
)
EXAMPLES.update(
    {
        "goal_residual": GoalResidual(node=4, dx_cm=-1.5, dy_cm=0.7, dtheta_deg=0.2),
        "goal_status": GOAL_STATUS,
        "goal_get_request": GoalGetRequest(goal_id="g-0001"),
        "goal_list_request": GoalListRequest(state="queued", robot_id="robot-1"),
        "goal_status_list": GoalStatusList(
            goals=(
                GOAL_STATUS,
                GoalStatus(
                    goal_id="g-0002",
                    robot_id="robot-2",
                    target_node=1,
                    state="failed",
                    created_at_s=1.0,
                    updated_at_s=2.0,
                    error=ErrorReply(code="service_missing", message="no recognition workers"),
                ),
            )
        ),
    }
)
NODE_INFO = NodeInfo(
    node_id=3, x_m=1.0, y_m=2.0, theta_rad=0.1, view_pans_rad=(0.0, 0.5236), neighbours=(2, 4),
)
EXAMPLES.update(
    {
        "map_summary": MapSummary(
            n_nodes=72, n_edges=90, models_per_node=12, model_segments_total=123456,
            world_segments=7400, bounds_m=(20.0, 15.0, 2.5), world_seed=0, profile="paper",
            format_version=1,
        ),
        "node_info": NODE_INFO,
        "map_nodes": MapNodes(
            nodes=(NODE_INFO, NodeInfo(
                node_id=4, x_m=0.0, y_m=0.0, theta_rad=0.0,
            )),
            edges=((3, 4),),
        ),
        "navigation_step": NavigationStepReport(
            robot_id="robot-1", goal_id="g1", step=7, stamp_s=1.5e9, node_id=3, view=2,
            scene_lines_px=np.array([[1.0, 2.0, 3.0, 4.0]], np.float32), trusted=False,
            reached=False, scale_error=0.01, out_of_plane_deg=math.nan, position_error_px=-2.5,
            u_x_mps=0.04, u_y_mps=0.0, u_theta_radps=-0.01, angle_deg=-1.0, scale=0.99,
            position_x_px=math.nan, position_y_px=math.nan, model_ref_x_px=320.0,
            model_ref_y_px=240.0, confidence=0.3,
        ),
    }
)

STEP_HISTOGRAM = HistogramSnapshot(name="control_step", upper_bounds_s=(0.1, 0.5, 1.0),
                                   bucket_counts=(3, 5, 1, 0), sum_s=2.75)
EXAMPLES.update(
    {
        "floor_plan": FloorPlan(
            world_seed=0, bounds_m=(20.0, 15.0),
            walls_m=np.array([[[0.0, 0.0], [20.0, 0.0]], [[0.0, 0.0], [0.0, 15.0]]]),
            furniture_m=np.zeros((0, 2, 2), np.float32),
        ),
        "histogram_snapshot": STEP_HISTOGRAM,
        "metrics_report": MetricsReport(service="controller", instance="controller",
                                        received_messages=12, rejected_messages=2,
                                        histograms=(STEP_HISTOGRAM,)),
    }
)

STORED_MAP = StoredMap(name="lab", active=True, n_nodes=72, n_edges=90, world_seed=0,
                       profile="paper", size_bytes=3_800_000, modified_at_s=1.7e9)
EXAMPLES.update(
    {
        "teach_request": TeachRequest(robot_id="robot-1", name="lab", world_seed=0, n_nodes=4,
                                      path_m=((4.1, 7.7), (6.8, 7.7))),
        "teach_status": TeachStatus(job_id="j1", robot_id="robot-1", name="lab", world_seed=0,
                                    state="running", nodes_done=3, nodes_total=72, eta_s=40.0,
                                    created_at_s=1.7e9, updated_at_s=1.7e9),
        "teach_get_request": TeachGetRequest(job_id="j1"),
        "teach_cancel_request": TeachCancelRequest(job_id="j1"),
        "map_chunk": MapChunk(upload_id="j1", name="lab", index=0, total=2,
                              data=np.arange(10, dtype=np.uint8)),
        "stored_map": STORED_MAP,
        "map_chunk_reply": MapChunkReply(upload_id="j1", received=2, stored=STORED_MAP),
        "stored_map_list": StoredMapList(maps=(STORED_MAP,), active="lab"),
        "map_activate_request": MapActivateRequest(name="lab"),
    }
)

EXAMPLES["stereo_frame"] = StereoFrame(  # issue #24: its own failure cases in tests/bus
    robot_id="robot-1", seq=7, stamp_s=12.5, right_stamp_s=12.501, calibration_id="calib-1",
    left=_rng.integers(0, 256, (48, 64), dtype=np.uint8),
    right=_rng.integers(0, 256, (48, 64), dtype=np.uint8))
EXAMPLES["camera_calibration"] = CameraCalibration(
    calibration_id="calib-1", focal_px=500.0, cx_px=320.0, cy_px=240.0, baseline_m=0.12,
    doffs_px=0.0, width_px=640, height_px=480)
EXAMPLES["rendered_frame"] = RenderedFrame(frame=EXAMPLES["stereo_frame"])
EXAMPLES["stereo_view"] = StereoView(
    robot_id="robot-1", seq=7, stamp_s=12.5, left=_rng.integers(0, 256, (48, 64), np.uint8),
    lines_px=np.array([[1, 2, 30, 40], [5, 5, 5, 30]], np.float32),
    lifted=np.array([True, False]))
TRAFFIC_HOLD = TrafficHold(robot_id="robot-1", nodes=(3, 4), resources=("node 3", "edge 3-4",
                                                                       "node 4"),
                           reported_s_ago=0.4)
EXAMPLES.update(
    {
        "traffic_hold": TRAFFIC_HOLD,
        "traffic_wait": TrafficWait(robot_id="robot-2", waits_for=("robot-1",)),
        "traffic_state": TrafficState(holds=(TRAFFIC_HOLD,), waits=(
            TrafficWait(robot_id="robot-2", waits_for=("robot-1",)),), deadlock=(),
            waits_total=3, wait_s_total=12.5, deadlocks_total=1),
    }
)


def test_table_covers_every_message_type() -> None:
    assert set(EXAMPLES) == set(codec.message_types())


@pytest.mark.parametrize("tag", sorted(EXAMPLES))
def test_round_trip(tag: str) -> None:
    msg = EXAMPLES[tag]
    assert tag == msg.TYPE
    back = decode(encode(msg), expected=type(msg))
    assert type(back) is type(msg)
    assert back == msg
    assert encode(back) == encode(msg)  # stable bytes


def test_arrays_are_float32_read_only_and_exact() -> None:
    back = decode(encode(SCENE), expected=Scene)
    assert back.lines_px.dtype == np.float32 and back.lines_px.shape == (300, 4)
    np.testing.assert_array_equal(back.lines_px, _LINES.astype(np.float32))
    assert not back.lines_px.flags.writeable
    assert not SCENE.lines_px.flags.writeable
    with pytest.raises(ValueError):
        back.lines_px[0, 0] = 1.0


def test_construction_copies_the_producers_array() -> None:
    lines = np.zeros((2, 4), dtype=np.float32)
    scene = Scene(robot_id="r", stamp_s=0.0, pan_rad=0.0, lines_px=lines)
    lines[0, 0] = 5.0
    assert scene.lines_px[0, 0] == 0.0


def test_defaults_and_coercion() -> None:
    odo = Odometry(x_m=1, y_m=np.float32(2.5), theta_rad=0, stamp_s=0)
    assert odo.cmd_seq is None and isinstance(odo.x_m, float) and odo.y_m == 2.5
    plan = Plan(start_node=1, target_node=3, path_nodes=[1, 2, 3])
    assert plan.path_nodes == (1, 2, 3)
    job = RecognitionJob(job_id="j", scene_lines_px=[[0, 0, 1, 1]], node_id=0, view=0, angle_rad=0)
    assert job.params == {} and job.scene_lines_px.dtype == np.float32


def test_expected_accepts_a_tag_or_a_tuple() -> None:
    err = ErrorReply(code="x", message="y")
    assert decode(encode(err), expected="error_reply") == err
    assert decode(encode(err), expected=(GoalStatus, ErrorReply)) == err
    with pytest.raises(WireError, match="expected goal_status, got error_reply"):
        decode(encode(err), expected=GoalStatus)
    with pytest.raises(TypeError):
        decode(encode(err), expected="no_such_type")


def test_old_receivers_ignore_unknown_fields_and_new_ones_fill_defaults() -> None:
    raw = msgpack.unpackb(encode(EXAMPLES["odometry"]))
    raw["body"]["added_later_m"] = 3.0
    del raw["body"]["cmd_seq"]
    back = decode(msgpack.packb(raw), expected=Odometry)
    assert back.cmd_seq is None and back.x_m == 1.0


# --- construction-time validation -----------------------------------------------------------


@pytest.mark.parametrize(
    "build",
    [
        lambda: Scene(robot_id="a/b", stamp_s=0, pan_rad=0, lines_px=np.zeros((1, 4))),
        lambda: Scene(robot_id="r", stamp_s=0, pan_rad=0, lines_px=np.zeros((1, 3))),
        lambda: Scene(robot_id="r", stamp_s=math.nan, pan_rad=0, lines_px=np.zeros((1, 4))),
        lambda: Scene(robot_id="r", stamp_s=0, pan_rad=0, lines_px=np.full((1, 4), np.inf)),
        lambda: Scene(robot_id="r", stamp_s="0", pan_rad=0, lines_px=np.zeros((1, 4))),
        lambda: Scene(robot_id="r", stamp_s=0, pan_rad=0, lines_px=np.zeros((1, 4), complex)),
        lambda: CaptureRequest(robot_id="r", pan_rad=0, want_model=1),
        lambda: VelocityCommand(vx_mps=0, vy_mps=0, omega_radps=0, stamp_s=0, seq=-1),
        lambda: VelocityCommand(vx_mps=True, vy_mps=0, omega_radps=0, stamp_s=0, seq=0),
        lambda: GoalRequest(robot_id="r", target_node=1.0),
        lambda: dataclasses.replace(GOAL_STATUS, state="flying"),
        lambda: Plan(start_node=0, target_node=2, path_nodes=(1, 2)),
        lambda: RecognitionReply(job_id="j", worker_id="w", result={"name": "text"}),
        lambda: RecognitionReply(job_id="j", worker_id="w", result={1: 0.5}),
        lambda: CaptureReply(scene=EXAMPLES["compass"]),
        lambda: HistogramSnapshot(name="control_step", upper_bounds_s=(1.0, 0.5),
                                  bucket_counts=(0, 0, 0), sum_s=0.0),
        lambda: HistogramSnapshot(name="control_step", upper_bounds_s=(0.5,),
                                  bucket_counts=(1,), sum_s=0.0),
        lambda: HistogramSnapshot(name="cpu_time", upper_bounds_s=(0.5,),
                                  bucket_counts=(1, 0), sum_s=0.0),
        lambda: FloorPlan(world_seed=0, bounds_m=(1.0, 1.0), walls_m=np.zeros((1, 2, 3)),
                          furniture_m=np.zeros((0, 2, 2))),
    ],
)
def test_construction_rejects(build) -> None:
    with pytest.raises(FieldError):
        build()


# --- decode-time rejection ------------------------------------------------------------------


def _envelope(body: dict, tag: str = "compass", v: object = SCHEMA_VERSION) -> bytes:
    return msgpack.packb({"v": v, "type": tag, "body": body}, use_bin_type=True)


def _scene_body(**lines_desc) -> dict:
    desc = {"dtype": "float32", "shape": [2, 4], "data": bytes(32)} | lines_desc
    return {"robot_id": "r", "stamp_s": 0.0, "pan_rad": 0.0, "lines_px": desc}


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        (b"", "not a msgpack"),
        (b"\xc1", "not a msgpack"),
        (b"\x93\x01\x02", "not a msgpack"),  # truncated array
        (msgpack.packb([1, 2]), "must be a msgpack map"),
        (msgpack.packb({"type": "compass", "body": {}}), "version"),
        (_envelope({}, v=2), "version 2 is not supported"),
        (_envelope({}, v=True), "version"),
        (_envelope({}, tag="nonsense"), "unknown message type"),
        (msgpack.packb({"v": 1, "type": "compass", "body": [1]}), "'body' must be a map"),
        (_envelope({"theta_rad": 1.0}), "missing field 'stamp_s'"),
        (_envelope({"theta_rad": "1.0", "stamp_s": 0.0}), r"compass.theta_rad: expected float"),
        (_envelope({"theta_rad": float("inf"), "stamp_s": 0.0}), "finite"),
        (_envelope(_scene_body(dtype="float64", data=bytes(64)), "scene"), "expected float32"),
        (_envelope(_scene_body(dtype="complex64"), "scene"), "dtype 'complex64' not in"),
        (_envelope(_scene_body(data=bytes(31)), "scene"), "needs 32 bytes, got 31"),
        (_envelope(_scene_body(shape=[2**39, 2**39]), "scene"), "needs"),
        (_envelope(_scene_body(shape=[-2, -4]), "scene"), "bad array shape"),
        (_envelope(_scene_body(shape=[1] * 9), "scene"), "bad array shape"),
        (_envelope(_scene_body(shape=[2, 2, 2], data=bytes(32)), "scene"), r"shape \(2, 2, 2\)"),
        (_envelope(_scene_body(shape="2x4"), "scene"), "bad array shape"),
        (_envelope(_scene_body(data="text"), "scene"), "data must be bytes"),
        (_envelope(_scene_body(extra=1), "scene"), "exactly"),
        (
            _envelope(
                {"robot_id": "r", "pan_rad": 0.0, "want_model": 1},
                "capture_request",
            ),
            "expected bool",
        ),
        (
            _envelope(
                {
                    "job_id": "j",
                    "worker_id": "w",
                    "result": {"m": {"dtype": "bool", "shape": [2], "data": b"\x01\x07"}},
                },
                "recognition_reply",
            ),
            "bool array",
        ),
        (
            _envelope({"goals": [{"goal_id": "g"}]}, "goal_status_list"),
            r"goal_status_list.goals: \[0\]: goal_status: missing field",
        ),
        (_envelope({"robot_id": "../*", "target_node": 1}, "goal_request"), "invalid id"),
        (_envelope({"robot_id": "r", "target_node": 2**64 - 1}, "goal_request"), "int64"),
    ],
)
def test_decode_rejects(payload: bytes, match: str) -> None:
    with pytest.raises(WireError, match=match):
        decode(payload, expected=tuple(codec.message_types()))


def test_size_limit_is_checked_before_parsing() -> None:
    payload = encode(SCENE)
    assert decode(payload, expected=Scene, max_bytes=len(payload)) == SCENE
    with pytest.raises(WireError, match="over the"):
        decode(payload, expected=Scene, max_bytes=len(payload) - 1)
    with pytest.raises(WireError, match="over the"):
        decode(b"\xc1" * 100, expected=Scene, max_bytes=10)  # never parsed
    with pytest.raises(WireError, match="over the"):
        encode(SCENE, max_bytes=1000)


def test_non_bytes_payload_is_a_wire_error() -> None:
    with pytest.raises(WireError):
        decode("text", expected=Scene)  # type: ignore[arg-type]


# --- fuzzing: bad bytes raise WireError and nothing else --------------------------------------


def _decode_any(payload: bytes) -> None:
    with contextlib.suppress(WireError):
        decode(payload, expected=tuple(codec.message_types()))


def test_fuzz_random_bytes() -> None:
    rng = np.random.default_rng(1)
    for _ in range(3000):
        n = int(rng.integers(0, 200))
        _decode_any(rng.integers(0, 256, size=n, dtype=np.uint8).tobytes())


def test_fuzz_mutated_valid_payloads() -> None:
    rng = np.random.default_rng(2)
    seeds = [encode(m) for m in EXAMPLES.values() if len(encode(m)) < 20000]
    decoded_ok = 0
    for i in range(4000):
        buf = bytearray(seeds[i % len(seeds)])
        for _ in range(int(rng.integers(1, 4))):
            op = rng.integers(0, 3)
            pos = int(rng.integers(0, len(buf)))
            if op == 0:
                buf[pos] = int(rng.integers(0, 256))
            elif op == 1:
                del buf[pos : pos + int(rng.integers(1, 8))]
            else:
                buf[pos:pos] = rng.bytes(int(rng.integers(1, 8)))
        try:
            decode(bytes(buf), expected=tuple(codec.message_types()))
            decoded_ok += 1
        except WireError:
            pass
    # Most mutations land in array data or floats and still decode: the fuzzer reached deep.
    assert 0 < decoded_ok < 4000


def test_fuzz_structured_values() -> None:
    """Valid msgpack of the wrong shapes in every field of every type."""
    junk = [None, True, -1, 2**63, 1.5, float("nan"), "", "x" * 3000, b"\x00", [], [1, "a"], {}]
    junk += [{"dtype": "float32", "shape": [1], "data": b"\x00" * 4}, {"k": [None]}]
    for msg in EXAMPLES.values():
        body = msgpack.unpackb(encode(msg))["body"]
        for name in body:
            for value in junk:
                _decode_any(_envelope(body | {name: value}, msg.TYPE))
