"""Draw a results file again (thin wrapper over ``hybrid render``): stills with
a colour map, a video, or a mesh sequence.

    python scripts/render_run.py out/knee.h5 --out out/area.png --colormap area --frames 100 200 300
"""

import sys

from hybrid.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["render", *sys.argv[1:]]))
