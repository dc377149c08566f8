"""Entry point of ``python -m warpdem``."""

import sys

from warpdem.cli import main

if __name__ == "__main__":
    sys.exit(main())
