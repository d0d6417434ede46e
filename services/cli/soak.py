"""``stereonav soak``: goals sent without pause while a random service is SIGKILLed every few
seconds, and at the end nothing lost (issue #26 item 5, DESIGN §8).

The whole system runs as ``stereonav up`` starts it (`services.cli.launcher`), its children
supervised. Each robot always has one goal on the way: a random target, POSTed through the
gateway with its own Idempotency-Key, the same key on every retry until an answer comes (the
gateway, the controller or the router may be dead at that moment). Every `kill_every_s` a
random supervised child — the router included — gets SIGKILL and the supervisor restarts it.
When the time is up the soak stops sending, waits for every accepted goal to end, stops the
system and reads the goal store itself (`check_store`): every goal the gateway accepted is in
it and final, no key made a second goal, and ``PRAGMA integrity_check`` says ok.
"""

from __future__ import annotations

import json
import logging
import random
import sqlite3
import time
import uuid
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import httpx

from services.cli.launcher import LaunchError, LocalSystem
from services.common.goals.statefile import STATE_FILE

log = logging.getLogger(__name__)

FINAL_STATES = frozenset({"succeeded", "failed", "canceled"})


def check_store(path: Path, accepted: Mapping[str, str], robots: set[str]) -> dict:
    """What the goal store at `path` holds against what the soak was told (`accepted`:
    Idempotency-Key -> the goal id the gateway answered): `lost` (accepted, not in the store),
    `not_final`, `duplicated` (a key whose kept goal is not the one answered, a goal answered to
    two keys, or a goal of the soak's `robots` with no waypoints that no answer named — a
    retry that made a second goal; goals with waypoints are traffic control's own, parking or
    moving aside), `integrity` (``PRAGMA integrity_check``'s rows) and `ok`."""
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        integrity = [r[0] for r in con.execute("PRAGMA integrity_check")]
        rows = con.execute("SELECT goal_id, robot_id, state, body FROM goals").fetchall()
        keys = dict(con.execute("SELECT key, goal_id FROM idempotency").fetchall())
    finally:
        con.close()
    states = {g: s for g, _, s, _ in rows}
    answered = set(accepted.values())
    lost = sorted(g for g in answered if g not in states)
    not_final = sorted(g for g in answered if g in states and states[g] not in FINAL_STATES)
    duplicated = sorted(
        {f"key {k}" for k, g in accepted.items() if keys.get(k, g) != g}
        | {f"goal {g}" for g, n in Counter(accepted.values()).items() if n > 1}
        | {f"goal {g}" for g, robot, _, body in rows
           if robot in robots and g not in answered and not json.loads(body).get("waypoints")})
    traffic = sum(1 for g, robot, _, body in rows
                  if robot in robots and g not in answered and json.loads(body).get("waypoints"))
    return {
        "accepted": len(accepted), "in_store": len(rows), "traffic_goals": traffic,
        "lost": lost, "not_final": not_final, "duplicated": duplicated,
        "integrity": integrity,
        "ok": not lost and not not_final and not duplicated and integrity == ["ok"],
    }


@dataclass
class _Robot:
    robot_id: str
    key: str | None = None  # the key of the goal on the way
    target: int = -1


@dataclass
class Soak:
    """One soak run against a started `system` (`n_nodes` nodes on its map)."""

    system: LocalSystem
    n_nodes: int
    minutes: float
    kill_every_s: float
    rng: random.Random
    drain_s: float = 600.0  #: how long the end waits for the accepted goals to end [s]
    say: Callable[[str], None] = print
    accepted: dict[str, str] = field(default_factory=dict)
    kills: list[tuple[float, str]] = field(default_factory=list)
    retries: int = 0

    def run(self) -> dict:
        robots = [_Robot(r) for r in self.system.config.robot_ids()]
        t0 = time.monotonic()
        end, next_kill = t0 + 60.0 * self.minutes, t0 + self.kill_every_s
        with httpx.Client(base_url=self.system.gateway_url,
                          headers=self.system.auth_headers(), timeout=5.0) as http:
            while time.monotonic() < end:
                for robot in robots:
                    self._tend(http, robot, send=True)
                if time.monotonic() >= next_kill:
                    self._kill(time.monotonic() - t0)
                    next_kill += self.kill_every_s
                time.sleep(0.5)
            self.say(f"soak: {len(self.accepted)} goals accepted, {len(self.kills)} kills; "
                     "waiting for every goal to end ...")
            drain_end = time.monotonic() + self.drain_s
            while time.monotonic() < drain_end:
                for robot in robots:
                    self._tend(http, robot, send=False)
                if all(r.key is None for r in robots):
                    break
                time.sleep(0.5)
            states = Counter(self._state(http, g) for g in self.accepted.values())
        return {"minutes": self.minutes, "robots": len(robots),
                "kill_every_s": self.kill_every_s, "kills": len(self.kills),
                "killed": dict(Counter(name for _, name in self.kills)),
                "retries": self.retries, "states": dict(states),
                "time_s": round(time.monotonic() - t0, 1)}

    def _tend(self, http: httpx.Client, robot: _Robot, *, send: bool) -> None:
        """The robot's goal on the way: POSTed (again, same key) until answered, watched until
        final; then, while `send`, the next one."""
        if robot.key is not None and robot.key not in self.accepted:
            self._post(http, robot)
        elif robot.key is not None:
            state = self._state(http, self.accepted[robot.key])
            if state in FINAL_STATES:
                robot.key = None
        if robot.key is None and send:
            robot.target = self.rng.choice([n for n in range(self.n_nodes) if n != robot.target])
            robot.key = f"soak-{uuid.uuid4().hex}"
            self._post(http, robot)

    def _post(self, http: httpx.Client, robot: _Robot) -> None:
        assert robot.key is not None
        try:
            r = http.post("/api/v1/goals", json={"robot_id": robot.robot_id,
                                                 "target_node": robot.target},
                          headers={"Idempotency-Key": robot.key})
        except httpx.HTTPError:
            self.retries += 1
            return
        if r.status_code in (200, 201, 202):
            self.accepted[robot.key] = r.json()["goal_id"]
        elif r.status_code >= 500:  # a service restarting: the same key again later
            self.retries += 1
        else:  # refused for good (a bad request is the soak's bug): say so, send another
            self.say(f"soak: goal for {robot.robot_id} refused: {r.status_code} {r.text[:200]}")
            robot.key = None

    @staticmethod
    def _state(http: httpx.Client, goal_id: str) -> str:
        try:
            r = http.get(f"/api/v1/goals/{goal_id}")
        except httpx.HTTPError:
            return "unknown"
        return r.json().get("state", "unknown") if r.status_code == 200 else "unknown"

    def _kill(self, at_s: float) -> None:
        assert self.system.supervisor is not None
        name = self.rng.choice(sorted(self.system.supervisor.children))
        try:
            self.system.kill(name)
        except (LaunchError, ProcessLookupError):  # restarting just now: the next one
            return
        self.kills.append((at_s, name))
        self.say(f"soak: {at_s:7.1f} s: SIGKILL {name}")


def run_soak(system: LocalSystem, *, minutes: float, kill_every_s: float, seed: int,
             drain_s: float, say: Callable[[str], None] = print) -> dict:
    """Soak the started `system`, stop it, and check its goal store: the counts and the
    checks (`ok`)."""
    soak = Soak(system, system.n_nodes, minutes, kill_every_s, random.Random(seed),
                drain_s=drain_s, say=say)
    try:
        result = soak.run()
    finally:
        codes = system.stop()
    result["restarts"] = {n: c.restarts for n, c in (system.supervisor.children.items()
                                                     if system.supervisor else ())
                          if c.restarts}
    result["stop_codes"] = codes
    result["store"] = check_store(system.config.resolved_state_dir() / STATE_FILE,
                                  soak.accepted, set(system.config.robot_ids()))
    result["ok"] = result["store"]["ok"]
    return result
