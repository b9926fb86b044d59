"""Write the leg's MJCF model (hybrid/data/leg.xml, bone meshes inline) from
the default anatomy (MyoLeg-based): bones, joint centres, de Leva inertia with the knee_flexion
scene's soft-tissue split. Open it with ``python -m mujoco.viewer --mjcf=hybrid/data/leg.xml``.

    python scripts/make_skeleton.py [--out hybrid/data/leg.xml]
"""

import argparse
import pathlib

from hybrid.build import assemble
from hybrid.scene import load_scene
from hybrid.skeleton import build_spec, write_model


def main(argv=None) -> int:
    root = pathlib.Path(__file__).resolve().parents[1]
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=str(root / "hybrid" / "data" / "leg.xml"))
    args = p.parse_args(argv)
    sm = assemble(load_scene("knee_flexion"))
    spec = build_spec(sm.body_defs, sm.tissue.bone_meshes)
    path = write_model(spec, args.out)
    print(f"wrote {path} ({len(sm.body_defs)} bodies; hip, knee and ankle hinges)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
