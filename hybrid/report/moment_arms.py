"""Moment arms against MyoLeg: the knee swept passively, each knee-crossing
muscle's excursion moment arm ``-dL/dtheta`` beside the validated model's.

* **hybrid**: the scene with its knee driven kinematically from 0 to
  ``max_deg`` along a smooth ramp (1.2 s) with no muscle active; at each
  report angle the recorded ``excursion_arm`` of every muscle
  (:meth:`hybrid.muscles.MuscleSet.measure`: the path through the
  cross-section centroids, the distal bones turning with their riding
  vertices), interpolated between the frames around it.
* **MyoLeg** (``myo-sim``, Apache-2.0: MyoSuite's MuJoCo conversion of
  Rajagopal et al. 2016), loaded in the same process: ``knee_angle_r`` set to
  the angle and its coupled coordinates (tibia translations and rotations,
  the patella) set by their equality polynomials, every other joint at 0;
  MuJoCo's tendon length ``L``, and ``-dL/dtheta`` by central differences
  (1e-4 rad) with the coupled coordinates moved consistently.

A muscle is compared where the tissue table names its OpenSim/MyoLeg
counterpart (``opensim``) and it crosses the knee in MyoLeg (an arm above
1 mm somewhere). Outputs in the directory you name:
``moment_arms.csv`` (``joint, angle_deg, muscle, hybrid_cm, myoleg_cm``),
``moment_arms.md`` (the table and each muscle's worst difference) and
``moment_arms.png`` (needs matplotlib). Only the knee: the scenes' hip and
ankle do not move yet.
"""

from __future__ import annotations

import csv
import dataclasses
import pathlib

import numpy as np

from ..anatomy.myoleg import myoleg_model, set_coupled
from ..progress import log
from .runs import smooth_drive

ANGLES_DEG = tuple(range(0, 121, 15))
#: a moment arm smaller than this everywhere: the muscle does not cross the joint, m
CROSSES_M = 1e-3


def myoleg_moment_arms(tendons, angles_deg, joint: str, step: float = 1e-4) -> dict:
    """``{tendon: (len(angles),) m}``: ``-dL/dtheta`` of MyoLeg's tendons about
    its coordinate ``joint`` (e.g. ``knee_angle_r``)."""
    import mujoco
    model, data = myoleg_model()
    ids = {t: model.tendon(t).id for t in tendons}
    out = {t: np.zeros(len(angles_deg)) for t in tendons}

    def lengths(angle):
        set_coupled(model, data, joint, angle)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_tendon(model, data)
        return {t: float(data.ten_length[i]) for t, i in ids.items()}

    for k, a in enumerate(np.radians(angles_deg)):
        hi, lo = lengths(a + step), lengths(a - step)
        for t in tendons:
            out[t][k] = -(hi[t] - lo[t]) / (2 * step)
    return out


def sweep_scene(scene: str, max_deg: float, ramp_s: float = 1.2):
    """The scene with its knee driven passively from 0 to ``max_deg``."""
    from ..scene import load_scene
    sc = load_scene(scene)
    body = smooth_drive(sc.body, max_deg, ramp_s, ramp_s + 1.0)
    act = dataclasses.replace(sc.activation, muscles="none")
    return dataclasses.replace(sc, body=body, activation=act, excitations=()).with_overrides(
        duration=ramp_s + 0.05, source=f"moment-arm sweep {scene}")


def hybrid_moment_arms(scene: str, angles_deg) -> tuple[object, list, dict]:
    """``(the swept joint's JointDef, muscle names, {muscle: (len(angles),) m})``
    from a passive sweep."""
    from ..solvers import make_simulator
    sim = make_simulator(sweep_scene(scene, max(angles_deg)))
    m = sim.sm.muscles
    joint = sim.sm.body_defs[sim.sm.hinge.body].joint  # the scene's (first) joint
    nstep = int(round(sim.sm.scene.simulation.duration / sim.dt))
    theta, arms = [], []
    for _ in range(nstep):
        sim.step()
        theta.append(np.degrees(sim.angle))
        arms.append(sim.frame(with_positions=False)["muscle"]["excursion_arm"][:, 0])
    theta, arms = np.array(theta), np.array(arms)
    order = np.argsort(theta, kind="stable")
    return joint, m.names, {n: np.interp(angles_deg, theta[order], arms[order, i])
                            for i, n in enumerate(m.names)}


def run_moment_arms(scene: str = "knee_flexion", out_dir="out/moment_arms",
                    angles=ANGLES_DEG) -> list[dict]:
    """Both sides, the CSV, table and plot; returns the rows."""
    from ..anatomy import source_table
    from ..outputs import AtomicFile
    from ..scene import load_scene
    out = pathlib.Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; give a directory")
    angles = [float(a) for a in angles]
    lo, hi = load_scene(scene).body.knee_range_deg
    if min(angles) < max(lo, 0.0) or max(angles) > hi:
        raise ValueError(f"angles must lie in [{max(lo, 0.0):g}, {hi:g}] deg ({scene}'s knee "
                         f"range)")
    table = {t.name: t for t in source_table(load_scene(scene).anatomy.source).muscles}
    joint, names, ours = hybrid_moment_arms(scene, angles)
    if not joint.opensim:
        raise ValueError(f"{scene}'s {joint.name} joint names no OpenSim/MyoLeg coordinate")
    pairs = [(n, table[n].opensim) for n in names if n in table and table[n].opensim]
    theirs = myoleg_moment_arms([f"{o}_tendon" for _, o in pairs], angles, joint.opensim)
    rows = []
    for n, o in pairs:
        h, y = ours[n], theirs[f"{o}_tendon"]
        if np.abs(y).max() < CROSSES_M:  # it does not cross the knee in MyoLeg
            continue
        for a, hv, yv in zip(angles, h, y):
            rows.append({"joint": joint.name, "angle_deg": a, "muscle": n,
                         "hybrid_cm": float(100 * hv), "myoleg_cm": float(100 * yv)})
    out.mkdir(parents=True, exist_ok=True)
    with AtomicFile(out / "moment_arms.csv") as f:
        with open(f.tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, ["joint", "angle_deg", "muscle", "hybrid_cm", "myoleg_cm"])
            w.writeheader()
            w.writerows(rows)
    _markdown(out / "moment_arms.md", rows, scene)
    try:
        _plot(out / "moment_arms.png", rows)
    except ImportError:
        log.warning("matplotlib not installed (pip install -e '.[report]'): no moment_arms.png")
    return rows


def worst_differences(rows) -> dict:
    """``{muscle: largest |hybrid - myoleg| over the angles, cm}``."""
    out = {}
    for r in rows:
        d = abs(r["hybrid_cm"] - r["myoleg_cm"])
        out[r["muscle"]] = max(out.get(r["muscle"], 0.0), d)
    return out


def _markdown(path, rows, scene: str) -> None:
    from ..outputs import AtomicFile
    muscles = list(dict.fromkeys(r["muscle"] for r in rows))
    angles = sorted({r["angle_deg"] for r in rows})
    at = {(r["muscle"], r["angle_deg"]): r for r in rows}
    lines = [f"Knee excursion moment arms, {scene} (passive sweep) / MyoLeg, cm "
             "(flexion positive).", "",
             "| muscle | " + " | ".join(f"{a:g} deg" for a in angles) + " | worst diff |",
             "|---" * (len(angles) + 2) + "|"]
    worst = worst_differences(rows)
    for m in muscles:
        cells = [f"{at[m, a]['hybrid_cm']:.1f} / {at[m, a]['myoleg_cm']:.1f}" for a in angles]
        lines.append(f"| {m} | " + " | ".join(cells) + f" | {worst[m]:.1f} |")
    with AtomicFile(path) as f:
        pathlib.Path(f.tmp).write_text("\n".join(lines) + "\n")


def _plot(path, rows) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..outputs import AtomicFile
    muscles = list(dict.fromkeys(r["muscle"] for r in rows))
    ncol = 4
    nrow = (len(muscles) + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.0 * ncol, 2.4 * nrow), squeeze=False,
                             sharex=True)
    for ax, m in zip(axes.ravel(), muscles):
        pts = sorted((r["angle_deg"], r["hybrid_cm"], r["myoleg_cm"]) for r in rows
                     if r["muscle"] == m)
        a, h, y = zip(*pts)
        ax.plot(a, y, "k-", lw=1.5, label="MyoLeg")
        ax.plot(a, h, "-o", ms=3, color="C3", label="hybrid")
        ax.set_title(m, fontsize=8)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(muscles):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7)
    fig.supxlabel("knee flexion (deg)", fontsize=8)
    fig.supylabel("moment arm (cm)", fontsize=8)
    fig.tight_layout()
    with AtomicFile(path) as f:
        fig.savefig(f.tmp, dpi=110, format="png")
    plt.close(fig)
