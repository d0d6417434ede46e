"""The console's camera picture (issue #24 item 6): GET /api/v1/robots/{id}/camera, the
latest left image with the front end's segments, as PNG; over the in-process backend and over
the bus from a front end's view."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from services.common.model_overlay import aligned_model_lines
from services.gateway.camera import FLAT_BGR, LIFTED_BGR, MODEL_BGR
from services.gateway.zenoh_backend import ZenohBackend
from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.schemas import StereoModel, StereoView
from shared.bus.session import open_session, start_router
from tests.services.gateway.test_console import browser  # noqa: F401, F811 - the fixture
from tests.services.gateway.test_gateway import VIEWER_TOKEN, World, client_of
from tests.services.ros2.messages import step_report
from tests.support.wait import wait_until

CAMERA = "/api/v1/robots/r1/camera"


def _view(robot_id: str = "r1") -> StereoView:
    left = np.random.default_rng(5).integers(40, 200, (48, 64), dtype=np.uint8)
    return StereoView(robot_id=robot_id, seq=9, stamp_s=3.5, left=left,
                      lines_px=np.array([[5, 10, 50, 10], [20, 20, 20, 40]], np.float32),
                      lifted=np.array([True, False]))


def _decode(png: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    assert image is not None and image.shape == (48, 64, 3)
    return image


def _check_drawing(image: np.ndarray, view: StereoView) -> None:
    assert tuple(image[10, 5:51].mean(axis=0).round()) == LIFTED_BGR  # the lifted row
    assert all(tuple(p) == FLAT_BGR for p in image[20:41, 20])  # the unlifted column
    untouched = np.ones((48, 64), bool)
    untouched[10, 5:51] = untouched[20:41, 20] = False
    for c in range(3):  # grey beneath, the same pixels as the view's left image
        np.testing.assert_array_equal(image[..., c][untouched], view.left[untouched])


def test_the_camera_is_the_left_image_with_its_segments() -> None:
    world = World()
    view = world.backend.views["r1"] = _view()
    r = world.client.get(CAMERA)
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert (r.headers["x-stereonav-seq"], r.headers["cache-control"]) == ("9", "no-store")
    _check_drawing(_decode(r.content), view)
    plain = _decode(world.client.get(CAMERA, params={"segments": "false"}).content)
    for c in range(3):
        np.testing.assert_array_equal(plain[..., c], view.left)
    # a viewer may look; nobody without a token may
    assert client_of(world.backend, VIEWER_TOKEN).get(CAMERA).status_code == 200
    assert client_of(world.backend, None).get(CAMERA).status_code == 401


def test_no_view_is_no_content_saying_why() -> None:
    r = World().client.get("/api/v1/robots/r2/camera")
    assert r.status_code == 204 and r.content == b""
    assert "no camera view of r2" in r.headers["x-stereonav-reason"]


def test_over_the_bus_the_view_is_the_front_end_s() -> None:
    view = _view("robot-1")
    with start_router() as router, open_session(router.client_settings()) as session:
        backend = ZenohBackend(session, timeout_s=2.0)
        try:
            client = client_of(backend)
            r = client.get("/api/v1/robots/robot-1/camera")  # no front end: sensor mode lines
            assert r.status_code == 204 and "sensor mode images" in r.headers[
                "x-stereonav-reason"]
            server = session.declare_queryable(keys.robot_stereo_view("robot-1"),
                                               lambda q: q.reply(q.key_expr, encode(view)))
            r = client.get("/api/v1/robots/robot-1/camera")
            server.undeclare()
        finally:
            backend.close()
    assert r.status_code == 200
    image = _decode(r.content)
    _check_drawing(image, view)


def test_the_console_shows_the_selected_robot_s_camera(browser) -> None:  # noqa: F811
    """A real headless Chromium on the console over the in-process backend: the pane shows
    r1's picture (the same pixels the endpoint draws) and hides once there is none."""
    from services.gateway.main import create_app
    from tests.services.gateway.test_gateway import OPERATOR_TOKEN, TOKENS
    from tests.support.gateway_server import serving

    world = World()
    view = world.backend.views["r1"] = _view()
    with serving(create_app(world.backend, TOKENS)) as url:
        page = browser.new_page()
        errors: list[str] = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        try:
            page.goto(f"{url}/ui/#token={OPERATOR_TOKEN}")
            page.wait_for_selector("#camera-pane:not([hidden])", timeout=20_000)
            page.wait_for_function("document.querySelector('#camera').naturalWidth === 64",
                                   timeout=20_000)
            assert page.get_attribute("#camera", "data-robot") == "r1"
            assert page.get_attribute("#camera", "data-seq") == "9"
            # the pixels the page shows, read back through a canvas (RGBA)
            rgba = page.evaluate("""() => {
                const img = document.querySelector('#camera');
                const c = document.createElement('canvas');
                c.width = img.naturalWidth; c.height = img.naturalHeight;
                const g = c.getContext('2d'); g.drawImage(img, 0, 0);
                return Array.from(g.getImageData(0, 0, c.width, c.height).data);
            }""")
            shown = np.array(rgba, np.uint8).reshape(48, 64, 4)[..., 2::-1]  # RGBA -> BGR
            _check_drawing(shown, view)
            del world.backend.views["r1"]  # no view any more: the pane goes
            page.wait_for_selector("#camera-pane", state="hidden", timeout=20_000)
        finally:
            page.close()
    assert errors == []  # a robot without a picture is no error in the browser either


def test_the_matched_model_is_drawn_where_the_step_on_this_scene_put_it() -> None:
    """Over the bus: a step report whose scene is the view's lines names model 2/1; the
    planner serves it; the picture has it in red where ``aligned_model_lines`` puts it, and
    a step on another scene leaves the picture without it."""
    left = np.full((480, 640), 128, np.uint8)
    view = StereoView(robot_id="robot-1", seq=4, stamp_s=1.0, left=left,
                      lines_px=np.array([[10, 400, 600, 400]], np.float32),
                      lifted=np.array([False]))
    model = np.array([[[-0.3, 0.1, 2.0], [0.3, 0.1, 2.0]],
                      [[-0.3, -0.2, 2.0], [-0.3, 0.1, 2.0]]], np.float32)
    stored = StereoModel(robot_id="robot-1", stamp_s=0.0, pan_rad=0.0,
                         segments_cam_m=model,
                         node_id=2, view=1)
    step = step_report(robot_id="robot-1", scene_lines_px=view.lines_px, node_id=2, view=1,
                       angle_deg=0.0, scale=1.1, position_x_px=330.0, position_y_px=250.0,
                       model_ref_x_px=320.0, model_ref_y_px=240.0)
    with start_router() as router, open_session(router.client_settings()) as session:
        servers = [session.declare_queryable(keys.robot_stereo_view("robot-1"),
                                             lambda q: q.reply(q.key_expr, encode(view))),
                   session.declare_queryable(keys.planner_model(2, 1),
                                             lambda q: q.reply(q.key_expr, encode(stored)))]
        backend = ZenohBackend(session, timeout_s=2.0)
        try:
            client = client_of(backend)
            first = client.get("/api/v1/robots/robot-1/camera")  # starts watching the steps
            assert first.headers["x-stereonav-model"] == ""
            publisher = session.declare_publisher(keys.controller_step("robot-1"))
            wait_until(lambda: publisher.matching_status.matching, 5.0,
                       message="the gateway's step subscriber")
            publisher.put(encode(replace(step, scene_lines_px=view.lines_px + 1)))  # not this
            wait_until(lambda: backend._steps.get("robot-1") is not None, 5.0,
                       message="the first step report")
            other = client.get("/api/v1/robots/robot-1/camera")
            publisher.put(encode(step))
            wait_until(lambda: backend._steps["robot-1"].scene_lines_px[0, 0] == 10, 5.0,
                       message="the second step report")
            r = client.get("/api/v1/robots/robot-1/camera")
            publisher.undeclare()
        finally:
            backend.close()
            for s in servers:
                s.undeclare()
    assert other.headers["x-stereonav-model"] == ""
    assert not np.any(np.all(_decode_any(other.content) == MODEL_BGR, axis=-1))
    assert r.headers["x-stereonav-model"] == "model 2/1"
    image = _decode_any(r.content)
    expected = aligned_model_lines(model, step)
    assert len(expected) == 2
    for x1, y1, x2, y2 in expected:  # the middle of each model line is red
        u, v = int(round((x1 + x2) / 2)), int(round((y1 + y2) / 2))
        assert tuple(image[v, u]) == MODEL_BGR, (u, v)
    red = np.all(image == MODEL_BGR, axis=-1)
    assert 100 < red.sum() < 400  # two lines of about 180 and 90 px, nothing else


def _decode_any(png: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None
    return image
