"""Error against run time (thin wrapper over ``hybrid report error-vs-runtime``).

    python scripts/report_error_vs_runtime.py --out out/error_vs_runtime [--scenes single_muscle]
"""

import sys

from hybrid.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["report", "error-vs-runtime", *sys.argv[1:]]))
