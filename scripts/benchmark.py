"""Speed and memory of the elastic layer (a benchmark, not a test).

Builds the synthetic limb lattice (:mod:`hybrid.elastic.lattice`) at the
paper's scale (832 cells, ~7,500 slots) and at 4x and 16x, and prints per-step
times of each integrator, the force evaluation alone, one implicit
(projective-dynamics) iteration, and the peak resident memory so far.

Usage::

    python scripts/benchmark.py            # table
    python scripts/benchmark.py --json     # {"scales": [...]} for comparisons over time
    python scripts/benchmark.py --scales 1 4

Run it on one core (``taskset -c 0``) for the figures the issues ask for;
numpy/scipy here do not multi-thread these small operations anyway.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time

import numpy as np

from hybrid.elastic import (
    ForceEvaluator, make_control, make_integrator, make_state, polar_rotation_svd,
)
from hybrid.elastic.lattice import limb_lattice


def _best_ms(fn, repeat: int, number: int) -> float:
    """Best of ``repeat`` mean times of ``number`` calls, in ms."""
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t) / number)
    return best * 1e3


def bench_scale(scale: int, repeat: int = 5) -> dict:
    model = limb_lattice(scale)
    number = max(10, 200 // scale)
    state = make_state(model)
    ctrl = make_control(model, state)
    ev = ForceEvaluator(model)
    force_ms = _best_ms(lambda: ev.evaluate(state.vert_pos, ctrl.slot_rest, state.cell_rot, 1,
                                            ctrl.rest_version), repeat, number)
    step_ms = {}
    for name in ("paper", "symplectic"):
        s = make_state(model)
        integ = make_integrator(name, model, 1e-6)
        step_ms[name] = _best_ms(lambda: integ.step(s, ctrl), repeat, number)
    # one implicit iteration = (time with 6 iterations - time with 1) / 5
    times = {}
    for iters in (1, 6):
        s = make_state(model)
        integ = make_integrator("implicit", model, 1e-3, max_iterations=iters, tol=0.0)
        times[iters] = _best_ms(lambda: integ.step(s, ctrl), repeat, max(3, number // 4))
    step_ms["implicit_iteration"] = (times[6] - times[1]) / 5
    step_ms["implicit_step_1_iteration"] = times[1]
    return {
        "scale": scale,
        "ncell": model.ncell,
        "nslot": model.nslot,
        "nvert": model.nvert,
        "force_ms": force_ms,
        "step_ms": step_ms,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def rotation_error(steps: int = 300) -> float:
    """Max |Q - Q_svd| after a sagging run with one Newton pass per step."""
    model = limb_lattice(1)
    s = make_state(model)
    ctrl = make_control(model, s)
    integ = make_integrator("symplectic", model, 1e-4, rotation_iterations=1)
    for _ in range(steps):
        integ.step(s, ctrl)
    xs = s.vert_pos[model.slot_vert]
    cen = np.add.reduceat(xs, model.cell_adr) / model.cell_nvert[:, None]
    cov = np.add.reduceat((xs - cen[model.slot_cell])[:, :, None] * ctrl.slot_rest[:, None, :],
                          model.cell_adr)
    return float(np.abs(s.rotations() - polar_rotation_svd(cov)).max())


def bench_build() -> dict:
    """Seconds to build the phantom's tissue model at paper scale and from all slices."""
    from hybrid.anatomy import BuildSettings, build_tissues, load_table, load_volume, phantom_paths
    vol_path, tab_path = phantom_paths()
    volume, table = load_volume(vol_path), load_table(tab_path)
    out = {}
    for key, step in (("paper_scale", 5), ("all_slices_5x", 1)):
        t = time.perf_counter()
        tm = build_tissues(volume, table, BuildSettings(slice_step=step))
        out[f"{key}_s"] = time.perf_counter() - t
        out[f"{key}_cells"] = tm.ncell
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scales", type=int, nargs="+", default=[1, 4, 16])
    p.add_argument("--suite", choices=("all", "elastic", "build"), default="all")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = p.parse_args(argv)
    do_elastic = args.suite in ("all", "elastic")
    rows = [bench_scale(s) for s in args.scales] if do_elastic else []
    rot_err = rotation_error() if do_elastic else None
    build = bench_build() if args.suite in ("all", "build") else None
    if args.json:
        json.dump({"scales": rows, "rotation_error_1_pass": rot_err, "build": build},
                  sys.stdout, indent=1)
        print()
        return 0
    if build:
        print(f"tissue build from the phantom: paper scale (every 5th slice, "
              f"{build['paper_scale_cells']} cells) {build['paper_scale_s']:.2f} s; all slices "
              f"({build['all_slices_5x_cells']} cells) {build['all_slices_5x_s']:.2f} s")
    if not do_elastic:
        return 0
    print(f"{'scale':>5} {'ncell':>6} {'nslot':>7} {'nvert':>6} {'force ms':>9} "
          f"{'paper ms':>9} {'sympl ms':>9} {'impl it ms':>10} {'us/cell sym':>11} {'rss MB':>7}")
    for r in rows:
        sm = r["step_ms"]
        print(f"{r['scale']:>5} {r['ncell']:>6} {r['nslot']:>7} {r['nvert']:>6} "
              f"{r['force_ms']:>9.3f} {sm['paper']:>9.3f} {sm['symplectic']:>9.3f} "
              f"{sm['implicit_iteration']:>10.3f} {1e3 * sm['symplectic'] / r['ncell']:>11.3f} "
              f"{r['peak_rss_mb']:>7.0f}")
    if len(rows) > 1:
        a, b = rows[0], rows[-1]
        ratio = (b["step_ms"]["symplectic"] / b["ncell"]) / (a["step_ms"]["symplectic"] / a["ncell"])
        print(f"per-cell cost of a symplectic step at {b['scale']}x relative to "
              f"{a['scale']}x: {ratio:.2f}")
    print(f"rotation error after 300 steps with 1 Newton pass per step: {rot_err:.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
