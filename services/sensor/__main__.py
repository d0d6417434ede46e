from services.common import main_entry
from services.sensor import run

if __name__ == "__main__":
    main_entry("sensor", run)
