"""``python -m services.controller``: settings from STEREONAV_*, then run until SIGTERM."""

from services.common import main_entry
from services.controller import run

if __name__ == "__main__":
    main_entry("controller", run)
