"""What the goal store keeps besides goals, and what its listings return.

`RobotAnchor` is a robot's row in the store (where its next mission starts, DESIGN §8 "State");
`GoalPage`, `Order` and the cursor are the paginated goal listing (issue #7).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from services.common.goals.model import Goal
from shared.method.geometry import Pose2D


@dataclass(frozen=True)
class RobotAnchor:
    """Where a robot's next mission starts: the node it stood on and what it read there.

    ``view``: the model the node was reached on (the robot faces its view direction); None when
    the robot stood on the node's own pose (its first mission). ``odometry`` and ``compass_rad``
    are the base's readings at that moment, so a restarted controller can bring a robot that
    moved on back to the node. ``map_fingerprint`` names the map the node belongs to.
    """

    node: int
    view: int | None
    odometry: Pose2D
    compass_rad: float
    map_fingerprint: str

    def to_dict(self) -> dict[str, Any]:
        o = self.odometry
        return {"node": self.node, "view": self.view, "x_m": o.x_m, "y_m": o.y_m,
                "theta_rad": o.theta_rad, "compass_rad": self.compass_rad,
                "map_fingerprint": self.map_fingerprint}

    @staticmethod
    def from_dict(d: dict[str, Any]) -> RobotAnchor:
        view = d.get("view")
        return RobotAnchor(int(d["node"]), None if view is None else int(view),
                           Pose2D(float(d["x_m"]), float(d["y_m"]), float(d["theta_rad"])),
                           float(d["compass_rad"]), str(d["map_fingerprint"]))


class Order(StrEnum):
    NEWEST = "newest"  #: last submitted first
    OLDEST = "oldest"  #: submission order


@dataclass(frozen=True)
class GoalPage:
    """One page of a goal listing: ``total`` goals match the filters; ``next_cursor`` (None on
    the last page) continues after this page's last goal, whatever was submitted meanwhile."""

    goals: tuple[Goal, ...]
    total: int
    next_cursor: str | None


def parse_cursor(cursor: str) -> int:
    """A page cursor (the decimal position of the page's last goal); ValueError otherwise."""
    if not isinstance(cursor, str) or not 1 <= len(cursor) <= 18 or not all(
            "0" <= c <= "9" for c in cursor):
        raise ValueError(f"not a page cursor: {cursor!r}")
    return int(cursor)
