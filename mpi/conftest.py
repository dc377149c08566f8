import sys
from pathlib import Path

import warp as wp

wp.config.quiet = True
# the test helpers live in tests/ (tests/helpers.py)
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
