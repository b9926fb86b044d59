"""The elastic layer's own demo: a limb-like lattice whose muscles contract.

The elastic layer alone, without bones or MuJoCo. It builds
the paper-scale lattice (:mod:`hybrid.elastic.lattice`), shortens every muscle
cell along the limb axis per eq. (4) at the paper's rate (c = 0.998 per 1 ms,
down to a floor of 0.7), integrates with the chosen integrator and writes the
vertex positions to an HDF5 file, printing progress and a summary.

    python scripts/elastic_demo.py --out out/elastic_demo.h5 [--integrator implicit]
"""

from __future__ import annotations

import argparse
import pathlib
import time

import h5py
import numpy as np

from hybrid.elastic import (
    INTEGRATORS, CellScaler, DivergenceError, make_control, make_integrator, make_state,
    stable_dt,
)
from hybrid.elastic.lattice import GROUP_MUSCLE, limb_lattice


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="contracting-lattice demo of the elastic layer")
    p.add_argument("--out", default="out/elastic_demo.h5", help="HDF5 file to write")
    p.add_argument("--integrator", choices=INTEGRATORS, default="symplectic")
    p.add_argument("--dt", type=float, default=None, help="time step, s (default: safe)")
    p.add_argument("--duration", type=float, default=0.3, help="simulated time, s")
    p.add_argument("--frame-every", type=int, default=10, help="steps between frames")
    args = p.parse_args(argv)

    model = limb_lattice(1)
    dt = args.dt or (2e-3 if args.integrator == "implicit"
                     else 0.5 * stable_dt(model, "symplectic"))
    muscle = np.flatnonzero(model.cell_group == GROUP_MUSCLE)
    scaler = CellScaler(model, muscle, np.tile([0.0, 0.0, 1.0], (len(muscle), 1)))
    state = make_state(model)
    ctrl = make_control(model, state)
    integ = make_integrator(args.integrator, model, dt, damping=5.0)
    nstep = int(round(args.duration / dt))
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with h5py.File(out, "w") as f:
        f.attrs.update(integrator=args.integrator, dt=dt, duration=args.duration)
        pos = f.create_dataset("vert_pos", (0, model.nvert, 3), maxshape=(None, model.nvert, 3),
                               chunks=(1, model.nvert, 3), compression="gzip")
        times = f.create_dataset("time", (0,), maxshape=(None,))
        try:
            for i in range(nstep):
                scaler.apply(ctrl, max(0.7, 0.998 ** (state.time / 1e-3)))
                integ.step(state, ctrl)
                if i % args.frame_every == 0:
                    n = pos.shape[0]
                    pos.resize(n + 1, axis=0)
                    times.resize(n + 1, axis=0)
                    pos[n] = state.vert_pos
                    times[n] = state.time
                if i % max(1, nstep // 10) == 0:
                    rate = (i + 1) / (time.perf_counter() - t0)
                    print(f"  t = {state.time:.3f} s  {rate:,.0f} steps/s", flush=True)
        except DivergenceError as e:
            print(f"stopped: {e}")
            return 1
    wall = time.perf_counter() - t0
    span = state.vert_pos[:, 2].max() - state.vert_pos[:, 2].min()
    print(f"{nstep} steps of {dt:.3g} s ({args.integrator}) in {wall:.2f} s wall, "
          f"real-time factor {args.duration / wall:.2f}; lattice length now {span:.3f} m; "
          f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
