"""Durable goals (issue #7): the controller as a real process, SIGKILLed mid-mission with one
goal active and two queued, then started again on the same state directory: all three end
`succeeded`, in order, with their residuals, the ones measured before the kill included.

The rest of the system (router, planner, base, sensor, two recognition workers) runs in this
process on a three-node stretch of world 0's corridor, `none` profile, lockstep: the test is
about the store and the resume, and each hop takes a few control steps.
"""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import pytest

from shared.bus import keys
from shared.bus.schemas import GoalGetRequest, GoalRequest, GoalStatus
from shared.sim.mapbuild import save_built
from tests.support.scripted_system import ROBOT, StatusLog, real_services
from tests.support.service_harness import PYTHON, REPO, child_env, corridor_stretch
from tests.support.wait import wait_until

INSTANCE = "controller-durable"
STATUS_WAIT_S = 240.0  #: a whole mission on a loaded machine; far less when idle


@pytest.fixture(scope="module")
def short_corridor(tmp_path_factory, world0) -> Path:
    """Nodes 0-1-2, 0.8 m apart, mid-corridor (depth ahead both ways), edges 0-1 and 1-2
    only: a goal from one end to the other has a node on the way to kill the controller at."""
    path = tmp_path_factory.mktemp("map") / "short-corridor.snmap"
    save_built(corridor_stretch(world0, 3, 1.6, edge_radius_m=1.0), path)
    return path


class ControllerProcess:
    """``python -m services.controller`` joined to the test's router, logging to a file."""

    def __init__(self, router, state_dir: Path, log_path: Path) -> None:
        self.env = child_env(router, STEREONAV_STATE_DIR=str(state_dir),
                             STEREONAV_INSTANCE=INSTANCE, STEREONAV_PROFILE="none")
        self.log_path = log_path
        self.proc: subprocess.Popen | None = None

    def start(self) -> None:
        with open(self.log_path, "ab") as out:
            self.proc = subprocess.Popen([PYTHON, "-m", "services.controller"], env=self.env,
                                         cwd=REPO, stdout=out, stderr=subprocess.STDOUT)

    def kill(self) -> None:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGKILL)
        assert self.proc.wait(timeout=10) == -signal.SIGKILL

    def stop(self) -> int | None:
        if self.proc is None or self.proc.poll() is not None:
            return None if self.proc is None else self.proc.returncode
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")[-4000:]


def ask_until_answered(client, key: str, msg, timeout_s: float = 60.0) -> GoalStatus:
    """The controller's answer, asking again while no controller serves."""
    from services.common import ServiceError, request

    def answer() -> GoalStatus | None:
        try:
            return request(client, key, msg, GoalStatus, timeout_s=2.0)
        except ServiceError as e:
            if e.code != "timeout":
                raise
            return None

    return wait_until(answer, timeout_s, interval_s=0.0, message=f"no controller answers {key}")


def test_goals_survive_a_sigkilled_controller(short_corridor: Path, world0, tmp_path) -> None:
    state_dir = tmp_path / "state"
    with real_services(short_corridor, world0, "none") as (router, client):
        controller = ControllerProcess(router, state_dir, tmp_path / "controller.log")
        status = StatusLog(client)
        try:
            controller.start()
            targets = (2, 1, 0)  # 0 -> 1 -> 2, then 2 -> 1, then 1 -> 0
            goals = [ask_until_answered(client, keys.CONTROLLER_GOAL_SUBMIT,
                                        GoalRequest(robot_id=ROBOT, target_node=t))
                     for t in targets]
            first = goals[0].goal_id
            # SIGKILL once the first goal has reached node 1: on its way to node 2
            with status.cond:
                assert status.cond.wait_for(
                    lambda: any(g.residuals for g in status.by_goal.get(first, [])),
                    STATUS_WAIT_S), controller.log()
            controller.kill()
            before = status.history(first)[-1]
            assert before.state == "active", before
            assert [r.node for r in before.residuals] == [1], before
            for g in goals[1:]:
                assert [s.state for s in status.history(g.goal_id)] == ["queued"]

            controller.start()
            again = ask_until_answered(client, keys.CONTROLLER_GOAL_GET,
                                       GoalGetRequest(goal_id=first))
            assert again.state in ("active", "succeeded")
            assert again.residuals[:1] == before.residuals  # measured before the kill, kept
            finals = [status.wait(g.goal_id, "succeeded", timeout_s=STATUS_WAIT_S)
                      for g in goals]
            assert controller.stop() == 0, controller.log()
        finally:
            controller.stop()
            status.sub.undeclare()

    assert [f.path_nodes for f in finals] == [(0, 1, 2), (2, 1), (1, 0)]
    for f in finals:
        assert [r.node for r in f.residuals] == list(f.path_nodes[1:])
        for r in f.residuals:  # the noise-free sensor: the visual loops end close
            assert abs(r.dx_cm) < 10 and abs(r.dy_cm) < 10 and abs(r.dtheta_deg) < 1.0, f
    # in order: each goal became active only after the one before it ended
    for done, nxt in zip(finals, finals[1:], strict=False):
        started = next(s for s in status.history(nxt.goal_id) if s.state == "active")
        assert done.updated_at_s <= started.updated_at_s
    assert "resum" in (tmp_path / "controller.log").read_text()
