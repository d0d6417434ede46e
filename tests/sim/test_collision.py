"""Robots are solid (DESIGN §12): footprints that overlap are a collision, recorded once per
contact with both robots, the time and the place."""

from __future__ import annotations

import pytest

from services.base.service import FleetContacts
from shared.bus.schemas import TruthPose
from shared.method.geometry import Pose2D
from shared.sim.collision import FOOTPRINT_RADIUS_M, CollisionLog, contacts
from shared.sim.crowd import ROBOT_SIZE_M


def test_the_footprint_covers_the_robot_body_at_any_heading() -> None:
    half_diagonal_m = (ROBOT_SIZE_M[0] ** 2 + ROBOT_SIZE_M[1] ** 2) ** 0.5 / 2
    assert half_diagonal_m <= FOOTPRINT_RADIUS_M < half_diagonal_m + 0.05


def test_contacts_names_both_robots_the_time_and_the_midpoint() -> None:
    poses = {"r2": Pose2D(1.0, 0.0, 0.0), "r1": Pose2D(0.5, 0.0, 1.0),
             "r3": Pose2D(5.0, 5.0, 0.0)}
    [c] = contacts(poses, 12.5)
    assert (c.robot_a, c.robot_b, c.time_s) == ("r1", "r2", 12.5)
    assert (c.x_m, c.y_m) == pytest.approx((0.75, 0.0))
    assert c.distance_m == pytest.approx(0.5)


def test_footprints_just_apart_do_not_collide() -> None:
    gap_m = 2 * FOOTPRINT_RADIUS_M
    assert contacts({"a": Pose2D(0, 0, 0), "b": Pose2D(gap_m + 1e-6, 0, 0)}, 0.0) == []
    assert len(contacts({"a": Pose2D(0, 0, 0), "b": Pose2D(gap_m - 1e-3, 0, 0)}, 0.0)) == 1


def test_a_contact_is_one_collision_until_the_robots_part() -> None:
    log = CollisionLog()
    apart, touching = Pose2D(3.0, 0.0, 0.0), Pose2D(0.4, 0.0, 0.0)
    origin = Pose2D(0.0, 0.0, 0.0)
    assert log.observe({"a": origin, "b": apart}, 0.0) == []
    assert len(log.observe({"a": origin, "b": touching}, 0.1)) == 1
    assert log.observe({"a": origin, "b": touching}, 0.2) == []  # still the same contact
    assert log.observe({"a": origin}, 0.3) == []  # b not heard from: the contact stays open
    assert log.observe({"a": origin, "b": touching}, 0.4) == []
    assert log.observe({"a": origin, "b": apart}, 0.5) == []
    [again] = log.observe({"a": origin, "b": touching}, 0.6)
    assert again.time_s == 0.6
    assert [c.time_s for c in log.collisions] == [0.1, 0.6]


def test_a_base_records_its_own_collisions_only() -> None:
    fleet = FleetContacts("r1")
    fleet.note("r2", TruthPose(x_m=0.3, y_m=0.0, theta_rad=0.0, stamp_s=1.0))
    fleet.note("r3", TruthPose(x_m=9.0, y_m=0.0, theta_rad=0.0, stamp_s=1.0))
    fleet.note("r4", TruthPose(x_m=9.2, y_m=0.0, theta_rad=0.0, stamp_s=1.0))  # r3 and r4
    fleet.note("r1", TruthPose(x_m=50.0, y_m=0.0, theta_rad=0.0, stamp_s=1.0))  # our own echo
    [c] = fleet.check(Pose2D(0.0, 0.0, 0.0), 2.0)
    assert (c.robot_a, c.robot_b, c.time_s) == ("r1", "r2", 2.0)
    assert fleet.check(Pose2D(0.0, 0.0, 0.0), 2.1) == []
