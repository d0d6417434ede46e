"""The console draws the reservations (issue #26): the nodes and edges each robot holds and who
waits for whom, from GET /api/v1/traffic and then from the stream's `traffic` events. A real
headless Chromium (Debian's package) driven by Playwright, against the gateway served over an
in-process backend whose reservation table the test changes; skipped, saying why, without
them (as test_console.py)."""

from __future__ import annotations

from services.common.goals.store import GoalStore
from services.gateway.main import create_app
from tests.services.gateway.test_console import browser
from tests.services.gateway.test_gateway import MAP, OPERATOR_TOKEN, TOKENS
from tests.services.gateway.test_traffic import waiting_fleet
from tests.support.gateway_server import serving
from tests.support.in_process_backend import InProcessBackend

__all__ = ["browser"]  # the fixture: Chromium under Playwright, or a skip saying why

WAIT_MS = 20_000


def test_the_floor_plan_shows_who_holds_what_and_who_waits_and_follows_the_stream(
        browser) -> None:
    traffic = waiting_fleet()  # r1 on node 1; r2 on node 0, refused the edge to node 1
    backend = InProcessBackend(GoalStore(), MAP, {}, traffic=traffic.to_wire)
    with serving(create_app(backend, TOKENS)) as url:
        page = browser.new_page()
        try:
            page.goto(f"{url}/ui/#token={OPERATOR_TOKEN}")
            held = '#reservations .held-node[data-robot-id="{}"][data-node-id="{}"]'
            page.wait_for_selector(held.format("r1", 1), state="attached", timeout=WAIT_MS)
            page.wait_for_selector(held.format("r2", 0), state="attached", timeout=WAIT_MS)
            wait = page.locator('#reservations .wait[data-robot-id="r2"]')
            assert wait.get_attribute("data-waits-for") == "r1"
            # r2 waits on node 0 for r1 on node 1: the arrow runs between them
            n0, n1 = page.locator('.node[data-node-id="0"]'), page.locator(
                '.node[data-node-id="1"]')
            assert (wait.get_attribute("x1"), wait.get_attribute("x2")) == (
                n0.get_attribute("cx"), n1.get_attribute("cx"))
            assert page.locator("#reservations .held-edges").count() == 0  # one node each

            # r1 is granted 1-2 and drives on: the stream's traffic event redraws it
            assert traffic.table.request("r1", [1, 2], 0.0).granted
            page.wait_for_selector('#reservations .held-edges[data-robot-id="r1"]',
                                   state="attached", timeout=WAIT_MS)
            assert page.locator(held.format("r1", 2)).count() == 1
            traffic.passed("r1", 2)
            traffic.table.waiting_for.pop("r2", None)  # r2 asked again: it is granted
            assert traffic.table.request("r2", [0, 1], 0.0).granted
            page.wait_for_selector('#reservations .wait', state="detached", timeout=WAIT_MS)
            assert page.locator(held.format("r1", 1)).count() == 0
            assert page.locator(held.format("r2", 1)).count() == 1
        finally:
            page.close()
