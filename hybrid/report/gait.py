"""Muscles and tissue through a recorded motion: ``hybrid report gait``.

The scene (``knee_flexion`` by default) is driven by a recorded motion
(:mod:`hybrid.motion`; its controls file, if given, excites the muscles)
and, every ``every`` steps, records per muscle its musculotendon length
(the belly's path plus its tendons', m: ``mtu_length``, a fleshy origin
counted from the tissue table's ``mtu_top``), its normalised fibre length and
its activation, beside MyoLeg's musculotendon length with the same
coordinates (myo-sim, its coupled knee posed by
:func:`hybrid.anatomy.myoleg.set_coupled`; left empty where myo-sim is not
installed or the muscle has no MyoLeg counterpart). Writes into ``out``:

* ``gait.csv``: ``time, muscle, hybrid_mtu_m, myoleg_mtu_m,
  hybrid_fibre_norm, myoleg_fibre_norm, activation`` (MyoLeg's normalised
  fibre length: its MuJoCo muscles' ``(L - L_T) / L_0``);
* ``health.csv``: per frame the worst muscle volume change, the muscle and
  fat cells' lowest and highest volume ratio J, the cells with J <= 0, and
  the deepest skin vertex inside another part of the skin, a muscle or a
  bone, mm (:class:`hybrid.report.crease.TissueProbe`);
* ``gait.md``: per muscle the RMS difference of the two musculotendon
  lengths and their correlation (where MyoLeg's range passes 1 cm), and the
  tissue's health over the whole motion;
* ``gait.png``: the joint angles, and the lengths (beside MyoLeg's) and
  activations of the muscle groups Gait10dof18musc lumps
  (``hybrid/data/muscle_names.json``).
"""

from __future__ import annotations

import csv
import pathlib

import numpy as np

from ..data import MAIN_SCENE
from ..progress import bar, log

#: a musculotendon length range below this: too flat for a correlation, m
FLAT_M = 0.01


class MyoLegLengths:
    """MyoLeg's musculotendon and normalised fibre lengths at given
    coordinates (myo-sim's model; raises ValueError where it is missing)."""

    def __init__(self, muscles: list, table):
        from ..anatomy.myoleg import architecture, muscle_parts, myoleg_model
        self.model, self.data = myoleg_model()
        opensim = {t.name: t.opensim for t in table.muscles}
        parts = muscle_parts(table)
        self.arch = architecture(self.model)
        self.tendon = {}
        for m in muscles:
            name = opensim.get(m)
            if name:
                try:
                    self.tendon[m] = self.model.tendon(f"{name}_tendon").id
                except KeyError:
                    pass
        self.parts = {m: parts[m] for m in muscles if parts.get(m)}  # its MyoLeg muscles

    def lengths(self, coordinates: dict) -> tuple[dict, dict]:
        """``({muscle: musculotendon length m}, {muscle: normalised fibre
        length})`` with the coordinates (name -> rad) set, the knee's coupled
        ones following it; the fibre length is MuJoCo's muscle model's ``(L -
        L_T) / L_0`` (:func:`hybrid.anatomy.myoleg.architecture`), over a
        muscle's several MyoLeg parts their F0-weighted mean (as
        :func:`hybrid.anatomy.myoleg.hill_architecture` takes its rest value)."""
        from ..anatomy.myoleg import normalised_fibre_length, pose
        m, d = self.model, self.data
        pose(m, d, coordinates)
        norm = {mus: normalised_fibre_length(m, d, parts, self.arch)
                for mus, parts in self.parts.items()}
        return {mus: float(d.ten_length[t]) for mus, t in self.tendon.items()}, norm


def run_gait(motion, out_dir, excitations=None, convention: str = "rajagopal",
             scene: str = MAIN_SCENE, every: int = 10, progress: bool = True) -> dict:
    """Run ``scene`` driven by ``motion`` and write the report (module
    docstring); returns its summary (``muscles``: per muscle RMS cm and
    correlation; ``health``: the worst figures)."""
    from ..anatomy import source, source_table
    from ..outputs import AtomicFile, check_paths
    from ..scene import load_scene
    from ..solvers import make_simulator
    out = pathlib.Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; a report goes into a directory")
    check_paths({"--motion": motion, **({"--excitations": excitations} if excitations else {})},
                {})
    sc = load_scene(scene).with_motion(motion, convention)
    if excitations:
        sc = sc.with_excitations(excitations)
    sim = make_simulator(sc)
    muscles = sim.sm.muscles
    names = muscles.names
    coords = source(sc.anatomy.source).coordinates
    try:
        theirs = MyoLegLengths(names, source_table(sc.anatomy.source))
    except ValueError as e:  # myo-sim missing: our side only
        log.warning("%s: MyoLeg's lengths left out", e)
        theirs = None
    from .crease import TissueProbe
    probe = TissueProbe(sim.sm)
    cm, kinds = sim.sm.cell, sim.sm.cell_kind
    v0 = muscles.volumes(cm.vert_rest)
    rows, health = [], []
    nstep = int(round(sc.simulation.duration / sim.dt))
    with bar(nstep, "gait", "step", enabled=progress) as pb:
        for i in range(nstep + 1):
            if i % every == 0 or i == nstep:
                f = sim.frame(with_positions=False)["muscle"]
                mtu = f["mtu_length"]
                mine = dict(zip(sim.joint_names, sim.angles))
                ref, ref_norm = (theirs.lengths({coords[j]: q for j, q in mine.items()
                                                 if j in coords})
                                 if theirs is not None else ({}, {}))
                for k, n in enumerate(names):
                    rows.append({"time": sim.time, "muscle": n, "hybrid_mtu_m": float(mtu[k]),
                                 "myoleg_mtu_m": ref.get(n, ""),
                                 "hybrid_fibre_norm": float(f["fibre_length_norm"][k]),
                                 "myoleg_fibre_norm": ref_norm.get(n, ""),
                                 "activation": float(f["activation"][k])})
                j = cm.volumes(sim.state.vert_pos) / cm.cell_volume
                mus, fat = j[kinds == "muscle"], j[kinds == "fat"]
                depth = probe(sim)
                health.append({
                    "time": sim.time, **{f"{joint}_deg": float(np.degrees(q))
                                         for joint, q in mine.items()},
                    "muscle_volume_change": float(np.abs(muscles.volumes(sim.state.vert_pos)
                                                         / v0 - 1).max()),
                    "muscle_j_min": float(mus.min()) if mus.size else "",
                    "muscle_j_max": float(mus.max()) if mus.size else "",
                    "fat_j_min": float(fat.min()) if fat.size else "",
                    "fat_j_max": float(fat.max()) if fat.size else "",
                    "inverted_cells": int((j <= 0).sum()),
                    **{f"{k}_mm": depth[f"{k}_mm"]
                       for k in ("skin_in_skin", "skin_in_muscle", "skin_in_bone")}})
            if i == nstep:
                break
            sim.step()
            pb.update()
    summary = _summary(rows, health, names)
    out.mkdir(parents=True, exist_ok=True)
    for name, data in (("gait.csv", rows), ("health.csv", health)):
        with AtomicFile(out / name) as fa:
            with open(fa.tmp, "w", newline="") as fh:
                w = csv.DictWriter(fh, list(data[0]))
                w.writeheader()
                w.writerows(data)
    with AtomicFile(out / "gait.md") as fa:
        pathlib.Path(fa.tmp).write_text(_markdown(summary, sc, motion))
    try:
        _plot(out / "gait.png", rows, health, sim.joint_names)
    except ImportError:
        log.warning("matplotlib not installed (pip install matplotlib): no plot")
    return summary


def _summary(rows, health, names) -> dict:
    muscles = {}
    for n in names:
        mine = [r for r in rows if r["muscle"] == n and r["myoleg_mtu_m"] != ""]
        if not mine:
            continue
        h = np.array([r["hybrid_mtu_m"] for r in mine])
        y = np.array([r["myoleg_mtu_m"] for r in mine])
        span = float(y.max() - y.min())
        corr = float(np.corrcoef(h, y)[0, 1]) if span >= FLAT_M and h.std() > 0 else None
        muscles[n] = {"rms_cm": float(100 * np.sqrt(np.mean((h - y) ** 2))),
                      "range_cm": 100 * span, "correlation": corr, "fibre_norm_max_diff": None}
        if mine[0]["myoleg_fibre_norm"] != "":
            muscles[n]["fibre_norm_max_diff"] = float(np.abs(
                [r["hybrid_fibre_norm"] - r["myoleg_fibre_norm"] for r in mine]).max())

    def worst(key, fn):
        vals = [r[key] for r in health if r[key] != ""]
        return fn(vals) if vals else None
    return {"muscles": muscles, "frames": len(health), "health": {
        "muscle_volume_change": worst("muscle_volume_change", max),
        "muscle_j": (worst("muscle_j_min", min), worst("muscle_j_max", max)),
        "fat_j": (worst("fat_j_min", min), worst("fat_j_max", max)),
        "inverted_cells": worst("inverted_cells", max),
        **{f"{k}_mm": worst(f"{k}_mm", max)
           for k in ("skin_in_skin", "skin_in_muscle", "skin_in_bone")}}}


def _markdown(s: dict, scene, motion) -> str:
    h = s["health"]
    lines = [f"Gait: {scene.name} driven by {pathlib.Path(str(motion)).name} "
             f"({scene.motion.convention} convention, {scene.simulation.duration:g} s, "
             f"{s['frames']} frames).", "",
             "| muscle | MTU RMS difference to MyoLeg, cm | MyoLeg's range, cm | correlation "
             "| fibre length (normalised), largest difference to MyoLeg's |",
             "|---|---|---|---|---|"]
    for n, r in s["muscles"].items():
        corr = f"{r['correlation']:.3f}" if r["correlation"] is not None else "-"
        fib = (f"{r['fibre_norm_max_diff']:.3f}" if r["fibre_norm_max_diff"] is not None
               else "-")
        lines.append(f"| {n} | {r['rms_cm']:.2f} | {r['range_cm']:.2f} | {corr} | {fib} |")
    mj, fj = h["muscle_j"], h["fat_j"]
    lines += ["", "Tissue over the whole motion: every muscle's volume within "
              f"{100 * h['muscle_volume_change']:.3f} %; muscle cells' J in "
              f"[{mj[0]:.4f}, {mj[1]:.4f}]" + (f"; fat cells' J in [{fj[0]:.4f}, {fj[1]:.4f}]"
                                              if fj[0] is not None else "")
              + f"; cells with J <= 0: {h['inverted_cells']}; the deepest skin vertex inside "
              f"another part of the skin {h['skin_in_skin_mm']:.2f} mm, inside a muscle "
              f"{h['skin_in_muscle_mm']:.2f} mm, inside a bone {h['skin_in_bone_mm']:.2f} mm "
              "(the crease report's probes).", ""]
    return "\n".join(lines)


def _plot(path, rows, health, joints) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..build.excitations import field_names
    from ..outputs import AtomicFile
    groups = {name: ours for name, (family, ours) in field_names()[0].items()
              if family == "gait10dof18musc" and len(ours) and name in
              ("hamstrings_r", "vasti_r", "gastroc_r", "tib_ant_r")}
    fig, axes = plt.subplots(1 + len(groups), 1, figsize=(7, 2.2 * (1 + len(groups))),
                             sharex=True)
    t = [r["time"] for r in health]
    for j in joints:
        axes[0].plot(t, [r[f"{j}_deg"] for r in health], label=j)
    axes[0].set_ylabel("angle, deg")
    axes[0].legend(fontsize=7)
    for ax, (group, muscles) in zip(axes[1:], groups.items()):
        act = ax.twinx()  # the activation on the right (0-1), dotted
        for m in muscles:
            mine = [r for r in rows if r["muscle"] == m]
            if not mine:
                continue
            tt = [r["time"] for r in mine]
            line, = ax.plot(tt, [100 * r["hybrid_mtu_m"] for r in mine], label=m)
            if mine[0]["myoleg_mtu_m"] != "":
                ax.plot(tt, [100 * r["myoleg_mtu_m"] for r in mine], "--",
                        color=line.get_color())
            act.plot(tt, [r["activation"] for r in mine], ":", color=line.get_color(), lw=1)
        act.set_ylim(0.0, 1.05)
        act.set_ylabel("activation", fontsize=7)
        ax.set_ylabel(f"{group}\nMTU, cm")
        ax.legend(fontsize=6)
    axes[-1].set_xlabel("time, s (dashed: MyoLeg's length; dotted: activation, right axis)")
    fig.tight_layout()
    with AtomicFile(path) as fa:
        fig.savefig(fa.tmp, dpi=100, format="png")
    plt.close(fig)
