"""``python -m experiments`` is the ``uagrasp`` command line."""

import sys

from experiments.cli import main

if __name__ == "__main__":
    sys.exit(main())
