"""Joint stiffness against co-contraction.

The ``co_contraction`` scene holds the knee with flexors and extensors
excited together (their excitations in the scene's ratio, which balances
them at its initial angle) and pushes it with a small torque pulse
(``[joints.knee] torque``). For each level ``a`` (a factor on every
excitation of the scene, clipped at 1; the table gives the largest
excitation it makes) the scene runs and the knee's
stiffness is the pulse's torque over the deflection it causes: the mean
angle over the pulse's last ``window`` s against the mean over the
``window`` s before it (N m/rad; a quasi-static stiffness: the muscles'
force-length and moment-arm changes, the tissue's elasticity, and what of
the force-velocity damping has not died out). The holding angle before the
pulse is reported too (the drift from the initial angle says how well the
pair balances).

Outputs in the directory you name: ``stiffness.csv`` (columns ``level,
excitation, angle_before_deg, angle_during_deg, deflection_deg, torque_nm,
stiffness_nm_per_rad``) and ``stiffness.md`` (the same as a table).
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import dataclasses
import pathlib

import numpy as np

from ..progress import log
from .cluster import each_run

LEVELS = (0.2, 0.5, 1.0, 1.5, 2.0)
WINDOW_S = 0.05


def scaled_scene(scene: str, level: float):
    """The scene with every excitation scaled by ``level`` (clipped at 1)."""
    from ..scene import load_scene
    sc = load_scene(scene)
    if not sc.excitations:
        raise ValueError(f"scene {scene!r} has no [excitations] to scale")
    curves = tuple((m, tuple((t, min(1.0, level * u)) for t, u in c)) for m, c in sc.excitations)
    return dataclasses.replace(sc, excitations=curves)


def pulse_of(scene) -> tuple[str, float, float, float]:
    """``(joint, t_on s, t_off s, torque N m)``: the scene's one torque pulse:
    from the first to the last point of its torque curve that is not 0, its
    largest value."""
    pulses = [(n, j.torque) for n, j in scene.moving_joints() if j.torque]
    if len(pulses) != 1:
        raise ValueError(f"scene {scene.name!r} needs exactly one joint with a [joints.<name>] "
                         f"torque pulse, has {len(pulses)}")
    name, curve = pulses[0]
    on = [t for t, tau in curve if tau != 0.0]
    if not on:
        raise ValueError(f"scene {scene.name!r}: the {name} torque curve is 0 throughout")
    peak = max((tau for _, tau in curve), key=abs)
    return name, min(on), max(on), float(peak)


def measure_level(scene: str, level: float, window: float = WINDOW_S) -> dict:
    """One level's row (module docstring)."""
    from ..solvers import make_simulator
    sc = scaled_scene(scene, level)
    joint, t_on, t_off, torque = pulse_of(sc)
    if t_on < window or t_off - t_on < window:
        raise ValueError(f"scene {scene!r}: the pulse must start after {window:g} s and last "
                         f"longer than {window:g} s")
    sim = make_simulator(sc.with_overrides(duration=t_off, source=f"stiffness {scene}"))
    j = sim.joint_names.index(joint)
    before, during = [], []
    for _ in range(int(round(t_off / sim.dt))):
        sim.step()
        if t_on - window < sim.time <= t_on:
            before.append(sim.angles[j])
        elif t_off - window < sim.time <= t_off + 1e-12:
            during.append(sim.angles[j])
    a0, a1 = float(np.mean(before)), float(np.mean(during))
    excitation = max(u for _, c in sc.excitations for _, u in c)
    return {"level": float(level), "excitation": float(excitation),
            "angle_before_deg": float(np.degrees(a0)),
            "angle_during_deg": float(np.degrees(a1)),
            "deflection_deg": float(np.degrees(a1 - a0)), "torque_nm": torque,
            "stiffness_nm_per_rad": torque / (a1 - a0) if a1 != a0 else float("inf")}


def run_stiffness(scene: str = "co_contraction", out_dir="out/stiffness", levels=LEVELS,
                  executor: cf.Executor | None = None, progress: bool = True) -> list[dict]:
    """Every level (through ``executor``, a process pool by default); the CSV
    and table; returns the rows, by level."""
    out = pathlib.Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; give a directory")
    levels = [float(a) for a in levels]
    if any(not 0.0 < a <= 10.0 for a in levels):
        raise ValueError("levels (factors on the scene's excitations) must lie in (0, 10]")
    pulse_of(scaled_scene(scene, 1.0))  # refuse a scene without its pulse before any run
    rows = []
    for a, r in each_run(measure_level, scene, levels, "stiffness", "level", executor, progress):
        log.info("stiffness %s at %g: %.1f N m/rad", scene, a, r["stiffness_nm_per_rad"])
        rows.append(r)
    rows.sort(key=lambda r: r["level"])
    out.mkdir(parents=True, exist_ok=True)
    from ..outputs import AtomicFile
    keys = ["level", "excitation", "angle_before_deg", "angle_during_deg", "deflection_deg", "torque_nm",
            "stiffness_nm_per_rad"]
    with AtomicFile(out / "stiffness.csv") as f:
        with open(f.tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, keys)
            w.writeheader()
            w.writerows(rows)
    lines = [f"# Knee stiffness against co-contraction ({scene})", "",
             "| level | largest excitation | angle before (deg) | deflection (deg) | "
             "torque (N m) | stiffness (N m/rad) |", "|---|---|---|---|---|---|"]
    lines += [f"| {r['level']:.2f} | {r['excitation']:.2f} | {r['angle_before_deg']:.1f} | "
              f"{r['deflection_deg']:.2f} | "
              f"{r['torque_nm']:.1f} | {r['stiffness_nm_per_rad']:.0f} |" for r in rows]
    with AtomicFile(out / "stiffness.md") as f:
        pathlib.Path(f.tmp).write_text("\n".join(lines) + "\n")
    return rows
