"""Error against run time: which integrator and time step to use for what accuracy.

For each scene: a converged reference (the pure solver, symplectic, at a very
small dt; its difference to the same solver at twice that dt is reported as
the evidence of convergence), then a sweep over solver (hybrid, pure) x
integrator (paper, symplectic, implicit with several iteration counts) x dt
(a factor of 2 apart, from small to the largest that runs), and on the
paper-model knee (``knee_flexion_paper_model``, whose contracting cells
are stiff) the multirate symplectic step (the stiff cells subcycled, the
substep kept at 1/6 ms: ``stiff_substeps = 6 dt / 1 ms``). The default
``knee_flexion`` (Hill-type muscles on soft cells) needs no multirate step;
on it a few runs are repeated with the riding vertices on the other
velocity than the default's (``riding_velocity``: :data:`OTHER_RIDING`). Every run is
measured against the reference at the same report times (every 10 ms; a
step that does not divide them is interpolated between the two steps round
each, :func:`hybrid.report.runs.measure`): knee angle (max and RMS,
degrees), skin vertex positions (RMS, mm), muscle tension (relative RMS),
and wall time per simulated second.

Runs are independent and go through a ``concurrent.futures.Executor``: a
process pool by default; pass any executor with ``submit`` (e.g.
``dask.distributed.Client().get_executor()``; ``hybrid report
--scheduler ADDRESS``, :mod:`hybrid.report.cluster`) to run a large sweep on
a cluster unchanged.

Outputs, in the directory you name: ``runs.csv`` (one row per run),
``error_vs_runtime.png`` (log-log, one line per solver and integrator; needs
matplotlib, the ``report`` extra) and ``error_vs_runtime.md``.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import pathlib

import numpy as np

from ..data import REPORT_SCENES
from ..progress import bar, log
from .cluster import given_or_pool
from .runs import RIDING_LABELS, RunSpec, errors_against, measure, variant

COLUMNS = ["scene", "solver", "integrator", "iterations", "dt", "substeps", "stiff_substeps",
           "riding_velocity", "overrides", "status",
           "wall_per_sim_s", "angle_max_deg", "angle_rms_deg", "skin_rms_mm",
           "tension_rel_rms", "error"]

#: per scene: (duration s, reference dt s, symplectic dts, implicit dts)
PLANS = {
    "single_muscle": (0.3, 1 / 128000, [1 / 64000, 1 / 32000, 1 / 16000, 1 / 8000, 1 / 4000,
                                          1 / 2000, 1 / 1000],
                      [1 / 4000, 1 / 2000, 1 / 1000, 1 / 500, 1 / 250, 1 / 125]),
    "knee_flexion": (0.3, 1 / 80000, [1 / 40000, 1 / 20000, 1 / 10000, 1 / 5000, 1 / 2500,
                                      1 / 1000, 1.25 / 1000, 1.5 / 1000, 2 / 1000],
                     [1 / 4000, 1 / 2000, 1 / 1000, 1 / 500, 3 / 1000, 4 / 1000]),
    "knee_flexion_paper_model": (0.3, 1 / 80000, [1 / 40000, 1 / 20000, 1 / 10000, 1 / 5000,
                                                  1 / 2500], [1 / 4000, 1 / 2000, 1 / 1000,
                                                              1 / 500]),
}
QUICK = {"single_muscle": (0.05, 1 / 16000, [1 / 8000, 1 / 4000], [1 / 2000, 1 / 1000])}
#: per scene: multirate symplectic (dt s, stiff substeps), the stiff substep 1/6 ms
MULTIRATE = {"knee_flexion_paper_model": [(1 / 250, 24), (1 / 500, 12), (1 / 1000, 6),
                                          (1 / 2000, 3)]}
#: per scene: (integrator, dt s, riding_velocity) run with the riding vertices
#: on the other velocity than the default's, for comparison: the explicit step
#: on the bones' start velocities (the coupling before the extrapolation), the
#: implicit one extrapolated
OTHER_RIDING = {"knee_flexion": [("symplectic", 1 / 1000, "start"),
                                 ("symplectic", 2 / 1000, "start"),
                                 ("implicit", 1 / 1000, "extrapolated"),
                                 ("implicit", 2 / 1000, "extrapolated")]}
#: per scene: (integrator, dt s, [materials] overrides) also run: the knee at
#: 2 ms with the volume sweeps that keep its volumes within bounds at that step
#: (scripts/benchmark.py's ``dt_2ms``)
OVERRIDES = {"knee_flexion": [("symplectic", 2 / 1000, (("volume_iterations", 9),
                                                          ("fat_volume_iterations", 6),
                                                          ("volume_tolerance", 1e-3)))]}


def plan(scene: str, quick: bool = False) -> tuple[RunSpec, RunSpec, list[RunSpec]]:
    """The reference, its convergence check, and the sweep of one scene."""
    plans = QUICK if quick else PLANS
    if scene not in plans:
        raise ValueError(f"no sweep plan for scene {scene!r}; plans exist for {', '.join(plans)}")
    duration, dt_ref, sym, imp = plans[scene]
    ref = RunSpec(scene, "pure", "symplectic", dt_ref, duration=duration)
    ref2 = RunSpec(scene, "pure", "symplectic", 2 * dt_ref, duration=duration)
    runs = []
    for solver in ("hybrid", "pure"):
        for dt in sym:
            runs.append(RunSpec(scene, solver, "symplectic", dt, duration=duration))
            runs.append(RunSpec(scene, solver, "paper", dt, duration=duration))
        for it in (3, 10):
            for dt in imp:
                runs.append(RunSpec(scene, solver, "implicit", dt, iterations=it,
                                    duration=duration))
        for dt, n in ([] if quick else MULTIRATE.get(scene, [])):
            runs.append(RunSpec(scene, solver, "symplectic", dt, stiff_substeps=n,
                                duration=duration))
    for integrator, dt, riding in ([] if quick else OTHER_RIDING.get(scene, [])):
        runs.append(RunSpec(scene, "hybrid", integrator, dt, iterations=3, duration=duration,
                            riding_velocity=riding))
    for integrator, dt, mat in ([] if quick else OVERRIDES.get(scene, [])):
        runs.append(RunSpec(scene, "hybrid", integrator, dt, iterations=3, duration=duration,
                            materials=mat))
    return ref, ref2, runs


def _key(r: dict) -> str:
    return (f"{r['solver']} "
            f"{variant(r['integrator'], r['iterations'], r['stiff_substeps'], r['riding_velocity'])}"
            + (f" ({r['overrides']})" if r.get("overrides") else ""))


def _row(run: dict, ref: dict) -> dict:
    s = run["spec"]
    row = {"scene": s.scene, "solver": s.solver, "integrator": s.integrator,
           "iterations": s.iterations if s.integrator == "implicit" else "",
           "dt": s.dt, "substeps": s.substeps,
           "stiff_substeps": s.stiff_substeps if s.stiff_substeps > 1 else "",
           "riding_velocity": s.riding_velocity,
           "overrides": " ".join(f"{k}={v}" for k, v in s.materials), "status": run["status"],
           "error": run["error"].split(". ")[0][:200]}
    if run["status"] == "ok":
        row["wall_per_sim_s"] = run["wall_s"] / max(run["simulated_s"], 1e-12)
        row.update(errors_against(run, ref))
    return row


def run_sweep(scenes=REPORT_SCENES, out_dir="out/error_vs_runtime",
              executor: cf.Executor | None = None, quick: bool = False,
              progress: bool = True) -> dict:
    """Run the sweep, write the CSV, plot and table; return the summary.

    ``progress``: a bar on a terminal; each finished run is also logged
    (``logging``, INFO)."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows, summary = [], {}
    with given_or_pool(executor) as ex:
        for scene in scenes:
            ref_spec, ref2_spec, specs = plan(scene, quick)
            futures = {ex.submit(measure, s): s for s in [ref_spec, ref2_spec] + specs}
            results = {}
            with bar(len(futures), scene, "run", enabled=progress) as pb:
                for fut in cf.as_completed(futures):
                    spec = futures[fut]
                    r = results[spec] = fut.result()
                    log.info("%s: %s dt=%.3g %s (%.1f s)", scene, spec.label(), spec.dt,
                             r["status"], r["wall_s"])
                    pb.update()
            ref = results[ref_spec]
            if ref["status"] != "ok":
                raise RuntimeError(f"the reference run of {scene} failed: {ref['error']}")
            evidence = errors_against(results[ref2_spec], ref)
            scene_rows = [_row(results[s], ref) for s in specs]
            rows += scene_rows
            best = _best(scene_rows, 0.5)
            summary[scene] = {"reference": {"solver": "pure", "integrator": "symplectic",
                                            "dt": ref_spec.dt, "duration": ref_spec.duration},
                              "reference_check_2dt": evidence,
                              "best_within_0.5_deg": best,
                              "paper_scheme": _paper_extrapolation(scene, scene_rows, best)}
    _write_csv(out / "runs.csv", rows)
    _write_markdown(out / "error_vs_runtime.md", rows, summary)
    try:
        _plot(out / "error_vs_runtime.png", rows)
        summary["plot"] = str(out / "error_vs_runtime.png")
    except ImportError:
        summary["plot"] = "matplotlib not installed (pip install matplotlib)"
    summary["csv"] = str(out / "runs.csv")
    return summary


def _paper_extrapolation(scene: str, rows: list[dict], best: dict) -> dict:
    """The paper's scheme is refused or diverges at every step tried; what it
    would cost at its predicted stable step, from the measured cost of one
    explicit step (the symplectic runs'), and how much faster the best run is."""
    from ..build import assemble
    from ..elastic import stable_dt
    from ..scene import load_scene
    sc = load_scene(scene)
    sm = assemble(sc)
    limit = stable_dt(sm.cell, "paper", sc.materials.damping, exact=sm.cell.nvert < 20000)
    sym = [r for r in rows if r["status"] == "ok" and r["integrator"] == "symplectic"
           and r["solver"] == "hybrid" and not r["stiff_substeps"]]
    out = {"ran": any(r["status"] == "ok" for r in rows if r["integrator"] == "paper"),
           "predicted_stable_dt_s": limit}
    if sym and limit > 0 and best:
        per_step = min(r["wall_per_sim_s"] * r["dt"] for r in sym)
        out["extrapolated_wall_per_sim_s"] = per_step / limit
        fastest = min(b["wall_per_sim_s"] for b in best.values())
        out["best_speedup"] = out["extrapolated_wall_per_sim_s"] / fastest
    return out


def _best(rows: list[dict], tol_deg: float) -> dict:
    """Fastest run meeting ``tol_deg`` per (solver, integrator, iterations), and
    the speed-ups over the paper's scheme where it met it at all."""
    best = {}
    for r in rows:
        if r["status"] != "ok" or r.get("angle_max_deg", np.inf) > tol_deg:
            continue
        key = _key(r)
        if key not in best or r["wall_per_sim_s"] < best[key]["wall_per_sim_s"]:
            best[key] = {"dt": r["dt"], "wall_per_sim_s": r["wall_per_sim_s"],
                         "angle_max_deg": r["angle_max_deg"]}
    return best


def _write_csv(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in COLUMNS})


def _fmt(v, spec=".3g"):
    return "" if v in ("", None) else format(v, spec)


def _write_markdown(path, rows, summary):
    lines = ["| scene | solver | integrator | it | dt (s) | stiff substeps | status | "
             "wall s / sim s | angle max (deg) | angle RMS (deg) | skin RMS (mm) | "
             "tension rel RMS |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        riding = RIDING_LABELS.get(r["riding_velocity"])
        start = f" ({riding})" if riding else ""
        if r["overrides"]:
            start += f" ({r['overrides']})"
        lines.append(f"| {r['scene']} | {r['solver']} | {r['integrator']}{start} | {r['iterations']} | "
                     f"{r['dt']:.3g} | {r['stiff_substeps']} | {r['status']} | "
                     f"{_fmt(r.get('wall_per_sim_s'))} | "
                     f"{_fmt(r.get('angle_max_deg'))} | {_fmt(r.get('angle_rms_deg'))} | "
                     f"{_fmt(r.get('skin_rms_mm'))} | {_fmt(r.get('tension_rel_rms'))} |")
    lines.append("")
    for scene, s in summary.items():
        lines.append(f"**{scene}**: reference {s['reference']}; the same at 2 dt differs by "
                     f"{s['reference_check_2dt']}.")
        lines.append("")
        lines.append("Fastest setting with the knee angle within 0.5 deg of the reference:")
        lines.append("")
        for key, b in sorted(s["best_within_0.5_deg"].items(), key=lambda kv: kv[1]["wall_per_sim_s"]):
            lines.append(f"- {key}: dt {b['dt']:.3g} s, {b['wall_per_sim_s']:.3g} s wall per "
                         f"simulated s (max error {b['angle_max_deg']:.3g} deg)")
        p = s.get("paper_scheme", {})
        if "extrapolated_wall_per_sim_s" in p:
            lines.append(f"- paper (eqs. 1-2): ran at no step tried; its predicted stable step "
                         f"is {p['predicted_stable_dt_s']:.2g} s, i.e. about "
                         f"{p['extrapolated_wall_per_sim_s']:.3g} s wall per simulated s: the "
                         f"fastest setting above is ~{p['best_speedup']:.0f}x faster")
        lines.append("")
    pathlib.Path(path).write_text("\n".join(lines) + "\n")


def _plot(path, rows):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    scenes = sorted({r["scene"] for r in rows})
    fig, axes = plt.subplots(1, len(scenes), figsize=(6 * len(scenes), 4.5), squeeze=False)
    for ax, scene in zip(axes[0], scenes):
        groups = {}
        for r in rows:
            if r["scene"] == scene and r["status"] == "ok" and r.get("angle_max_deg", 0) > 0:
                key = _key(r)
                groups.setdefault(key, []).append((r["wall_per_sim_s"], r["angle_max_deg"]))
        for key, pts in sorted(groups.items()):
            pts.sort()
            x, y = zip(*pts)
            ax.loglog(x, y, "o-" if "hybrid" in key else "s--", label=key)
        ax.axhline(0.5, color="grey", lw=0.8, ls=":")
        ax.set_xlabel("wall time per simulated second (s)")
        ax.set_ylabel("max knee-angle error (deg)")
        ax.set_title(scene)
        ax.legend(fontsize=7)
        ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
