"""Stability map (thin wrapper over ``hybrid report stability``).

    python scripts/report_stability.py --out out/stability [--scenes single_muscle] [--steps 100]
"""

import sys

from hybrid.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["report", "stability", *sys.argv[1:]]))
