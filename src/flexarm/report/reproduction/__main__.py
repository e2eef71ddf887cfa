"""[report] ``python -m flexarm.report.reproduction [--out DIR] [--quick] [--workers N] ...`` (= ``flexarm reproduce``)."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
