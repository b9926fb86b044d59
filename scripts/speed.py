"""Where the speed stands: ``python scripts/benchmark.py --suite speed`` (on one core).

In one process, on whatever core it is pinned to:

* the main job, the shipped ``knee_flexion`` through ``run_scene`` with its
  results file: wall seconds per simulated second and the real-time factor;
* MyoLeg (myo-sim: 80 muscles, no soft tissue, the same MuJoCo) stepped at 1
  ms, rounds alternating with the knee's stepping so the machine's drift
  hits both alike (best of each): the ratio of the two;
* the knee's error against a reference at a quarter of its step (the
  largest difference of the knee angle over the run, sampled every 10 ms);
* every shipped scene at its defaults, stepped without a file, each beside
  1 s of MyoLeg timed just before it;
* the knee's step by part (each stage's hooks, the integrator's elastic
  step, the fibre force's implicit step, the volume and contact projection,
  MuJoCo, and the Python around them) and the cost of its results frames
  at the scene's frame interval.
"""

from __future__ import annotations

import collections
import tempfile
import time

import numpy as np


def myoleg_seconds(duration: float) -> float:
    """Wall seconds of ``duration`` simulated s of MyoLeg at dt 1 ms, every
    muscle excited at 0.5."""
    import mujoco
    from hybrid.anatomy.myoleg import myoleg_model
    m, d = myoleg_model()
    m.opt.timestep = 1e-3
    d.ctrl[:] = 0.5
    n = int(round(duration / m.opt.timestep))
    t = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    return time.perf_counter() - t


def stepping_seconds(scene, duration: float) -> float:
    """Wall seconds of ``duration`` simulated s of ``scene`` stepped (no file)."""
    from hybrid.solvers import make_simulator
    sim = make_simulator(scene)
    n = int(round(duration / sim.dt))
    t = time.perf_counter()
    for _ in range(n):
        sim.step()
    return time.perf_counter() - t


def angle_trace(scene, every: float = 0.01) -> np.ndarray:
    """``(n, njoint)`` the joints' angles (deg) every ``every`` s of the run."""
    from hybrid.solvers import make_simulator
    sim = make_simulator(scene)
    per = int(round(every / sim.dt))
    out = [np.degrees(sim.angles)]
    for i in range(int(round(scene.simulation.duration / sim.dt))):
        sim.step()
        if (i + 1) % per == 0:
            out.append(np.degrees(sim.angles))
    return np.array(out)


def breakdown(scene, steps: int = 400) -> dict:
    """ms per step of each part of the knee's step (see the module docstring)."""
    from hybrid.solvers import make_simulator
    sim = make_simulator(scene)
    for _ in range(50):
        sim.step()
    spent = collections.defaultdict(float)

    def timed(name, fn):
        def run(*a, **k):
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[name] += time.perf_counter() - t
        return run

    for stage in sim.stages:
        for hook in ("begin", "before", "after", "end"):
            setattr(stage, hook, timed(f"stage {type(stage).__name__}", getattr(stage, hook)))
    integ = sim.integrator
    sim._fibre_implicit = timed("fibre implicit step", sim._fibre_implicit)
    if integ.volume is not None:
        integ.volume.project = timed("volume and contacts", integ.volume.project)
    integ.step = timed("integrator (all)", integ.step)
    sim._advance_bones = timed("MuJoCo and the loads on the bones", sim._advance_bones)
    t = time.perf_counter()
    for _ in range(steps):
        sim.step()
    total = time.perf_counter() - t
    ms = {k: 1e3 * v / steps for k, v in spent.items()}
    inner = ms.pop("integrator (all)")
    nested = ms.get("fibre implicit step", 0.0) + ms.get("volume and contacts", 0.0)
    ms["elastic step (forces, update, damping, check)"] = inner - nested
    ms["Python around (poses, points, loads)"] = 1e3 * total / steps - sum(ms.values())
    # results frames at the scene's interval
    every = scene.output.frame_every
    t = time.perf_counter()
    for _ in range(20):
        sim.frame()
    frame_ms = 1e3 * (time.perf_counter() - t) / 20
    return {"step_ms": 1e3 * total / steps, "parts_ms": ms, "frame_ms": frame_ms,
            "frame_share": frame_ms / (frame_ms + every * 1e3 * total / steps)}


def bench_speed(rounds: int = 3, duration: float = 1.0) -> dict:
    from hybrid.elastic import DivergenceError
    from hybrid.run import run_scene
    from hybrid.scene import list_scenes, load_scene
    knee = load_scene("knee_flexion")
    out = {"duration": duration}
    stepping_seconds(knee.with_overrides(duration=0.01), 0.01)  # compiled, caches warm
    myoleg_seconds(0.01)
    walls = {"myoleg": [], "knee": []}
    for _ in range(rounds):
        walls["myoleg"].append(myoleg_seconds(duration))
        walls["knee"].append(stepping_seconds(knee, duration))
    for k, v in walls.items():
        out[k] = {"wall_per_sim_s": min(v) / duration, "runs": v}
    with tempfile.TemporaryDirectory() as d:
        s = run_scene(knee, out=f"{d}/knee_flexion.h5", progress=False)
    out["main_job"] = {"wall_per_sim_s": s["wall_time_s"] / s["simulated_s"],
                       "real_time_factor": s["real_time_factor"], "frames": s["frames"],
                       "simulated_s": s["simulated_s"]}
    reference = knee.with_overrides(dt=knee.simulation.dt / 4)
    a, b = angle_trace(knee), angle_trace(reference)
    out["error"] = {"reference_dt": reference.simulation.dt,
                    "max_deg": float(np.abs(a - b).max())}
    scenes = {}
    for name in list_scenes():
        if name == "paper_parameters":
            continue  # diverges by design (the paper's Table 2 taken literally)
        sc = load_scene(name)
        yardstick = myoleg_seconds(1.0)  # just before: the same state of the machine
        try:
            wall = stepping_seconds(sc, sc.simulation.duration)
        except DivergenceError as e:  # a scene that stops: say so, go on
            scenes[name] = {"error": str(e)[:100]}
            continue
        per = wall / sc.simulation.duration
        scenes[name] = {"dt": sc.simulation.dt, "wall_per_sim_s": per,
                        "real_time_factor": 1.0 / per, "over_myoleg": per / yardstick}
    out["scenes"] = scenes
    out["breakdown"] = breakdown(knee)
    return out


def speed_text(s: dict) -> str:
    my, kn, mj = s["myoleg"], s["knee"], s["main_job"]
    lines = [
        f"knee_flexion stepping: {kn['wall_per_sim_s']:.3f} s wall per simulated s "
        f"(real-time factor {1 / kn['wall_per_sim_s']:.2f}); MyoLeg {my['wall_per_sim_s']:.3f} "
        f"({1 / my['wall_per_sim_s']:.1f}x real time); ratio to MyoLeg "
        f"{kn['wall_per_sim_s'] / my['wall_per_sim_s']:.1f} (best of {len(kn['runs'])} "
        f"alternating rounds of {s['duration']:g} s)",
        f"main job (run_scene with its results file, {mj['simulated_s']:g} s, {mj['frames']} "
        f"frames): {mj['wall_per_sim_s']:.3f} s wall per simulated s (real-time factor "
        f"{mj['real_time_factor']:.2f})",
        f"knee angle against the reference at dt {s['error']['reference_dt']:g} s: "
        f"{s['error']['max_deg']:.3f} deg at most",
        "every shipped scene at its defaults (stepping, no file):"]
    for name, r in s["scenes"].items():
        lines.append(f"  {name:26s} " + (r["error"] if "error" in r else
                     f"dt {r['dt']:g} s: {r['wall_per_sim_s']:.3f} s wall per simulated s "
                     f"(real-time factor {r['real_time_factor']:.2f}; {r['over_myoleg']:.1f}x "
                     f"MyoLeg's, timed just before)"))
    b = s["breakdown"]
    lines.append(f"the knee's step, {b['step_ms']:.3f} ms (parts, ms):")
    for k, v in sorted(b["parts_ms"].items(), key=lambda kv: -kv[1]):
        lines.append(f"  {k:48s} {v:.3f}")
    lines.append(f"a results frame {b['frame_ms']:.2f} ms: {b['frame_share']:.0%} of a run at "
                 f"the scene's frame interval")
    return "\n".join(lines)


def bench_batch(runs: int = 4, duration: float = 0.3, rounds: int = 2) -> dict:
    """Throughput of :func:`hybrid.batch.run_many`: ``runs`` short knee runs
    (``duration`` s each, no files) on 1 worker and on every core, rounds
    alternating (best of each), this process warm first (as ``run_many``
    makes it before it forks more than one worker)."""
    import os

    from hybrid.batch import warm, run_many
    from hybrid.scene import load_scene
    scenes = [load_scene("knee_flexion").with_overrides(duration=duration)] * runs
    warm(scenes[0])
    cores = os.cpu_count() or 1
    out = {"runs": runs, "duration": duration, "cores": cores}
    walls = {1: [], cores: []}
    for _ in range(rounds):
        for workers in walls:
            t = time.perf_counter()
            run_many(scenes, workers=workers, progress=False)
            walls[workers].append(time.perf_counter() - t)
    out["1_workers_s"], out[f"{cores}_workers_s"] = min(walls[1]), min(walls[cores])
    out["speedup"] = out["1_workers_s"] / out[f"{cores}_workers_s"]
    return out


def batch_text(b: dict) -> str:
    return (f"run_many, {b['runs']} knee runs of {b['duration']:g} s: 1 worker "
            f"{b['1_workers_s']:.1f} s, {b['cores']} workers {b[str(b['cores']) + '_workers_s']:.1f}"
            f" s: {b['speedup']:.2f}x")
