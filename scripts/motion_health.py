"""The tissue's health through a recorded motion (until ``hybrid report gait``).

    python scripts/motion_health.py walk_IK.mot [--convention gait2392]
        [--excitations walk_controls.sto] [--scene knee_flexion] [--every 10]

Runs the scene driven by the motion (and the controls, if given) and prints,
over the whole run (every ``--every`` steps): each muscle's worst volume
change, the muscle and fat cells' lowest and highest volume ratio J, and how
far the driven joints are from the file's angles at its samples.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("motion")
    p.add_argument("--convention", default="rajagopal", choices=("rajagopal", "gait2392"))
    p.add_argument("--excitations")
    p.add_argument("--scene", default="knee_flexion")
    p.add_argument("--every", type=int, default=10)
    args = p.parse_args(argv)
    from hybrid.anatomy import source
    from hybrid.scene import load_scene
    from hybrid.solvers import make_simulator
    sc = load_scene(args.scene).with_motion(args.motion, args.convention)
    if args.excitations:
        sc = sc.with_excitations(args.excitations)
    sim = make_simulator(sc)
    cm, kinds, m = sim.sm.cell, sim.sm.cell_kind, sim.sm.muscles
    v0 = m.volumes(cm.vert_rest)
    motion = sc.recorded_motion()
    coords = {j: c for j, c in source(sc.anatomy.source).coordinates.items()
              if c in motion.angles}
    worst_volume, j_lo, j_hi = 0.0, {"muscle": np.inf, "fat": np.inf}, {"muscle": 0.0, "fat": 0.0}
    angle_error = 0.0
    t0 = time.perf_counter()
    for i in range(int(round(sc.simulation.duration / sim.dt))):
        sim.step()
        if (i + 1) % args.every == 0:
            j = cm.volumes(sim.state.vert_pos) / cm.cell_volume
            for kind in j_lo:
                if (kinds == kind).any():
                    j_lo[kind] = min(j_lo[kind], float(j[kinds == kind].min()))
                    j_hi[kind] = max(j_hi[kind], float(j[kinds == kind].max()))
            worst_volume = max(worst_volume, float(np.abs(m.volumes(sim.state.vert_pos) / v0
                                                          - 1).max()))
        k = int(np.searchsorted(motion.time, sim.time - 1e-12))
        if k < len(motion.time) and abs(motion.time[k] - sim.time) < 1e-9:
            for joint, coord in coords.items():
                q = sim.angles[sim.joint_names.index(joint)]
                angle_error = max(angle_error, abs(np.degrees(q - motion.angles[coord][k])))
    wall = time.perf_counter() - t0
    print(f"{sc.name} driven by {args.motion} ({', '.join(coords)}; {sim.time:.3f} s simulated "
          f"in {wall:.1f} s wall)")
    print(f"  every muscle's volume within {100 * worst_volume:.3f} %")
    for kind in j_lo:
        if np.isfinite(j_lo[kind]):
            print(f"  {kind} cells' J in [{j_lo[kind]:.4f}, {j_hi[kind]:.4f}]")
    print(f"  the driven joints at the file's samples: within {angle_error:.2e} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
