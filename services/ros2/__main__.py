"""``python -m services.ros2``: the ROS 2 bridge as a plain process.

Besides the common settings (services.common), it reads

  STEREONAV_ROS_DOMAIN       the ROS 2 domain id to join, 0..232 (default: ROS_DOMAIN_ID,
                             else 0)
  STEREONAV_ROS_CAMERA       comma-separated robots whose stereo camera publishes on ROS 2
  STEREONAV_ROS_LEFT_IMAGE   its topics, ``{ns}`` the robot's ROS name (defaults:
  STEREONAV_ROS_RIGHT_IMAGE  /{ns}/stereo/left/image_rect, /{ns}/stereo/right/image_rect,
  STEREONAV_ROS_LEFT_INFO    /{ns}/stereo/left/camera_info, /{ns}/stereo/right/camera_info)
  STEREONAV_ROS_RIGHT_INFO
"""

import functools
import sys
from collections.abc import Mapping

from services.common import EXIT_CONFIG, main_entry
from services.common.config import ConfigError, resolve_process_environ
from services.ros2 import Ros2Settings, run
from services.ros2.camera import CameraTopics
from shared.bus import rmw_zenoh as rmw
from shared.bus.rmw_zenoh import RmwError


def ros2_settings(environ: Mapping[str, str]) -> Ros2Settings:
    """Ros2Settings from the environment; raises ValueError naming the variable."""
    name = "STEREONAV_ROS_DOMAIN" if environ.get("STEREONAV_ROS_DOMAIN", "").strip() \
        else "ROS_DOMAIN_ID"
    text = environ.get(name, "").strip() or "0"
    try:
        domain_id = int(text, 10)
        rmw.validate_domain(domain_id)
    except (ValueError, RmwError) as e:
        raise ValueError(f"{name}={text!r}: expected a ROS domain id 0..232 ({e})") from None
    robots = tuple(r.strip() for r in environ.get("STEREONAV_ROS_CAMERA", "").split(",")
                   if r.strip())
    defaults = CameraTopics()
    topics = CameraTopics(**{
        f: environ.get(f"STEREONAV_ROS_{f.upper()}", "").strip() or getattr(defaults, f)
        for f in ("left_image", "right_image", "left_info", "right_info")})
    try:
        return Ros2Settings(domain_id=domain_id, camera_robots=robots, camera_topics=topics)
    except (ValueError, RmwError) as e:
        raise ValueError(f"STEREONAV_ROS_CAMERA / STEREONAV_ROS_*_IMAGE / _INFO: {e}") from None


if __name__ == "__main__":
    try:  # the domain, like every setting, from the environment, secrets or --config's file
        settings = ros2_settings(resolve_process_environ("ros2"))
    except (ValueError, ConfigError) as e:
        print(f"stereonav ros2: configuration error: {e}", file=sys.stderr)
        sys.exit(EXIT_CONFIG)
    main_entry("ros2", functools.partial(run, ros=settings))
