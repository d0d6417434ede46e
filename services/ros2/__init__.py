"""The ros2 bridge service: stereonav's robots as ROS 2 topics on rmw_zenoh's keys, and goal
poses from ROS 2 (DESIGN §13; docs/ros2.md)."""

from services.ros2.service import Ros2Bridge, Ros2Settings, run

__all__ = ["Ros2Bridge", "Ros2Settings", "run"]
