"""[experiments] ``python -m flexarm.experiments.reproduce [--out DIR] [--quick] [--workers N]``."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
