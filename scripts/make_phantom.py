"""Generate the shipped lower-limb phantom into assets/ (deterministic).

    python scripts/make_phantom.py [--out DIR]

The anatomy, its sources and simplifications are documented in
``hybrid/anatomy/phantom.py``.
"""

import argparse
import pathlib

from hybrid.anatomy.phantom import make_phantom


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=str(pathlib.Path(__file__).resolve().parents[1] / "assets"))
    args = p.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    volume, table = make_phantom()
    volume.save(out / "phantom_labels.h5")
    table.save(out / "phantom_tissues.json")
    print(f"wrote {out / 'phantom_labels.h5'} {volume.labels.shape} and {out / 'phantom_tissues.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
