"""Build the tissue model from a label volume (thin wrapper over ``hybrid build``).

    python scripts/build_tissues.py [LABELS --tissues TABLE] [--slice-step K] [--out DIR] [--json]
"""

import sys

from hybrid.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["build", *sys.argv[1:]]))
