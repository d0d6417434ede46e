"""``python -m services.frontend``: one robot's stereo front end as a plain process.

Besides the common settings (services.common), it reads

  STEREONAV_FRAME_SOURCE       simulated (the simulated sensor renders each capture) or bus
                               (a camera's frames on the robot's stereo key); default simulated
  STEREONAV_CALIBRATION_FILES  comma-separated OpenCV calibration files (YAML/XML) to know
                               frames by, besides those their cameras serve
"""

import functools
import sys
from collections.abc import Mapping

from services.common import EXIT_CONFIG, main_entry
from services.common.config import ConfigError, resolve_process_environ
from services.frontend import FrontEndSettings, run


def frontend_settings(environ: Mapping[str, str]) -> FrontEndSettings:
    """FrontEndSettings from the environment; raises ValueError naming the variable."""
    source = environ.get("STEREONAV_FRAME_SOURCE", "").strip() or "simulated"
    files = tuple(p.strip() for p in environ.get("STEREONAV_CALIBRATION_FILES", "").split(",")
                  if p.strip())
    try:
        return FrontEndSettings(source=source, calibration_files=files)
    except ValueError as e:
        raise ValueError(f"STEREONAV_FRAME_SOURCE={source!r}: {e}") from None


if __name__ == "__main__":
    try:
        settings = frontend_settings(resolve_process_environ("frontend"))
    except (ValueError, ConfigError) as e:
        print(f"stereonav frontend: configuration error: {e}", file=sys.stderr)
        sys.exit(EXIT_CONFIG)
    main_entry("frontend", functools.partial(run, fe=settings))
