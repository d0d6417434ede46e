"""`stereonav up --sensor images` end to end: every service its own process, a front end per
robot making the scenes from rendered pairs, a goal driven over REST and the console's camera
picture (issue #24). Slow: the launch and a mission from pixels."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.system.test_system import ROBOT, corridor_map, launched, run_goal  # noqa: F401

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def system(corridor_map, tmp_path_factory):  # noqa: F811 - the fixture above
    yield from launched(corridor_map, tmp_path_factory, workers=2, start_nodes=[0],
                        sensor="images")


def test_a_goal_is_driven_from_pixels_and_the_console_sees_them(system, http) -> None:
    services = http.get("/api/v1/system").json()["services"]
    assert services["frontend"] == 1 and services["sensor"] == 1
    goal = run_goal(http, 1, timeout_s=300.0)
    assert goal["state"] == "succeeded", goal
    (residual,) = goal["residuals"]
    print(f"images mode, launched: residual {residual}")
    assert abs(residual["dx_cm"]) < 15 and abs(residual["dy_cm"]) < 15
    r = http.get(f"/api/v1/robots/{ROBOT}/camera")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    image = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (480, 640, 3)
    drawn = np.any(image[..., 0] != image[..., 1], axis=None)  # coloured segments on grey
    assert drawn
