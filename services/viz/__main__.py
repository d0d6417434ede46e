"""``python -m services.viz``: the Foxglove view (and recorder) as a plain process.

Besides the common settings (services.common), it reads

  STEREONAV_FOXGLOVE_PORT   WebSocket port (default 8765; ``off``: no server)
  STEREONAV_FOXGLOVE_HOST   address to listen on (default 127.0.0.1; ``0.0.0.0`` in a container)
  STEREONAV_RECORD_PATH     MCAP file to record the bus into (default: none)
  STEREONAV_RECORD_ROS2     ``1``: also its ROS 2 twin, ``<name>.ros2.mcap`` (default 0)
"""

import functools
import sys
from collections.abc import Mapping

from services.common import EXIT_CONFIG, main_entry
from services.common.config import resolve_process_environ
from services.viz import DEFAULT_PORT
from services.viz.service import VizSettings, run


def viz_settings(environ: Mapping[str, str]) -> VizSettings:
    """VizSettings from the environment; raises ValueError naming the variable."""
    port_text = environ.get("STEREONAV_FOXGLOVE_PORT", "").strip() or str(DEFAULT_PORT)
    port: int | None = None
    if port_text.lower() != "off":
        try:
            port = int(port_text)
        except ValueError:
            raise ValueError(f"STEREONAV_FOXGLOVE_PORT={port_text!r}: expected a port or off"
                             ) from None
    try:
        return VizSettings(port=port,
                           host=environ.get("STEREONAV_FOXGLOVE_HOST", "").strip() or "127.0.0.1",
                           record_path=environ.get("STEREONAV_RECORD_PATH", "").strip() or None,
                           record_ros2=environ.get("STEREONAV_RECORD_ROS2", "").strip() == "1")
    except ValueError as e:
        raise ValueError(f"{e} (STEREONAV_FOXGLOVE_PORT / STEREONAV_RECORD_PATH)") from None


if __name__ == "__main__":
    try:
        settings = viz_settings(resolve_process_environ("viz"))
    except ValueError as e:  # ConfigError included
        print(f"stereonav viz: configuration error: {e}", file=sys.stderr)
        sys.exit(EXIT_CONFIG)
    main_entry("viz", functools.partial(run, viz=settings))
