"""[experiments] ``python -m flexarm.experiments.reproduce ...``: the former entry point, forwarded to ``flexarm reproduce``.

The reproduction's report is drawn by the report stage (:mod:`flexarm.report.reproduction`); this entry
point is kept for old scripts and runs the command line's ``reproduce`` with the same arguments.
"""

import sys

from ...cli import main

if __name__ == "__main__":
    sys.exit(main(["reproduce", *sys.argv[1:]]))
