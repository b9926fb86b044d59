"""The paper's experiment from a script: simulate knee flexion, write the
results and a video, print the summary (a thin wrapper over the library).

    python scripts/knee_flexion.py --out out/knee.h5 --video out/knee.mp4 [--duration 1.5]
"""

import argparse
import sys

from hybrid.interrupt import exit_status
from hybrid.run import format_summary, run_scene
from hybrid.scene import load_scene


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scene", default="knee_flexion")
    p.add_argument("--out", default="out/knee_flexion.h5")
    p.add_argument("--video", default=None)
    p.add_argument("--duration", type=float, default=None, help="simulated time, s")
    args = p.parse_args(argv)
    scene = load_scene(args.scene).with_overrides(duration=args.duration)
    summary = run_scene(scene, out=args.out, video=args.video)
    print(format_summary(summary))
    if summary["error"]:
        print(summary["error"], file=sys.stderr)
    if summary["stopped_by"]:
        return exit_status(summary["stopped_by"])
    return 1 if summary["error"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
