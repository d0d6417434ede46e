"""The console's camera picture (issue #24 item 6): GET /api/v1/robots/{id}/camera, the
latest left image with the front end's segments, as PNG; over the in-process backend and over
the bus from a front end's view."""

from __future__ import annotations

import cv2
import numpy as np

from services.gateway.camera import FLAT_BGR, LIFTED_BGR
from services.gateway.zenoh_backend import ZenohBackend
from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.schemas import StereoView
from shared.bus.session import open_session, start_router
from tests.services.gateway.test_console import browser  # noqa: F401, F811 - the fixture
from tests.services.gateway.test_gateway import VIEWER_TOKEN, World, client_of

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


def test_no_view_is_a_404_saying_so() -> None:
    r = World().client.get("/api/v1/robots/r2/camera")
    assert r.status_code == 404 and "no camera view of r2" in r.json()["detail"]


def test_over_the_bus_the_view_is_the_front_end_s() -> None:
    view = _view("robot-1")
    with start_router() as router, open_session(router.client_settings()) as session:
        backend = ZenohBackend(session, timeout_s=2.0)
        try:
            client = client_of(backend)
            r = client.get("/api/v1/robots/robot-1/camera")  # no front end: sensor mode lines
            assert r.status_code == 404 and "sensor mode images" in r.json()["detail"]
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
