"""``python -m services.controller [--reset-state] [--keep-finished N]``: settings from
STEREONAV_*, then run until SIGTERM."""

import argparse
import functools

from services.common import main_entry
from services.common.goals.store import KEEP_FINISHED
from services.controller import ControllerParams, run

if __name__ == "__main__":
    parser = argparse.ArgumentParser(
        prog="python -m services.controller",
        description="The controller: goals in, missions out; its goals live in "
                    "$STEREONAV_STATE_DIR/goals.sqlite3.")
    parser.add_argument("--reset-state", action="store_true",
                        help="if the goal store is corrupt, move it aside (named with the "
                             "time) and start empty, instead of refusing to start")
    parser.add_argument("--keep-finished", type=int, default=KEEP_FINISHED, metavar="N",
                        help=f"finished goals kept, newest first (default {KEEP_FINISHED})")
    args = parser.parse_args()
    if args.keep_finished < 0:
        parser.error("--keep-finished must be >= 0")
    main_entry("controller", functools.partial(
        run, params=ControllerParams(keep_finished=args.keep_finished),
        reset_state=args.reset_state))
