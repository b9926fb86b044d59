"""Generate the shipped lower-limb phantoms into hybrid/data/ (deterministic).

    python scripts/make_phantom.py [--out DIR] [--myoleg]

The drawn phantom (``phantom_labels.h5``, ``phantom_tissues.json``): its
anatomy, sources and simplifications are documented in
``hybrid/anatomy/phantom.py``. With ``--myoleg`` also the MyoLeg-based one
(``myoleg_labels.h5``, ``myoleg_tissues.json`` and MyoLeg's own bone
meshes for drawing, ``myoleg_bones.h5``; needs myo-sim, ~45 s):
``hybrid/anatomy/myoleg.py``.
"""

import argparse
import pathlib

from hybrid.anatomy.phantom import make_phantom


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=str(pathlib.Path(__file__).resolve().parents[1] / "hybrid" / "data"))
    p.add_argument("--myoleg", action="store_true", help="also the MyoLeg-based phantom")
    args = p.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    volume, table = make_phantom()
    volume.save(out / "phantom_labels.h5")
    table.save(out / "phantom_tissues.json")
    print(f"wrote {out / 'phantom_labels.h5'} {volume.labels.shape} and {out / 'phantom_tissues.json'}")
    if args.myoleg:
        from hybrid.anatomy.myoleg import make_myoleg_phantom
        volume, table = make_myoleg_phantom()
        volume.save(out / "myoleg_labels.h5")
        table.save(out / "myoleg_tissues.json")
        from hybrid.anatomy.myoleg import save_bone_meshes
        save_bone_meshes(out / "myoleg_bones.h5")
        print(f"wrote {out / 'myoleg_labels.h5'} {volume.labels.shape}, "
              f"{out / 'myoleg_tissues.json'} and {out / 'myoleg_bones.h5'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
