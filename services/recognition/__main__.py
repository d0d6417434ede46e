from services.common import main_entry
from services.recognition import run

if __name__ == "__main__":
    main_entry("recognition", run)
