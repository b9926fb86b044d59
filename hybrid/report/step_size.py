"""Each scene at its shipped step against finer ones: ``hybrid report step-size``.

The error-vs-runtime report (:mod:`hybrid.report.error_runtime`) sweeps
solvers and integrators over the first 0.3 s of two scenes; this one asks
the narrower question a user of a shipped scene has: how far its own
settings are from converged over its whole run. Every scene named (default
:data:`SCENES`) runs its full duration at its shipped ``dt`` and at
``dt / 2``, ``dt / 4`` and ``dt / 8`` (the reference), everything else as
shipped (substeps, sweeps, contact). Measured per run:

* ``angle_max_deg``, ``angle_rms_deg``: every moving joint's angle against
  the reference's at every fourth shipped step (the report times, which
  every run's steps meet exactly), the largest and the RMS over joints and
  times (a kinematically driven joint follows its drive: 0);
* ``muscle_cell_pct``, ``fat_cell_pct``: the largest volume change of any
  muscle cell and any fat cell, checked after every step;
* ``muscle_volume_pct``: the largest volume change of any whole muscle;
* ``wall_per_sim_s``: wall seconds per simulated second, the stepping alone
  (the runs go two at a time on two cores: +-30 %).

A run meets the targets when its angles are within :data:`TOL_DEG` of the
reference's and its cells within :data:`BOUNDS` (the knee's: muscle cells 3
%, fat cells 5 %, every muscle 1 %). Outputs in the directory you name:
``step_size.csv`` (a row per run, :data:`COLUMNS`) and ``step_size.md``
(the table, and each scene's largest step that meets the targets with every
finer one: :func:`largest_meeting`).
"""

from __future__ import annotations

import csv
import dataclasses
import pathlib
import time

import numpy as np

from ..progress import log
from .cluster import each_run

#: the shipped scenes whose joints move (or are moved) with their tissue
SCENES = ("knee_flexion", "knee_extension", "co_contraction", "plantarflexion", "leg_swing",
          "single_muscle", "walk")
#: the step divisors run (the last is the reference)
DIVISORS = (1, 2, 4, 8)
#: deg: the joints' angles against the reference's
TOL_DEG = 0.5
#: the largest volume changes allowed, fractions: a muscle cell, a fat cell, a muscle
BOUNDS = {"muscle_cell": 0.03, "fat_cell": 0.05, "muscle_volume": 0.01}
COLUMNS = ["scene", "dt", "divisor", "status", "angle_max_deg", "angle_rms_deg",
           "muscle_cell_pct", "fat_cell_pct", "muscle_volume_pct", "wall_per_sim_s",
           "meets", "error"]


def run_one(scene: str, setting) -> dict:
    """One run: ``setting = (divisor, duration or None)``: the scene at its
    ``dt / divisor``; its joints' angles at the report times and its tissue's
    worst volume changes (the module docstring)."""
    from ..elastic import DivergenceError
    from ..scene import load_scene
    from ..solvers import make_simulator
    divisor, duration = setting
    sc = load_scene(scene)
    if duration is not None:
        sc = sc.with_overrides(duration=duration)
    shipped = sc.simulation.dt
    sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation,
                                                                dt=shipped / divisor))
    out = {"scene": scene, "dt": shipped / divisor, "divisor": divisor, "error": "",
           "angles": None}
    try:
        sim = make_simulator(sc)
    except DivergenceError as e:
        return dict(out, status="diverged", error=str(e).split(". ")[0][:200])
    fat = sim.sm.cell_kind == "fat"
    v0 = sim.sm.cell.cell_volume
    m0 = sim.sm.muscles.volumes(sim.state.vert_pos) if sim.sm.muscles.nmuscle else None
    steps = int(round(sc.simulation.duration * divisor / shipped))
    every = 4 * divisor  # the report times: every fourth shipped step
    worst = np.zeros(3)  # muscle cell, fat cell, muscle
    angles = []
    t0 = time.perf_counter()
    try:
        for i in range(steps):
            sim.step()
            j = np.abs(sim.sm.cell.volumes(sim.state.vert_pos) / v0 - 1.0)
            worst[0] = max(worst[0], j[~fat].max(initial=0.0))
            worst[1] = max(worst[1], j[fat].max(initial=0.0))
            if (i + 1) % every == 0:
                angles.append(np.degrees(np.atleast_1d(sim.angles)).copy())
                if m0 is not None:
                    mv = np.abs(sim.sm.muscles.volumes(sim.state.vert_pos) / m0 - 1.0)
                    worst[2] = max(worst[2], mv.max())
    except DivergenceError as e:
        return dict(out, status="diverged", error=str(e).split(". ")[0][:200])
    wall = time.perf_counter() - t0
    return dict(out, status="ok", angles=np.array(angles), muscle_cell_pct=100 * worst[0],
                fat_cell_pct=100 * worst[1], muscle_volume_pct=100 * worst[2],
                wall_per_sim_s=wall / sc.simulation.duration)


def _rows(runs: list[dict]) -> list[dict]:
    """Each run against its scene's reference (the finest step); where the
    reference itself failed, its rows say so (``no reference``) and keep
    their own volume changes."""
    rows = []
    for scene in dict.fromkeys(r["scene"] for r in runs):
        mine = sorted((r for r in runs if r["scene"] == scene), key=lambda r: r["divisor"])
        ref = mine[-1]
        if ref["status"] != "ok":
            log.warning("step-size: the reference run of %s (dt %g s) failed: %s", scene,
                        ref["dt"], ref["error"])
        for r in mine[:-1]:
            row = {k: r.get(k, "") for k in COLUMNS}
            if r["status"] == "ok" and ref["status"] != "ok":
                row.update(status="no reference", meets=False,
                           error=f"the reference (dt {ref['dt']:g} s) {ref['error']}")
            elif r["status"] == "ok":
                e = np.abs(r["angles"] - ref["angles"])
                row.update(angle_max_deg=float(e.max(initial=0.0)),
                           angle_rms_deg=float(np.sqrt(np.mean(e**2))) if e.size else 0.0)
                row["meets"] = bool(row["angle_max_deg"] <= TOL_DEG
                                    and r["muscle_cell_pct"] <= 100 * BOUNDS["muscle_cell"]
                                    and r["fat_cell_pct"] <= 100 * BOUNDS["fat_cell"]
                                    and r["muscle_volume_pct"] <= 100 * BOUNDS["muscle_volume"])
            else:
                row["meets"] = False
            rows.append(row)
    return rows


def largest_meeting(rows: list[dict]) -> dict:
    """``{scene: dt s or None}``: each scene's largest step whose row meets
    the targets, and every finer step run meets them too (None: none)."""
    out = {}
    for scene in dict.fromkeys(r["scene"] for r in rows):
        best = None
        for r in sorted((r for r in rows if r["scene"] == scene), key=lambda r: r["dt"]):
            if not r["meets"]:
                break
            best = r["dt"]
        out[scene] = best
    return out


def run_step_size(scenes=SCENES, out_dir="out/step_size", duration: float | None = None,
                  executor=None, progress: bool = True) -> list[dict]:
    """The runs of the module docstring (``duration``: every scene's run
    shortened to it, for a quick look), written to ``out_dir``; returns the
    rows."""
    from ..scene import load_scene
    for s in scenes:
        load_scene(s)  # an unknown scene fails here, before any run
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    for scene in scenes:
        runs += [r for _, r in each_run(run_one, scene, [(d, duration) for d in DIVISORS],
                                        f"step-size {scene}", "run", executor, progress)]
    rows = _rows(runs)
    with open(out / "step_size.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    lines = [f"# Each scene at its shipped step and finer, against dt / {DIVISORS[-1]}", "",
             f"Angles: every moving joint, the largest difference (deg); cells: the largest "
             f"volume change (%); meets: angles within {TOL_DEG:g} deg, muscle cells within "
             f"{100 * BOUNDS['muscle_cell']:g} %, fat cells {100 * BOUNDS['fat_cell']:g} %, "
             f"muscles {100 * BOUNDS['muscle_volume']:g} %.", "",
             "| scene | dt (ms) | angle max (deg) | angle RMS (deg) | muscle cell (%) | "
             "fat cell (%) | muscle (%) | wall s per simulated s | meets |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["status"] == "no reference":
            lines.append(f"| {r['scene']} | {1e3 * r['dt']:g} | {r['error']} | | "
                         f"{r['muscle_cell_pct']:.2f} | {r['fat_cell_pct']:.2f} | "
                         f"{r['muscle_volume_pct']:.3f} | {r['wall_per_sim_s']:.2f} | no |")
            continue
        if r["status"] != "ok":
            lines.append(f"| {r['scene']} | {1e3 * r['dt']:g} | {r['status']}: {r['error']} "
                         f"| | | | | | no |")
            continue
        lines.append(f"| {r['scene']} | {1e3 * r['dt']:g} | {r['angle_max_deg']:.3f} | "
                     f"{r['angle_rms_deg']:.3f} | {r['muscle_cell_pct']:.2f} | "
                     f"{r['fat_cell_pct']:.2f} | {r['muscle_volume_pct']:.3f} | "
                     f"{r['wall_per_sim_s']:.2f} | {'yes' if r['meets'] else 'no'} |")
    lines += ["", "The largest step that meets the targets:", ""]
    for scene, step in largest_meeting(rows).items():
        lines.append(f"* {scene}: " + (f"{1e3 * step:g} ms" if step else "none of those run"))
    (out / "step_size.md").write_text("\n".join(lines) + "\n")
    log.info("step-size: wrote %s", out)
    return rows
