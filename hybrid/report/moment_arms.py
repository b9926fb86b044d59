"""Moment arms against MyoLeg: one joint at a time swept passively, each
crossing muscle's excursion moment arm ``-dL/dtheta`` beside the validated
model's.

* **hybrid**: the scene with only that joint moving, driven kinematically
  from the lowest report angle (settled there before t = 0) to the highest
  along a smooth ramp (1.2 s) with no muscle active; at each report angle
  the recorded ``excursion_arm`` of every muscle
  (:meth:`hybrid.muscles.MuscleSet.measure`: the path through the
  cross-section centroids and its tendon, the bones the joint moves turning
  with their riding vertices), interpolated between the frames around it.
* **MyoLeg** (``myo-sim``, Apache-2.0: MyoSuite's MuJoCo conversion of
  Rajagopal et al. 2016), loaded in the same process: the joint's coordinate
  (``knee_angle_r``, ``hip_flexion_r``, ``ankle_angle_r``) set to the angle
  and any coordinates coupled to it (the knee's tibia translations and
  rotations, the patella) set by their equality polynomials, every other
  joint at 0; MuJoCo's tendon length ``L``, and ``-dL/dtheta`` by central
  differences (1e-4 rad) with the coupled coordinates moved consistently.

A muscle is compared at a joint where the tissue table names its
OpenSim/MyoLeg counterpart (``opensim``) and it crosses that joint in MyoLeg
(an arm above 1 mm somewhere). Outputs in the directory you name:
``moment_arms.csv`` (``joint, angle_deg, muscle, hybrid_cm, myoleg_cm``),
``moment_arms.md`` (a table per joint and each muscle's worst difference)
and ``moment_arms_<joint>.png`` (needs matplotlib). A sweep that diverges
(the drawn phantom's hip, at the top edge of its slices) stops the report
for that joint with the angles reached said in the table.
"""

from __future__ import annotations

import csv
import dataclasses
import pathlib

import numpy as np

from ..data import MAIN_SCENE
from ..anatomy.myoleg import myoleg_model, pose
from ..progress import log
from .runs import smooth_points

#: a moment arm smaller than this everywhere: the muscle does not cross the joint, m
CROSSES_M = 1e-3


def myoleg_moment_arms(tendons, angles_deg, joint: str, step: float = 1e-4) -> dict:
    """``{tendon: (len(angles),) m}``: ``-dL/dtheta`` of MyoLeg's tendons about
    its coordinate ``joint`` (e.g. ``knee_angle_r``)."""
    model, data = myoleg_model()
    ids = {t: model.tendon(t).id for t in tendons}
    out = {t: np.zeros(len(angles_deg)) for t in tendons}

    def lengths(angle):
        pose(model, data, {joint: angle})
        return {t: float(data.ten_length[i]) for t, i in ids.items()}

    for k, a in enumerate(np.radians(angles_deg)):
        hi, lo = lengths(a + step), lengths(a - step)
        for t in tendons:
            out[t][k] = -(hi[t] - lo[t]) / (2 * step)
    return out


def report_angles(joint: str, range_deg) -> list:
    """The angles (deg) a joint's moment arms are reported at: the leg's
    (:data:`hybrid.skeleton.leg.REPORT_ANGLES_DEG`) where it is one of them,
    else seven evenly over its range."""
    from ..skeleton.leg import REPORT_ANGLES_DEG
    if joint in REPORT_ANGLES_DEG:
        return [float(x) for x in REPORT_ANGLES_DEG[joint]]
    return np.linspace(*range_deg, 7).tolist()


def sweep_scene(scene: str, max_deg: float, ramp_s: float = 1.2, joint: str | None = None,
                min_deg: float = 0.0):
    """The scene with ``joint`` alone moving, driven passively from ``min_deg``
    (settled there before t = 0) to ``max_deg`` (``joint`` None: the
    anatomy's main joint); its range and damping the scene's."""
    from ..scene import JointSettings, load_scene
    sc = load_scene(scene)
    joint = joint or sc.joint_or_main("")
    given = dict(sc.moving_joints())
    base = given.get(joint, JointSettings())
    drive = JointSettings(range_deg=base.range_deg, damping=base.damping, initial_deg=min_deg,
                          drive="kinematic",
                          drive_deg=smooth_points(min_deg, max_deg, ramp_s, ramp_s + 1.0))
    act = dataclasses.replace(sc.activation, muscles="none")
    return dataclasses.replace(sc, activation=act, excitations=(),
                               joints=((joint, drive),)).with_overrides(
        duration=ramp_s + 0.05, source=f"moment-arm sweep {scene} {joint}")


def hybrid_moment_arms(scene: str, angles_deg, joint: str | None = None
                       ) -> tuple[object, list, dict, tuple]:
    """``(the swept joint's JointDef, muscle names, {muscle: (len(angles),) m},
    (lowest, highest) angle reached, deg)`` from a passive sweep; a sweep
    that diverges ends where it got to (its arms NaN past that)."""
    from ..elastic import DivergenceError
    from ..solvers import make_simulator
    sim = make_simulator(sweep_scene(scene, max(angles_deg), joint=joint,
                                     min_deg=min(min(angles_deg), 0.0)))
    m = sim.sm.muscles
    jdef = sim.sm.body_defs[sim.sm.first_joint.body].joint
    nstep = int(round(sim.sm.scene.simulation.duration / sim.dt))
    theta, arms = [np.degrees(sim.angle)], [sim.frame(False)["muscle"]["excursion_arm"][:, 0]]
    try:
        for _ in range(nstep):
            sim.step()
            theta.append(np.degrees(sim.angle))
            arms.append(sim.frame(with_positions=False)["muscle"]["excursion_arm"][:, 0])
    except DivergenceError as e:
        log.warning("moment-arm sweep of %s's %s stopped at %.1f deg: %s", scene, joint,
                    theta[-1], e)
    theta, arms = np.array(theta), np.array(arms)
    order = np.argsort(theta, kind="stable")
    a = np.asarray(angles_deg, float)
    inside = (a >= theta.min() - 1e-6) & (a <= theta.max() + 1e-6)
    return jdef, m.names, {n: np.where(inside, np.interp(a, theta[order], arms[order, i]),
                                       np.nan)
                           for i, n in enumerate(m.names)}, (theta.min(), theta.max())


def run_moment_arms(scene: str = MAIN_SCENE, out_dir="out/moment_arms",
                    angles=None, joints=None) -> list[dict]:
    """Both sides for each of ``joints`` (None: the anatomy's main joint;
    ``angles``: deg, one list for all; default :func:`report_angles`), the
    CSV, tables and plots; returns the rows."""
    from ..anatomy import source, source_table
    from ..outputs import AtomicFile
    from ..scene import load_scene
    out = pathlib.Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; give a directory")
    sc = load_scene(scene)
    known = source(sc.anatomy.source).joints
    ranges = dict(sc.moving_joints())
    sweeps = {}
    for joint in joints or (sc.joint_or_main(""),):
        if joint not in known:
            raise ValueError(f"{scene}'s anatomy has no joint {joint!r}; its joints: "
                             f"{', '.join(known)}")
        lo, hi = ranges[joint].range_deg if joint in ranges else known[joint]
        a = [float(x) for x in angles] if angles is not None else report_angles(joint, (lo, hi))
        if min(a) < lo or max(a) > hi:
            raise ValueError(f"angles must lie in [{lo:g}, {hi:g}] deg ({scene}'s {joint} "
                             f"range)")
        sweeps[joint] = a
    table = {t.name: t for t in source_table(sc.anatomy.source).muscles}
    rows, reached = [], {}
    for joint, a in sweeps.items():
        jdef, names, ours, reached[joint] = hybrid_moment_arms(scene, a, joint)
        if not jdef.opensim:
            raise ValueError(f"{scene}'s {jdef.name} joint names no OpenSim/MyoLeg coordinate")
        pairs = [(n, table[n].opensim) for n in names if n in table and table[n].opensim]
        theirs = myoleg_moment_arms([f"{o}_tendon" for _, o in pairs], a, jdef.opensim)
        for n, o in pairs:
            h, y = ours[n], theirs[f"{o}_tendon"]
            if np.abs(y).max() < CROSSES_M:  # it does not cross the joint in MyoLeg
                continue
            for ang, hv, yv in zip(a, h, y):
                if np.isfinite(hv):
                    rows.append({"joint": joint, "angle_deg": ang, "muscle": n,
                                 "hybrid_cm": float(100 * hv), "myoleg_cm": float(100 * yv)})
    out.mkdir(parents=True, exist_ok=True)
    with AtomicFile(out / "moment_arms.csv") as f:
        with open(f.tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, ["joint", "angle_deg", "muscle", "hybrid_cm", "myoleg_cm"])
            w.writeheader()
            w.writerows(rows)
    _markdown(out / "moment_arms.md", rows, scene, reached)
    for joint in sweeps:
        try:
            _plot(out / f"moment_arms_{joint}.png", [r for r in rows if r["joint"] == joint],
                  joint)
        except ImportError:
            log.warning("matplotlib not installed (pip install matplotlib): no plots")
            break
    return rows


def worst_differences(rows, joint: str | None = None) -> dict:
    """``{muscle: largest |hybrid - myoleg| over the angles, cm}`` (of one
    joint's rows, or all)."""
    out = {}
    for r in rows:
        if joint is not None and r["joint"] != joint:
            continue
        d = abs(r["hybrid_cm"] - r["myoleg_cm"])
        out[r["muscle"]] = max(out.get(r["muscle"], 0.0), d)
    return out


def _markdown(path, rows, scene: str, reached: dict) -> None:
    from ..outputs import AtomicFile
    from ..skeleton.leg import JOINT_POSITIVE as sign
    lines = []
    for joint, (lo, hi) in reached.items():
        mine = [r for r in rows if r["joint"] == joint]
        muscles = list(dict.fromkeys(r["muscle"] for r in mine))
        angles = sorted({r["angle_deg"] for r in mine})
        at = {(r["muscle"], r["angle_deg"]): r for r in mine}
        positive = sign.get(joint, "the angle")
        lines += [f"{joint.capitalize()} excursion moment arms, {scene} (passive sweep, "
                  f"{lo:.0f} to {hi:.0f} deg reached) / MyoLeg, cm ({positive} positive).", "",
                  "| muscle | " + " | ".join(f"{a:g} deg" for a in angles) + " | worst diff |",
                  "|---" * (len(angles) + 2) + "|"]
        worst = worst_differences(mine)
        for m in muscles:
            cells = [f"{at[m, a]['hybrid_cm']:.1f} / {at[m, a]['myoleg_cm']:.1f}"
                     if (m, a) in at else "-" for a in angles]
            lines.append(f"| {m} | " + " | ".join(cells) + f" | {worst[m]:.1f} |")
        lines.append("")
    with AtomicFile(path) as f:
        pathlib.Path(f.tmp).write_text("\n".join(lines))


def _plot(path, rows, joint: str) -> None:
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
    fig.supxlabel(f"{joint} angle (deg)", fontsize=8)
    fig.supylabel("moment arm (cm)", fontsize=8)
    fig.tight_layout()
    with AtomicFile(path) as f:
        fig.savefig(f.tmp, dpi=110, format="png")
    plt.close(fig)
