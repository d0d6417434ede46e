from services.base import run
from services.common import main_entry

if __name__ == "__main__":
    main_entry("base", run)
