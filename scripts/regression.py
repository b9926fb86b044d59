"""Did a change move the physics? Dump every shipped scene's results, compare two dumps.

``dump OUT.npz`` runs, on the installed ``hybrid``:

* every shipped scene (but ``paper_parameters``, which diverges by design)
  to its full duration through :func:`hybrid.run.run_scene`: each joint's
  peak, lowest and final angle, each muscle's peak fibre force, the error
  line;
* a short window of each, on both solvers, and of ``knee_flexion`` and
  ``leg_swing`` with the tissue and bone contacts on: every vertex, the
  joint angles and the muscles' tensions every 10 steps.

``compare A.npz B.npz`` prints, key by key, the largest difference (angles
in degrees) and whether the arrays are equal bit for bit; exit 1 if any
differs. To compare against an older commit, dump from a worktree of it::

    git worktree add /tmp/old <commit>
    (cd /tmp && PYTHONPATH=/tmp/old python /path/to/scripts/regression.py dump old.npz)
    python scripts/regression.py dump new.npz
    python scripts/regression.py compare old.npz new.npz
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

#: the short windows, s (the scene's own settings otherwise)
WINDOWS = {"knee_flexion": 0.2, "single_muscle": 0.2, "knee_flexion_drawn": 0.05,
           "leg_swing": 0.1, "knee_flexion_paper_model": 0.02, "plantarflexion": 0.05,
           "co_contraction": 0.05, "fat_sleeve": 0.05, "knee_extension": 0.05}
#: scenes also run with the tissue and bone contacts on, and for how long, s
WITH_CONTACT = {"knee_flexion": 0.15, "leg_swing": 0.05}
#: shipped scenes left out of the full runs
DIVERGE_BY_DESIGN = ("paper_parameters",)


def _window(out: dict, key: str, scene, duration: float) -> None:
    from hybrid.solvers import make_simulator
    for solver in ("hybrid", "pure"):
        sim = make_simulator(scene.with_overrides(solver=solver))
        angles, tension = [], []
        for i in range(int(round(duration / sim.dt))):
            sim.step()
            if i % 10 == 9:
                angles.append(sim.angles.copy())
                tension.append(np.asarray(sim.frame()["muscle"]["tension"], float).copy())
        out[f"{key}/{solver}/pos"] = sim.state.vert_pos.copy()
        out[f"{key}/{solver}/angles"] = np.array(angles)
        out[f"{key}/{solver}/tension"] = np.array(tension)


def dump(path: str) -> None:
    from hybrid.run import run_scene
    from hybrid.scene import list_scenes, load_scene
    out = {}
    for name in list_scenes():
        if name in DIVERGE_BY_DESIGN:
            continue
        s = run_scene(load_scene(name), progress=False)
        for kind in ("peak_deg", "min_deg", "final_deg"):
            out[f"{name}/run/{kind}"] = np.array([s[kind][j] for j in sorted(s[kind])])
        peak = s["peak_tension_n"]  # muscle -> N
        out[f"{name}/run/peak_tension"] = np.array([peak[m] for m in sorted(peak)], float)
        out[f"{name}/run/error"] = np.array(s["error"])
        print(f"{name}: peak {s['peak_deg']} {s['error'][:70]}", flush=True)
    for name, duration in WINDOWS.items():
        _window(out, name, load_scene(name), duration)
    for name, duration in WITH_CONTACT.items():
        sc = load_scene(name)
        sc = dataclasses.replace(sc, materials=dataclasses.replace(
            sc.materials, tissue_contact=True, contact_bones=True))
        _window(out, f"{name}+contact", sc, duration)
    np.savez(path, **out)
    print(f"wrote {path} ({len(out)} arrays)")


def compare(a_path: str, b_path: str) -> int:
    a, b = np.load(a_path), np.load(b_path)
    differ = 0
    for key in sorted(set(a.files) | set(b.files)):
        if key not in a.files or key not in b.files:
            print(f"{key:48s} only in {'B' if key not in a.files else 'A'}")
            differ += 1
            continue
        x, y = a[key], b[key]
        if x.shape != y.shape or x.dtype.kind != y.dtype.kind:
            print(f"{key:48s} shapes {x.shape} / {y.shape}")
            differ += 1
            continue
        if x.dtype.kind in "US":
            same = bool(np.array_equal(x, y))
            print(f"{key:48s} {'equal' if same else 'DIFFERS: ' + str(x) + ' / ' + str(y)}")
        else:
            d = float(np.abs(x - y).max()) if x.size else 0.0
            if key.endswith("/angles"):
                d = float(np.degrees(d))
            same = bool(np.array_equal(x, y))
            unit = " deg" if key.endswith(("/angles", "_deg")) else ""
            print(f"{key:48s} {d:.3e}{unit} {'equal' if same else 'DIFFERS'}")
        differ += not same
    print(f"{differ} of {len(set(a.files) | set(b.files))} differ")
    return 1 if differ else 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="what", required=True)
    d = sub.add_parser("dump", help="run the scenes, write OUT.npz")
    d.add_argument("out")
    c = sub.add_parser("compare", help="compare two dumps; exit 1 if any array differs")
    c.add_argument("a")
    c.add_argument("b")
    args = p.parse_args(argv)
    if args.what == "dump":
        dump(args.out)
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
