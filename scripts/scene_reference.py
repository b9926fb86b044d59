"""Write the scene-file key reference, generated from the validation rules.

    python scripts/scene_reference.py [--out docs/scene_keys.md]
"""

import argparse
import pathlib

from hybrid.scene import scene_reference


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=str(pathlib.Path(__file__).resolve().parents[1] / "docs"
                                        / "scene_keys.md"))
    args = p.parse_args(argv)
    pathlib.Path(args.out).write_text(scene_reference() + "\n", encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
