"""Isometric torque-angle curve: the knee held at fixed angles, muscles fully active.

For each angle (0-120 degrees in 15-degree steps by default) the scene's knee
is driven kinematically from 0 to the angle along a smooth ramp (0.8
``settle``, 0.6 s by default) and held, the scene's contracting muscles
active from the start (their schedule's ramp, then held), for ``settle +
hold`` seconds (1.3 s). Each muscle's force (its fibre force with the Hill
model; the mean of its origin and insertion tension with the paper's), its
knee torque, their ratio (the effective moment arm) and its path length are
averaged over the last ``average`` seconds (0.1 s); the excursion moment arm
``-dL/dtheta`` comes from the path lengths of neighbouring angles (central
differences; one-sided at the ends). The markdown table adds the torque of
all tissue on the shank.

Outputs in the directory you name: ``isometric.csv`` (columns ``angle_deg,
muscle, force_n, moment_arm_cm, torque_nm, excursion_arm_cm, myoleg_torque_nm,
fibre_norm, myoleg_fibre_norm``: a row per
angle and active muscle, and one with ``muscle = total``: the sum of their
forces and torques), ``isometric.md`` (the torques, a force-balance table:
what each muscle's origin and insertion pass to its bones, the insertion's
line-of-action arm; and the excursion moment arms),
``isometric.png`` (needs matplotlib, the ``report`` extra) with the band of
maximal isometric knee flexion of healthy men (0.85-1.6 N m per kg body mass,
Sarabon 2021, REFERENCE_DATA). Where myo-sim is installed each row also has
``myoleg_torque_nm``: MyoLeg's torque of the same muscles fully active,
posed statically at the angle (:func:`hybrid.anatomy.myoleg.isometric_torques`,
MuJoCo's own muscle curves), drawn dashed in the plot and a column of the
table (the peer's curve whose shape ours should keep). ``fibre_norm`` is the
muscle's normalised fibre length held there, ``myoleg_fibre_norm`` MyoLeg's
``(L - L_T) / L_0`` at the same pose.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import dataclasses
import pathlib

import numpy as np

from ..data import MAIN_SCENE
from ..progress import log
from .cluster import each_run
from .runs import smooth_drive

ANGLES_DEG = tuple(range(0, 121, 15))
#: maximal isometric knee flexion, N m per kg body mass (REFERENCE_DATA)
LITERATURE_NM_PER_KG = (0.85, 1.6)


def hold_scene(scene: str, angle_deg: float, settle: float, hold: float):
    """The scene with its main joint (the knee) driven to ``angle_deg`` over
    ``settle`` s and held, its contracting muscles active from the start
    (inactive, stiff contracting muscles buckle when the knee is bent into
    them)."""
    from ..scene import load_scene
    sc = load_scene(scene)
    main = sc.joint_or_main("")
    lo, hi = dict(sc.moving_joints())[main].range_deg
    if not lo <= angle_deg <= hi:
        raise ValueError(f"angle {angle_deg:g} deg is outside {scene}'s {main} range "
                         f"[{lo:g}, {hi:g}]")
    sc = smooth_drive(sc, angle_deg, 0.8 * settle, settle + hold + 1.0)
    act = dataclasses.replace(sc.activation, start=0.0)
    return dataclasses.replace(sc, activation=act).with_overrides(
        duration=settle + hold, source=f"isometric {scene}")


def measure_hold(scene: str, angle_deg: float, settle: float = 0.6, hold: float = 0.7,
                 average: float = 0.1) -> list[dict]:
    """Rows (one per active muscle, then ``total``) of one held angle."""
    from ..solvers import make_simulator
    sim = make_simulator(hold_scene(scene, angle_deg, settle, hold))
    m = sim.sm.muscles
    nstep = int(round((settle + hold) / sim.dt))
    every = max(1, int(round(0.005 / sim.dt)))
    keys = ("tension", "torque", "force_at_origin", "force_at_insertion", "insertion_arm",
            "fibre_length", "fibre_length_norm")
    joint_wise = ("torque", "insertion_arm")  # the scene's (first) joint's
    samples, tissue = {k: [] for k in keys}, []
    for i in range(nstep):
        sim.step()
        if sim.time > settle + hold - average - 1e-12 and (i + 1) % every == 0:
            meas = sim.frame(with_positions=False)["muscle"]
            for k in keys:
                v = meas[k][:, 0] if k in joint_wise else meas[k]
                samples[k].append(v[m.active])
            tissue.append(sim.last_tissue_torque)
    mean = {k: np.mean(v, axis=0) for k, v in samples.items()}
    f, t = mean["tension"], mean["torque"]
    rows = []
    for j, name in enumerate([m.names[i] for i in m.active]):
        fi, ti = f[j], t[j]
        rows.append({"angle_deg": float(angle_deg), "muscle": name, "force_n": float(fi),
                     "moment_arm_cm": float(100 * ti / fi) if fi > 0 else 0.0,
                     "torque_nm": float(ti),
                     "origin_n": float(mean["force_at_origin"][j]),
                     "insertion_n": float(mean["force_at_insertion"][j]),
                     "insertion_arm_cm": float(100 * mean["insertion_arm"][j]),
                     "fibre_length_m": float(mean["fibre_length"][j]),
                     "fibre_norm": float(mean["fibre_length_norm"][j])})
    ft, tt = float(f.sum()), float(t.sum())
    rows.append({"angle_deg": float(angle_deg), "muscle": "total", "force_n": ft,
                 "moment_arm_cm": 100 * tt / ft if ft > 0 else 0.0, "torque_nm": tt,
                 "tissue_torque_nm": float(np.mean(tissue))})
    return rows


def run_isometric(scene: str = MAIN_SCENE, out_dir="out/isometric", angles=ANGLES_DEG,
                  executor: cf.Executor | None = None, progress: bool = True) -> list[dict]:
    """Hold every angle (through ``executor``, a process pool by default); write
    the CSV, plot and table; return the rows."""
    out = pathlib.Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; give a directory")
    angles = [float(a) for a in angles]
    for a in angles:  # refuse a bad angle before any run starts
        hold_scene(scene, a, 0.6, 0.7)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for a, r in each_run(measure_hold, scene, angles, "isometric", "angle", executor, progress):
        log.info("isometric %s at %g deg: total %.1f N m", scene, a, r[-1]["torque_nm"])
        rows += r
    rows.sort(key=lambda r: (r["angle_deg"], r["muscle"] == "total", r["muscle"]))
    _excursion_arms(rows)
    _myoleg_torques(scene, rows)
    from ..outputs import AtomicFile
    with AtomicFile(out / "isometric.csv") as f:
        with open(f.tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, ["angle_deg", "muscle", "force_n", "moment_arm_cm",
                                    "torque_nm", "excursion_arm_cm", "myoleg_torque_nm",
                                    "fibre_norm", "myoleg_fibre_norm"],
                               extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
    from ..scene import load_scene
    mass = load_scene(scene).body.mass_kg
    _markdown(out / "isometric.md", rows, mass)
    try:
        _plot(out / "isometric.png", rows, mass)
    except ImportError:
        log.warning("matplotlib not installed (pip install matplotlib): no isometric.png")
    return rows


def _excursion_arms(rows) -> None:
    """``excursion_arm_cm = -dL/dtheta`` per muscle row (cm; 0 for a single
    angle), from the held angles' path lengths; ``total`` rows get none."""
    for m in {r["muscle"] for r in rows if r["muscle"] != "total"}:
        mine = sorted((r for r in rows if r["muscle"] == m), key=lambda r: r["angle_deg"])
        th = np.radians([r["angle_deg"] for r in mine])
        length = np.array([r["fibre_length_m"] for r in mine])
        arm = -np.gradient(length, th) if len(mine) > 1 else np.zeros(len(mine))
        for r, a in zip(mine, arm):
            r["excursion_arm_cm"] = float(100 * a)
    for r in rows:
        r.setdefault("excursion_arm_cm", "")


def _myoleg_torques(scene: str, rows) -> None:
    """``myoleg_torque_nm`` of every row (module docstring; ``""`` where
    myo-sim is missing or MyoLeg lacks the muscle; ``total``: the sum)."""
    from ..anatomy import source, source_table
    from ..scene import load_scene
    sc = load_scene(scene)
    angles = sorted({r["angle_deg"] for r in rows})
    muscles = [r["muscle"] for r in rows if r["muscle"] != "total" and r["angle_deg"] == angles[0]]
    coordinate = source(sc.anatomy.source).coordinates.get(sc.joint_or_main(""))
    theirs = {}
    try:
        from ..anatomy.myoleg import isometric_torques
        if coordinate:
            theirs = isometric_torques(source_table(sc.anatomy.source), muscles, coordinate,
                                       np.radians(angles))
    except ValueError as e:  # myo-sim missing: ours only
        log.warning("%s: MyoLeg's isometric torques left out", e)
    for r in rows:
        k = angles.index(r["angle_deg"])
        if r["muscle"] == "total":
            r["myoleg_torque_nm"] = (float(sum(v[0][k] for v in theirs.values()))
                                     if theirs else "")
        elif r["muscle"] in theirs:
            r["myoleg_torque_nm"] = float(theirs[r["muscle"]][0][k])
            r["myoleg_fibre_norm"] = float(theirs[r["muscle"]][1][k])
        else:
            r["myoleg_torque_nm"] = r["myoleg_fibre_norm"] = ""


def _markdown(path, rows, mass: float) -> None:
    from ..outputs import AtomicFile
    muscles = list(dict.fromkeys(r["muscle"] for r in rows if r["muscle"] != "total"))
    lo, hi = (mass * x for x in LITERATURE_NM_PER_KG)
    lines = ["| angle (deg) | " + " | ".join(f"{m} N m (cm)" for m in muscles)
             + " | total N m | all tissue N m | MyoLeg's total N m |",
             "|---" * (len(muscles) + 4) + "|"]
    for a in sorted({r["angle_deg"] for r in rows}):
        at = {r["muscle"]: r for r in rows if r["angle_deg"] == a}
        cells = [f"{at[m]['torque_nm']:.1f} ({at[m]['moment_arm_cm']:.1f})" for m in muscles]
        theirs = at["total"].get("myoleg_torque_nm", "")
        lines.append(f"| {a:g} | " + " | ".join(cells)
                     + f" | {at['total']['torque_nm']:.1f} | {at['total']['tissue_torque_nm']:.1f}"
                     + (f" | {theirs:.1f} |" if theirs != "" else " | - |"))
    lines.append("")
    lines.append(f"Maximal isometric knee flexion of healthy men: {lo:.0f}-{hi:.0f} N m at "
                 f"{mass:g} kg (0.85-1.6 N m/kg, Sarabon 2021).")
    lines += ["", "Force balance: what each muscle's origin and insertion pass to "
              "their bones (N), and the insertion force's line-of-action moment arm (cm).", "",
              "| angle (deg) | " + " | ".join(f"{m} origin / insertion N (arm cm)"
                                             for m in muscles) + " |",
              "|---" * (len(muscles) + 1) + "|"]
    for a in sorted({r["angle_deg"] for r in rows}):
        at = {r["muscle"]: r for r in rows if r["angle_deg"] == a}
        lines.append(f"| {a:g} | " + " | ".join(
            f"{at[m]['origin_n']:.0f} / {at[m]['insertion_n']:.0f} "
            f"({at[m]['insertion_arm_cm']:.1f})" for m in muscles) + " |")
    lines += ["", "Excursion moment arm -dL/dtheta of each muscle's path, active, cm.", "",
              "| angle (deg) | " + " | ".join(muscles) + " |", "|---" * (len(muscles) + 1) + "|"]
    for a in sorted({r["angle_deg"] for r in rows}):
        at = {r["muscle"]: r for r in rows if r["angle_deg"] == a}
        lines.append(f"| {a:g} | " + " | ".join(f"{at[m]['excursion_arm_cm']:.1f}"
                                                 for m in muscles) + " |")
    with AtomicFile(path) as f:
        pathlib.Path(f.tmp).write_text("\n".join(lines) + "\n")


def _plot(path, rows, mass: float) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..outputs import AtomicFile
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    lo, hi = (mass * x for x in LITERATURE_NM_PER_KG)
    ax.axhspan(lo, hi, color="0.85", label=f"healthy men, maximal ({mass:g} kg)")
    for m in dict.fromkeys(r["muscle"] for r in rows):
        pts = sorted((r["angle_deg"], r["torque_nm"]) for r in rows if r["muscle"] == m)
        x, y = zip(*pts)
        line, = ax.plot(x, y, "k-o" if m == "total" else "-o", lw=2 if m == "total" else 1,
                        ms=3, label=m)
        theirs = sorted((r["angle_deg"], r["myoleg_torque_nm"]) for r in rows
                        if r["muscle"] == m and r.get("myoleg_torque_nm", "") != "")
        if theirs:
            tx, ty = zip(*theirs)
            ax.plot(tx, ty, "--", color=line.get_color(), lw=line.get_linewidth(),
                    label=f"{m}, MyoLeg" if m == "total" else None)
    ax.set_xlabel("knee flexion angle (deg)")
    ax.set_ylabel("knee flexion torque (N m)")
    ax.set_title("isometric torque, contracting muscles fully active (dashed: MyoLeg)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with AtomicFile(path) as f:
        fig.savefig(f.tmp, dpi=110, format="png")
    plt.close(fig)
