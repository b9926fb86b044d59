"""Stability on stiff cases: a map of stiffness x time step x integrator.

Each cell of the map runs a scene with the ``paper`` material preset (node
mass 1 kg, as Table 2) and every cell stiffness set to ``k`` (fat ``k/2``), for
a fixed number of steps, with the build-time step check switched off so that
what actually happens is seen: ``stable`` (ran), ``diverged`` (the typed
divergence error), ``error`` (any other clear error). The linear analysis'
predicted limit (:func:`hybrid.elastic.stable_dt`) is recorded beside it.

Two scenes, each with its main joint driven kinematically (the elastic
layer alone: what the integrators can hold): ``single_muscle`` and
``knee_flexion`` (the whole leg's 645 cells, their volume constraints and
Hill-type fibres). With the knee free the map says nothing about the
integrators: Table 2's 1 kg per node puts 1.8 t of tissue (1,800 nodes)
on a 2.6 kg shank and foot, whose explicit coupling diverges within 4
steps at every step and stiffness of the map.

Outputs: ``stability.csv``, ``stability.md`` and ``stability.png`` (one panel
per scene and integrator; the predicted limit drawn as a line).
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import pathlib

import numpy as np

from ..data import REPORT_SCENES
from ..progress import bar
from .cluster import given_or_pool
from .runs import RunSpec, build_scene, measure

STIFFNESS = (1e2, 1e4, 1e6, 1e8, 1e10)
STEPS = (1e-5, 1e-4, 1e-3, 1e-2, 1e-1)
INTEGRATORS = ("paper", "symplectic", "implicit")
#: most steps per map cell (the map has ~100 cells per scene)
MAX_STEPS = 100_000


#: each scene's main joint driven (0 to 30 deg over 1 s): the elastic layer alone
KINEMATIC = {s: (("drive", "kinematic"), ("drive_deg", ((0.0, 0.0), (1.0, 30.0))))
             for s in ("single_muscle", "knee_flexion")}


def cell_spec(scene: str, integrator: str, k: float, dt: float, steps: int) -> RunSpec:
    mats = (("preset", "paper"), ("paper_muscle_k", k), ("paper_fat_k", k / 2), ("damping", 0.0))
    return RunSpec(scene, "hybrid", integrator, dt, iterations=10, duration=steps * dt,
                   sample_dt=steps * dt, materials=mats, joint=KINEMATIC.get(scene, ()),
                   check_dt=False, steps=steps)


def predicted_limit(scene: str, integrator: str, k: float) -> float:
    from ..build import assemble
    from ..elastic import stable_dt
    sm = assemble(build_scene(cell_spec(scene, integrator, k, 1e-3, 1)))
    return stable_dt(sm.cell, integrator, 0.0, exact=True)


def run_map(scenes=REPORT_SCENES, out_dir="out/stability",
            stiffness=STIFFNESS, steps_dt=STEPS, steps: int = 100,
            executor: cf.Executor | None = None, progress: bool = True) -> list[dict]:
    if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= MAX_STEPS:
        # zero steps would mark every cell stable without running it
        raise ValueError(f"steps per stability-map cell must be an integer from 1 to "
                         f"{MAX_STEPS}, got {steps!r}")
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    with given_or_pool(executor) as ex:
        jobs = {}
        for scene in scenes:
            for integ in INTEGRATORS:
                for k in stiffness:
                    for dt in steps_dt:
                        spec = cell_spec(scene, integ, k, dt, steps)
                        jobs[ex.submit(measure, spec)] = (scene, integ, k, dt)
        limits = {(s, i, k): predicted_limit(s, i, k) for s in scenes for i in INTEGRATORS
                  for k in stiffness}
        with bar(len(jobs), "stability map", "run", enabled=progress) as pb:
            for fut in cf.as_completed(jobs):
                scene, integ, k, dt = jobs[fut]
                r = fut.result()
                pb.update()
                status = {"ok": "stable", "diverged": "diverged"}.get(r["status"], "error")
                rows.append({"scene": scene, "integrator": integ, "stiffness": k, "dt": dt,
                             "status": status, "predicted_limit_s": limits[(scene, integ, k)],
                             "error": r["error"].split(". ")[0][:160]})
    rows.sort(key=lambda r: (r["scene"], INTEGRATORS.index(r["integrator"]), r["stiffness"],
                             r["dt"]))
    with open(out / "stability.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    _markdown(out / "stability.md", rows, stiffness, steps_dt)
    try:
        _plot(out / "stability.png", rows, stiffness, steps_dt)
    except ImportError:
        pass
    return rows


def _markdown(path, rows, stiffness, steps_dt):
    sym = {"stable": "S", "diverged": "D", "error": "E"}
    lines = ["S stable, D diverged (typed error), E stopped with another clear error; "
             "in brackets: the predicted largest stable dt.", ""]
    for scene in sorted({r["scene"] for r in rows}):
        for integ in INTEGRATORS:
            lines.append(f"**{scene}, {integ}**")
            lines.append("")
            lines.append("| k (N/m) | " + " | ".join(f"dt {d:g}" for d in steps_dt)
                         + " | predicted limit (s) |")
            lines.append("|---" * (len(steps_dt) + 2) + "|")
            for k in stiffness:
                cells = [r for r in rows if r["scene"] == scene and r["integrator"] == integ
                         and r["stiffness"] == k]
                cells.sort(key=lambda r: r["dt"])
                lim = cells[0]["predicted_limit_s"] if cells else float("nan")
                lines.append(f"| {k:g} | " + " | ".join(sym[c["status"]] for c in cells)
                             + f" | {lim:.3g} |")
            lines.append("")
    pathlib.Path(path).write_text("\n".join(lines))


def _plot(path, rows, stiffness, steps_dt):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    scenes = sorted({r["scene"] for r in rows})
    colours = {"stable": 0, "diverged": 1, "error": 2}
    fig, axes = plt.subplots(len(scenes), len(INTEGRATORS), figsize=(12, 3.6 * len(scenes)),
                             squeeze=False)
    cmap = matplotlib.colors.ListedColormap(["#7fc97f", "#f0027f", "#fdc086"])
    for a, scene in enumerate(scenes):
        for b, integ in enumerate(INTEGRATORS):
            ax = axes[a][b]
            grid = np.full((len(stiffness), len(steps_dt)), np.nan)
            lim = []
            for r in rows:
                if r["scene"] == scene and r["integrator"] == integ:
                    grid[stiffness.index(r["stiffness"]), steps_dt.index(r["dt"])] = \
                        colours[r["status"]]
            for k in stiffness:
                cand = [r["predicted_limit_s"] for r in rows if r["scene"] == scene
                        and r["integrator"] == integ and r["stiffness"] == k]
                lim.append(cand[0] if cand else np.nan)
            ax.imshow(grid, origin="lower", cmap=cmap, vmin=0, vmax=2, aspect="auto")
            with np.errstate(divide="ignore"):
                x = np.interp(np.log10(np.clip(lim, 1e-12, 1e12)), np.log10(steps_dt),
                              np.arange(len(steps_dt)), left=-0.5, right=len(steps_dt) - 0.5)
            ax.plot(x, np.arange(len(stiffness)), "k--", lw=1, label="predicted limit")
            ax.set_xticks(range(len(steps_dt)), [f"{d:g}" for d in steps_dt])
            ax.set_yticks(range(len(stiffness)), [f"{k:g}" for k in stiffness])
            ax.set_xlabel("dt (s)")
            ax.set_ylabel("k (N/m)")
            ax.set_title(f"{scene}: {integ}", fontsize=9)
    axes[0][0].legend(fontsize=7, loc="upper right")
    fig.suptitle("green stable, magenta diverged (typed error), orange other error", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
