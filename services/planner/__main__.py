from services.common import main_entry
from services.planner import run

if __name__ == "__main__":
    main_entry("planner", run)
