"""``python -m uagrasp`` is the ``uagrasp`` command line."""

import sys

from uagrasp.experiments.cli import main

if __name__ == "__main__":
    sys.exit(main())
