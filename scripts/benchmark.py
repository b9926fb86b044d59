"""Speed, memory and file sizes (a benchmark, not a test).

Suites:

* ``summary``: the main job's speed as a ratio to MyoLeg (myo-sim, the
  peer model without soft tissue) stepped in the same process, rounds
  alternating so that the machine's drift hits both alike; the main job
  through ``run_scene`` with its results file; its export sizes (glTF,
  USD, OpenSim) for the whole 1.5-s run; build and peak memory.
  ``--markdown docs/benchmarks.md`` writes these as one table with the
  machine and the date;
* ``elastic``: the synthetic limb lattice (:mod:`hybrid.elastic.lattice`) at
  the paper's scale (832 cells, ~7,500 slots) and at 4x and 16x: per-step
  times of each integrator, the force evaluation alone, one implicit
  (projective-dynamics) iteration, and the peak resident memory so far;
* ``speed`` (:mod:`speed`, beside this script): where the speed stands, in
  one run: the main job with its results file, MyoLeg alternating with it,
  the knee's error against a reference at a quarter of its step, every
  shipped scene, the step by part and the results frames' share;
* ``batch`` (every core, not one): :func:`hybrid.batch.run_many`'s
  throughput, one worker against one a core;
* ``build``, ``knee`` (settings, largest stable steps, the contacts' parts),
  ``joints``, ``render``.

Usage::

    taskset -c 0 python scripts/benchmark.py --suite summary --markdown docs/benchmarks.md
    taskset -c 0 python scripts/benchmark.py --suite speed
    python scripts/benchmark.py --json     # every suite as JSON
    python scripts/benchmark.py --suite elastic --scales 1 4

Run it on one core (``taskset -c 0``): the figures are per core; numpy/scipy
here do not multi-thread these small operations anyway.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time

import numpy as np

from hybrid.elastic import (
    ForceEvaluator, make_control, make_integrator, make_state, polar_rotation_svd,
)
from hybrid.elastic.kernels import available as numba_available
from hybrid.elastic.lattice import limb_lattice
import speed  # beside this script: the speed suite and the timers both suites use

BACKENDS = ("numpy", "numba") if numba_available() else ("numpy",)
#: knee_flexion at 2 ms (0.36 deg off the converged reference): the [materials]
#: that keep its volumes within their bounds at that step (every muscle 1 %,
#: muscle cells 3 %, fat cells 5 %) (9 muscle and 6
#: fat sweeps, cells within 0.1 % of their volume skipped; 1.5 s: every muscle
#: within 0.11 %, muscle cell 2.3 %, fat cell 2.2 %; the scene's 5 and 3 sweeps:
#: 0.62 / 10.6 / 16 %)
FAST = dict(volume_iterations=9, fat_volume_iterations=6, volume_tolerance=1e-3)


def _best_ms(fn, repeat: int, number: int) -> float:
    """Best of ``repeat`` mean times of ``number`` calls, in ms."""
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t) / number)
    return best * 1e3


def bench_scale(scale: int, repeat: int = 5) -> dict:
    model = limb_lattice(scale)
    number = max(10, 200 // scale)
    state = make_state(model)
    ctrl = make_control(model, state)
    force_ms = {}
    for backend in BACKENDS:
        ev = ForceEvaluator(model, backend)
        force_ms[backend] = _best_ms(lambda: ev.evaluate(
            state.vert_pos, ctrl.slot_rest, state.cell_rot, 1, ctrl.rest_version), repeat, number)
    step_ms = {}
    for name, passes in (("paper", 2), ("symplectic", 2), ("symplectic_1pass", 1)):
        s = make_state(model)
        integ = make_integrator(name.split("_")[0], model, 1e-6, rotation_iterations=passes,
                                backend="numpy")
        step_ms[name] = _best_ms(lambda: integ.step(s, ctrl), repeat, number)
    if "numba" in BACKENDS:
        s = make_state(model)
        integ = make_integrator("symplectic", model, 1e-6, backend="numba")
        step_ms["symplectic_numba"] = _best_ms(lambda: integ.step(s, ctrl), repeat, number)
    # one implicit iteration = (time with 6 iterations - time with 1) / 5
    times = {}
    for iters in (1, 6):
        s = make_state(model)
        integ = make_integrator("implicit", model, 1e-3, max_iterations=iters, tol=0.0,
                                backend="numpy")
        times[iters] = _best_ms(lambda: integ.step(s, ctrl), repeat, max(3, number // 4))
    step_ms["implicit_iteration"] = (times[6] - times[1]) / 5
    step_ms["implicit_step_1_iteration"] = times[1]
    return {
        "scale": scale,
        "ncell": model.ncell,
        "nslot": model.nslot,
        "nvert": model.nvert,
        "force_ms": force_ms,
        "step_ms": step_ms,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def rotation_error(steps: int = 300) -> float:
    """Max |Q - Q_svd| after a sagging run with one Newton pass per step."""
    model = limb_lattice(1)
    s = make_state(model)
    ctrl = make_control(model, s)
    integ = make_integrator("symplectic", model, 1e-4, rotation_iterations=1)
    for _ in range(steps):
        integ.step(s, ctrl)
    xs = s.vert_pos[model.slot_vert]
    cen = np.add.reduceat(xs, model.cell_adr) / model.cell_nvert[:, None]
    cov = np.add.reduceat((xs - cen[model.slot_cell])[:, :, None] * ctrl.slot_rest[:, None, :],
                          model.cell_adr)
    return float(np.abs(s.rotations() - polar_rotation_svd(cov)).max())


def bench_build(generate: bool = True) -> dict:
    """Seconds to build the phantom's tissue model at paper scale and from all
    slices; the MyoLeg-based phantom's build at paper scale and its generation
    from myo-sim (where myo-sim is installed)."""
    from hybrid.anatomy import BuildSettings, build_tissues, load_table, load_volume, source_paths
    out = {}
    for source, builds in (("phantom", (("paper_scale", 5), ("all_slices_5x", 1))),
                           ("myoleg", (("myoleg_paper_scale", 5),))):
        try:
            vol_path, tab_path = source_paths(source)
        except ValueError:  # myo-sim missing and the files not there
            continue
        volume, table = load_volume(vol_path), load_table(tab_path)
        for key, step in builds:
            t = time.perf_counter()
            tm = build_tissues(volume, table, BuildSettings(slice_step=step))
            out[f"{key}_s"] = time.perf_counter() - t
            out[f"{key}_cells"] = tm.ncell
    if not generate:
        return out
    try:
        from hybrid.anatomy.myoleg import make_myoleg_phantom
        t = time.perf_counter()
        make_myoleg_phantom()
        out["myoleg_generation_s"] = time.perf_counter() - t
    except ValueError:
        pass
    return out


def _largest_stable(scene_name: str, integrator: str, settings, duration: float):
    """The first of the candidate ``(dt, substeps, stiff_substeps)`` (largest step
    first) that builds and runs ``duration``, with its real-time factor."""
    from hybrid.elastic import DivergenceError
    from hybrid.scene import load_scene
    from hybrid.solvers import make_simulator
    for dt, sub, stiff in settings:
        sc = load_scene(scene_name).with_overrides(integrator=integrator, dt=dt, substeps=sub,
                                                   stiff_substeps=stiff, duration=duration)
        try:
            sim = make_simulator(sc)
            t = time.perf_counter()
            for _ in range(int(round(duration / dt))):
                sim.step()
            wall = time.perf_counter() - t
            return {"dt": dt, "substeps": sub, "stiff_substeps": stiff, "rtf": duration / wall,
                    "wall_per_sim_s": wall / duration}
        except (ValueError, DivergenceError):
            continue
    return None


def _peak_rss_of_run(duration: float, out: str) -> dict:
    """Peak resident memory (MB) of a fresh process that runs the default knee
    scene for ``duration`` s with its results file, and the run's knee angles."""
    import subprocess
    # the peak of this process's own memory: VmHWM (Linux; per address space, so
    # reset by exec). ru_maxrss is not: it keeps the forking parent's size, and
    # read in a child of the benchmark it reported ~100 MB that were the parent's
    code = ("import json, resource; from hybrid.run import run_scene; "
            "from hybrid.scene import load_scene; "
            f"s = run_scene(load_scene('knee_flexion').with_overrides(duration={duration!r}), "
            f"out={out!r}, progress=False); "
            "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')]; "
            "mb = int(hwm[0].split()[1]) / 1024 if hwm else "
            "resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024; "
            "print(json.dumps({'peak_rss_mb': mb, 'peak_knee_deg': s['peak_deg']['knee'], "
            "'final_knee_deg': s['final_deg']['knee']}))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _knee_runs(sc, repeat: int, out_dir: str) -> list[float]:
    """Wall seconds per simulated second of ``repeat`` runs of ``sc`` (results file on)."""
    from hybrid.run import run_scene
    walls = []
    for i in range(repeat):
        s = run_scene(sc, out=f"{out_dir}/r{i}.h5", progress=False)
        walls.append(s["wall_time_s"] / s["simulated_s"])
    return walls


def bench_knee(duration: float = 1.0, repeat: int = 5) -> dict:
    """knee_flexion: wall time per simulated second (the default scene, with its
    results file, best and median of ``repeat`` runs; and with other settings),
    memory over a run, and every integrator's real-time factor at its largest
    stable dt."""
    import tempfile
    from hybrid.run import run_scene
    from hybrid.scene import load_scene
    out = {}
    import dataclasses
    sc = load_scene("knee_flexion").with_overrides(duration=duration)
    two = dataclasses.replace(sc, materials=dataclasses.replace(
        sc.materials, volume_iterations=2, fat_volume_iterations=2))  # every cell twice
    paper = load_scene("knee_flexion_paper_model").with_overrides(duration=duration)
    # what the fat's volume and the tissue contact cost: the muscles'
    # volume alone, and the default plus the contact
    muscle_only = dataclasses.replace(sc, materials=dataclasses.replace(
        sc.materials, volume_constraint="muscle"))
    contact = dataclasses.replace(sc, materials=dataclasses.replace(
        sc.materials, tissue_contact=True, contact_bones=False))  # the skin on the skin
    bones = dataclasses.replace(contact, materials=dataclasses.replace(contact.materials,
                                                                       contact_bones=True))
    # the step that keeps the angle within 0.5 deg (0.36 deg off at 2 ms), with
    # the volume sweeps that step needs (docs/reports.md, "Which setting for what")
    fast = dataclasses.replace(sc.with_overrides(dt=0.002),
                               materials=dataclasses.replace(sc.materials, **FAST))
    variants = {"default": sc, "numpy_backend": sc.with_overrides(backend="numpy"),
                "volume_iterations_2": two, "paper_model_multirate": paper,
                "fat_volume_off": muscle_only, "tissue_contact": contact,
                "tissue_contact_bones": bones, "dt_2ms": fast}
    with tempfile.TemporaryDirectory() as d:
        run_scene(sc.with_overrides(duration=0.01), out=f"{d}/warm.h5", progress=False)
        run_scene(paper.with_overrides(duration=0.01), out=f"{d}/warm.h5", progress=False)
        run_scene(contact.with_overrides(duration=0.01), out=f"{d}/warm.h5", progress=False)
        run_scene(bones.with_overrides(duration=0.01), out=f"{d}/warm.h5", progress=False)
        for key, scv in variants.items():
            # best of `repeat` for those compared with each other (the machine's
            # run-to-run drift is ~15 %); the numpy backend once (12 s a run)
            walls = _knee_runs(scv, 1 if key == "numpy_backend" else repeat, d)
            out[key] = {"wall_per_sim_s_best": min(walls),
                        "wall_per_sim_s_median": float(np.median(walls)), "runs": walls}
        # memory: the main job alone in a fresh process, a short and a long run
        short, long = (_peak_rss_of_run(t, f"{d}/m.h5") for t in (duration / 2, duration * 3))
    sim = sc.simulation
    out["default"].update(dt=sim.dt, substeps=sim.substeps, stiff_substeps=sim.stiff_substeps,
                          duration=duration, long_duration=duration * 3,
                          peak_rss_short_mb=short["peak_rss_mb"],
                          peak_rss_long_mb=long["peak_rss_mb"],
                          peak_knee_deg=long["peak_knee_deg"],
                          final_knee_deg=long["final_knee_deg"])
    # the whole scene (1.5 s: flexion to 125 deg and the hold), not a short window:
    # some settings that hold the first 0.3 s diverge at large flexion
    full = load_scene("knee_flexion").simulation.duration
    out["largest_stable"] = {
        "symplectic": _largest_stable("knee_flexion", "symplectic",
                                      [(2e-3, 1, 1), (1.5e-3, 1, 1), (1.25e-3, 1, 1),
                                       (1e-3, 1, 1), (1e-3, 2, 1)], full),
        "implicit": _largest_stable("knee_flexion", "implicit",
                                    [(4e-3, 1, 1), (2e-3, 1, 1), (1e-3, 1, 1), (1e-3, 2, 1)],
                                    full),
        "paper": _largest_stable("knee_flexion", "paper", [(1e-3, 1, 1), (1e-3, 4, 1)], full),
        "paper-model multirate": _largest_stable(
            "knee_flexion_paper_model", "symplectic",
            [(4e-3, 1, 24), (2e-3, 1, 24), (2e-3, 1, 12), (1e-3, 1, 6)], full),
    }
    out["largest_stable_duration_s"] = full
    out["contact_parts"] = _contact_parts(bones)
    out["contact_shares"] = _interleaved_shares(
        muscle_only.with_overrides(duration=full), {"tissue_contact": contact.with_overrides(
            duration=full), "tissue_contact_bones": bones.with_overrides(duration=full)})
    return out


def _contact_parts(scene, steps: int = 600) -> dict:
    """Wall ms per step of each part of the tissue contacts in ``scene`` (no
    results file): each contact's ``begin`` (its pair lists), the bones'
    posing, the whole volume projection (``projection``: the contacts'
    ``begin``s, the volume sweeps and, one call a stage, the contacts' sweeps
    after each) and the whole step, the best of 3 runs of ``steps`` steps
    (after 3 to warm up)."""
    import time
    from hybrid.solvers import make_simulator
    best = {}
    for _ in range(3):
        sim = make_simulator(scene)
        spent = {}
        timed_parts = [(sim.integrator.volume, "project", "projection")]
        for contact, label in ((sim.tissue_contact, "skin"), (sim.bone_contact, "bones")):
            if contact is not None:
                timed_parts += [(contact, name, f"{label} {name}") for name in
                                ("begin",) + (("place_ahead",) if label == "bones" else ())]
        for obj, name, key in timed_parts:
            spent[key] = 0.0

            def timed(*a, _f=getattr(obj, name), _k=key):
                t = time.perf_counter()
                r = _f(*a)
                spent[_k] += time.perf_counter() - t
                return r
            setattr(obj, name, timed)
        for _ in range(3):
            sim.step()
        spent.update(dict.fromkeys(spent, 0.0))
        t0 = time.perf_counter()
        for _ in range(steps):
            sim.step()
        spent["step"] = time.perf_counter() - t0
        for k, v in spent.items():
            best[k] = min(best.get(k, np.inf), 1e3 * v / steps)
    return best


def _interleaved_shares(base, others: dict, rounds: int = 40, steps: int = 25) -> dict:
    """What each of ``others`` (name -> scene) adds to a step of ``base``, as
    a share of its own step (``1 - t_base / t``), measured robustly against
    the machine's drift: the simulators stepped in turn, ``steps`` steps each
    per round (no results file), so every round compares them over the same
    stretch of the motion; the median over ``rounds`` rounds and its
    quartiles (whole runs' bests differ by +-15-20 % between runs here)."""
    import time
    from hybrid.solvers import make_simulator
    sims = {"base": make_simulator(base)} | {k: make_simulator(v) for k, v in others.items()}
    for sim in sims.values():
        for _ in range(5):
            sim.step()
    t = {k: [] for k in sims}
    for _ in range(rounds):
        for k, sim in sims.items():
            t0 = time.perf_counter()
            for _ in range(steps):
                sim.step()
            t[k].append(time.perf_counter() - t0)
    base_t = np.array(t["base"])
    out = {}
    for k in others:
        share = 1.0 - base_t / np.array(t[k])
        out[k] = {"median": float(np.median(share)), "q1": float(np.percentile(share, 25)),
                  "q3": float(np.percentile(share, 75))}
    return out


def bench_joints(duration: float = 0.5, repeat: int = 2) -> dict:
    """The shipped scenes by moving joints: wall ms per step (no results file,
    best of ``repeat``), and what MuJoCo's step of their skeleton costs alone
    (``mj_step`` of the compiled chain, no tissue)."""
    import mujoco
    from hybrid.coupling import HybridSimulator
    from hybrid.scene import load_scene
    import dataclasses
    from hybrid.scene import JointSettings
    knee = load_scene("knee_flexion")
    # the knee scene with hip and ankle free too: the same muscles, three joints
    three = dataclasses.replace(knee, joints=(
        ("hip", JointSettings(damping=2.0)), ("knee", JointSettings(damping=1.0)),
        ("ankle", JointSettings(damping=0.5))))
    scenes = {name: load_scene(name) for name in (
        "knee_flexion", "knee_extension", "co_contraction", "plantarflexion", "leg_swing")}
    scenes["knee_flexion_3_joints"] = three
    out = {}
    for name, sc in scenes.items():
        sc = sc.with_overrides(duration=duration)
        best = np.inf
        for _ in range(repeat):
            sim = HybridSimulator.from_scene(sc)
            n = int(round(duration / sim.dt))
            t0 = time.perf_counter()
            for _ in range(n):
                sim.step()
            best = min(best, (time.perf_counter() - t0) / n)
        m, d = sim.model, mujoco.MjData(sim.model)
        t0 = time.perf_counter()
        for _ in range(2000):
            mujoco.mj_step(m, d)
        out[name] = {"joints": sim.joint_names, "step_ms": 1e3 * best,
                     "mujoco_step_ms": 1e3 * (time.perf_counter() - t0) / 2000}
    return out


def bench_render(nframes: int = 60) -> dict:
    """640x480 frames of the leg with every mesh updated, drawn as the smooth
    render surfaces and as the cells: frames per second with and without
    shadows, with 4x multisampling (stills) and without (videos' default,
    ``_video``), and the share spent updating meshes; the render surfaces'
    triangles and what carrying them costs a frame (deforming them and their
    normals, compiled; best of 20)."""
    import tempfile
    from hybrid.render.binding import normals
    from hybrid.render.stage import Stage
    from hybrid.render.topology import from_results
    from hybrid.results import open_file
    from hybrid.run import run_scene
    from hybrid.scene import load_scene
    out = {}
    with tempfile.TemporaryDirectory() as d:
        path = f"{d}/r.h5"
        run_scene(load_scene("knee_flexion").with_overrides(duration=0.3), out=path,
                  progress=False)
        with open_file(path) as f:
            topo = from_results(f)
            frames = [(f["tissue/vert_pos"][k].astype(float), f["bodies/pos"][k],
                       f["bodies/rot"][k]) for k in range(f["time"].shape[0])]
        cases = [(surface, shadows, cm, True) for surface in ("smooth", "cells")
                 for shadows in (False, True) for cm in ("none", "area")]
        cases += [(surface, False, cm, False) for surface in ("smooth", "cells")
                  for cm in ("none", "area")]
        for surface, shadows, cm, antialias in cases:
            st = Stage(topo, 640, 480, cm, shadows=shadows, surface=surface,
                       antialias=antialias)
            st.update(*frames[0])
            st.render()  # warm up
            st.mesh_seconds = 0.0
            t = time.perf_counter()
            for k in range(nframes):
                st.update(*frames[k % len(frames)])
                st.render()
            wall = time.perf_counter() - t
            key = f"{surface}_{'shadows' if shadows else 'no_shadows'}_{cm}"
            out[key + ("" if antialias else "_video")] = {
                "fps": nframes / wall, "mesh_share": st.mesh_seconds / wall}
            st.close()
    out["triangles"] = int(sum(len(topo.muscle_surface(n)[0]) for n in topo.muscle_names)
                           + 2 * len(topo.fat_cells))
    surf = topo.surfaces
    out["smooth_triangles"] = {"skin": len(surf["skin"].faces),
                               "muscles": sum(len(v.faces) for k, v in surf.items() if k != "skin"),
                               "vertices": sum(len(v.vertices) for v in surf.values())}
    bufs = {n: np.empty_like(s.vertices) for n, s in surf.items()}
    best = np.inf
    for _ in range(20):
        x, body_pos, body_rot = frames[_ % len(frames)]
        t = time.perf_counter()
        folds = topo.fold_frames(body_pos, body_rot)
        for n, s in surf.items():  # carried, held by the fold planes, and their normals
            normals(topo.carried(n, x, folds, bufs[n]), s.faces)
        best = min(best, time.perf_counter() - t)
    out["carry_ms"] = 1e3 * best
    return out


def bench_summary(rounds: int = 3, duration: float = 1.0) -> dict:
    """The main job against MyoLeg in the same process (alternating rounds,
    best of each), the main job with its results file, its export sizes,
    build time and peak memory."""
    import dataclasses
    import os
    import tempfile
    from hybrid.export import export_opensim
    from hybrid.render import export_animation
    from hybrid.run import run_scene
    from hybrid.scene import load_scene
    knee = load_scene("knee_flexion")
    fast = dataclasses.replace(knee.with_overrides(dt=0.002),
                               materials=dataclasses.replace(knee.materials, **FAST))
    out = {"duration": duration}
    speed.stepping_seconds(knee.with_overrides(duration=0.01), 0.01)  # numba compiled, caches warm
    speed.myoleg_seconds(0.01)
    walls = {"myoleg": [], "knee_1ms": [], "knee_2ms": []}
    for _ in range(rounds):
        walls["myoleg"].append(speed.myoleg_seconds(duration))
        walls["knee_1ms"].append(speed.stepping_seconds(knee, duration))
        walls["knee_2ms"].append(speed.stepping_seconds(fast, duration))
    for k, v in walls.items():
        out[k] = {"wall_per_sim_s": min(v) / duration, "runs": v}
    full = knee.simulation.duration
    with tempfile.TemporaryDirectory() as d:
        s = run_scene(knee, out=f"{d}/knee_flexion.h5", progress=False)
        out["main_job"] = {"simulated_s": s["simulated_s"], "wall_s": s["wall_time_s"],
                           "frames": s["frames"], "results_mb": os.path.getsize(
                               f"{d}/knee_flexion.h5") / 2**20}
        sizes = {}
        for suffix in (".glb", ".usdc", ".usdz"):
            t = time.perf_counter()
            try:
                path = export_animation(f"{d}/knee_flexion.h5", f"{d}/knee_flexion{suffix}")
            except ValueError:  # usd-core missing
                continue
            sizes[suffix] = {"mb": path.stat().st_size / 2**20,
                             "write_s": time.perf_counter() - t}
            if suffix == ".glb":
                from hybrid.formats.gltf import morph_position_bytes, read_glb_json
                sizes[suffix]["over_vertex_data"] = (path.stat().st_size
                                                     / morph_position_bytes(read_glb_json(path)))
        paths = export_opensim(f"{d}/knee_flexion.h5", f"{d}/opensim")
        sizes["opensim"] = {"mb": sum(p.stat().st_size for p in paths) / 2**20,
                            "files": len(paths)}
        out["exports"] = sizes
        out["peak_rss_mb"] = _peak_rss_of_run(full, f"{d}/m.h5")["peak_rss_mb"]
    out["full_duration"] = full
    out["build"] = bench_build(generate=False)
    return out


def _machine() -> str:
    import platform
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo")
                   if line.startswith("model name"))
    except (OSError, StopIteration):
        cpu = platform.processor() or "unknown CPU"
    import mujoco
    import numba
    return (f"{cpu}, {os.cpu_count()} cores ({len(os.sched_getaffinity(0))} used), "
            f"Python {platform.python_version()}, MuJoCo {mujoco.__version__}, "
            f"numpy {np.__version__}, numba {numba.__version__}")


def summary_markdown(s: dict) -> str:
    """``docs/benchmarks.md``: today's figures, one table, with machine and date."""
    import datetime
    my = s["myoleg"]["wall_per_sim_s"]
    rows = [("MyoLeg (myo-sim, 80 muscles, no soft tissue), dt 1 ms, stepping",
             f"{my:.3f} s", f"{1 / my:.1f}x", "1 (yardstick)")]
    for key, label in (("knee_1ms", "`knee_flexion` as shipped (dt 1 ms), stepping"),
                       ("knee_2ms", "`knee_flexion` at dt 2 ms with 9 + 6 volume sweeps, "
                                    "stepping")):
        w = s[key]["wall_per_sim_s"]
        rows.append((label, f"{w:.3f} s", f"{1 / w:.2f}x", f"{w / my:.1f}"))
    mj = s["main_job"]
    w = mj["wall_s"] / mj["simulated_s"]
    rows.append((f"the main job (`hybrid simulate knee_flexion`, {mj['simulated_s']:g} s, "
                 f"build and results file included)", f"{w:.3f} s", f"{1 / w:.2f}x",
                 f"{w / my:.1f}"))
    lines = ["# Benchmarks", "",
             f"Measured {datetime.date.today().isoformat()} on {_machine()}, by "
             "`taskset -c 0 python scripts/benchmark.py --suite summary --markdown "
             "docs/benchmarks.md`, which wrote this file. This machine's speed drifts by "
             "20-100 % from run to run, so each speed is the best of "
             f"{len(s['myoleg']['runs'])} rounds that alternate with MyoLeg in the same "
             "process, and the ratio to MyoLeg is the figure to compare.", "",
             "| what | wall time per simulated second | real-time factor | wall time / MyoLeg's |",
             "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    ex = s["exports"]
    lines += ["", f"Files of the whole {s['full_duration']:g}-s `knee_flexion` run "
              f"({mj['frames']} frames):", "", "| file | size | written in |", "|---|---|---|",
              f"| results (`--out run.h5`) | {mj['results_mb']:.1f} MB | (with the run) |"]
    glb = ex.get(".glb", {}).get("over_vertex_data")
    for suffix, label in ((".glb", "glTF (`hybrid render run.h5 --out run.glb`"
                                   + (f"; {glb:.2f}x its vertex positions)" if glb else ")")),
                          (".usdc", "USD (`--out run.usdc`)"), (".usdz", "USD zipped "
                                                                         "(`--out run.usdz`)")):
        if suffix in ex:
            lines.append(f"| {label} | {ex[suffix]['mb']:.1f} MB | {ex[suffix]['write_s']:.1f} s |")
    lines.append(f"| OpenSim (`hybrid export run.h5 --opensim DIR`, {ex['opensim']['files']} "
                 f"files) | {ex['opensim']['mb']:.2f} MB | |")
    b = s["build"]
    lines += ["", f"Peak memory of the main job in a fresh process: {s['peak_rss_mb']:.0f} MB. "
              f"Tissue build at paper scale: the MyoLeg-based phantom "
              f"({b.get('myoleg_paper_scale_cells', 0)} cells) "
              f"{b.get('myoleg_paper_scale_s', float('nan')):.2f} s, the drawn phantom "
              f"({b['paper_scale_cells']} cells) {b['paper_scale_s']:.2f} s.", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scales", type=int, nargs="+", default=[1, 4, 16])
    p.add_argument("--suite", choices=("all", "summary", "speed", "batch", "elastic", "build",
                                       "knee", "joints", "render"), default="all")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--markdown", metavar="PATH",
                   help="write the summary suite's table (docs/benchmarks.md)")
    args = p.parse_args(argv)
    if args.suite in ("speed", "batch"):
        result = speed.bench_speed() if args.suite == "speed" else speed.bench_batch()
        text = (speed.speed_text if args.suite == "speed" else speed.batch_text)(result)
        print(json.dumps(result, indent=1) if args.json else text)
        return 0
    if args.suite == "summary" or args.markdown:
        summary = bench_summary()
        text = summary_markdown(summary)
        if args.markdown:
            with open(args.markdown, "w", encoding="utf-8") as f:
                f.write(text)
        print(json.dumps(summary, indent=1) if args.json else text)
        if args.suite == "summary":
            return 0
    do_elastic = args.suite in ("all", "elastic")
    rows = [bench_scale(s) for s in args.scales] if do_elastic else []
    rot_err = rotation_error() if do_elastic else None
    build = bench_build() if args.suite in ("all", "build") else None
    knee = bench_knee() if args.suite in ("all", "knee") else None
    joints = bench_joints() if args.suite in ("all", "joints") else None
    render = bench_render() if args.suite in ("all", "render") else None
    if args.json:
        json.dump({"scales": rows, "rotation_error_1_pass": rot_err, "build": build,
                   "knee": knee, "joints": joints, "render": render}, sys.stdout, indent=1)
        print()
        return 0
    if render:
        t = render["smooth_triangles"]
        print(f"rendering 640x480, the leg as its render surfaces (skin {t['skin']} triangles, "
              f"muscles {t['muscles']}, {t['vertices']} vertices; carried by the cells and held "
              f"by the fold planes in {render['carry_ms']:.2f} ms a frame, surfaces and normals) "
              f"or as its cells "
              f"({render['triangles']} triangles), all meshes updated every frame:")
        for key, r in render.items():
            if isinstance(r, dict) and "fps" in r:
                print(f"  {key:33s} {r['fps']:6.1f} frames/s, mesh update {r['mesh_share']:.0%}")
    if knee:
        d = knee["default"]
        print(f"knee_flexion, {d['duration']:g} s simulated, default scene (dt {d['dt']:g} s, "
              f"{d['substeps']} substep, {d['stiff_substeps']} stiff substeps, numba), results "
              f"file written: {d['wall_per_sim_s_best']:.3f} s wall per simulated s (best of "
              f"{len(d['runs'])}; median {d['wall_per_sim_s_median']:.3f})")
        for key in ("numpy_backend", "volume_iterations_2", "paper_model_multirate",
                    "fat_volume_off", "tissue_contact", "tissue_contact_bones", "dt_2ms"):
            k = knee[key]
            print(f"  {key:20s} {k['wall_per_sim_s_best']:.3f} s wall per simulated s (best of "
                  f"{len(k['runs'])}; median {k['wall_per_sim_s_median']:.3f})")
        base, full, both = (knee[k]["wall_per_sim_s_best"] for k in
                            ("fat_volume_off", "tissue_contact", "tissue_contact_bones"))
        print(f"  the fat's volume and the tissue contact together: {1 - base / full:.0%} of "
              f"a step with both ({1 - base / both:.0%} with the bones' contact too)")
        for key, r in knee["contact_shares"].items():
            print(f"  {key} over fat_volume_off, interleaved (40 rounds of 25 steps, the same "
                  f"stretch of the motion each round): {r['median']:.1%} of a step (median; "
                  f"quartiles {r['q1']:.1%}-{r['q3']:.1%})")
        parts = knee["contact_parts"]
        print("  the contacts' parts, ms a step (no results file, best of 3): "
              + ", ".join(f"{k} {v:.3f}" for k, v in parts.items()))
        print(f"  peak knee {d['peak_knee_deg']:.0f} deg, final {d['final_knee_deg']:.0f} deg "
              f"({d['long_duration']:g} s); peak RSS of the main job in a fresh process: "
              f"{d['peak_rss_short_mb']:.0f} MB for a {d['duration'] / 2:g} s run, "
              f"{d['peak_rss_long_mb']:.0f} MB for a {d['long_duration']:g} s run")
        print(f"  largest stable dt over the whole scene "
              f"({knee['largest_stable_duration_s']:g} s simulated), largest candidate first:")
        for name, r in knee["largest_stable"].items():
            if r is None:
                print(f"  {name:20s} no stable setting among those tried")
            else:
                print(f"  {name:20s} largest stable: dt {r['dt']:g} s x {r['substeps']} "
                      f"substeps x {r['stiff_substeps']} stiff: real-time factor "
                      f"{r['rtf']:.3f} ({r['wall_per_sim_s']:.2f} s wall/sim s)")
    if joints:
        print("scenes by moving joints: wall ms per step (hybrid, numba, no results file); "
              "MuJoCo's own step of the skeleton:")
        for name, r in joints.items():
            print(f"  {name:21s} {', '.join(r['joints']):17s} {r['step_ms']:6.3f} ms "
                  f"(MuJoCo alone {1e3 * r['mujoco_step_ms']:.1f} us)")
    if build:
        print(f"tissue build from the phantom: paper scale (every 5th slice, "
              f"{build['paper_scale_cells']} cells) {build['paper_scale_s']:.2f} s; all slices "
              f"({build['all_slices_5x_cells']} cells) {build['all_slices_5x_s']:.2f} s")
        if "myoleg_paper_scale_s" in build:
            print(f"  the MyoLeg-based phantom: paper scale ({build['myoleg_paper_scale_cells']} "
                  f"cells) {build['myoleg_paper_scale_s']:.2f} s; generated from myo-sim in "
                  f"{build.get('myoleg_generation_s', float('nan')):.1f} s")
    if not do_elastic:
        return 0
    print("force ms: one evaluation of eq. 3 with one rotation pass (numpy | numba backend); "
          "step ms: a whole step (forces with the default two rotation passes, update, "
          "divergence check), numpy backend unless named")
    print(f"{'scale':>5} {'ncell':>6} {'nslot':>7} {'nvert':>6} {'force np':>9} "
          f"{'force nb':>9} {'paper ms':>9} {'sympl ms':>9} {'sympl 1p':>9} {'sympl nb':>9} "
          f"{'impl it ms':>10} {'us/cell sym':>11} {'rss MB':>7}")
    for r in rows:
        sm = r["step_ms"]
        fm = r["force_ms"]
        print(f"{r['scale']:>5} {r['ncell']:>6} {r['nslot']:>7} {r['nvert']:>6} "
              f"{fm['numpy']:>9.3f} {fm.get('numba', float('nan')):>9.3f} {sm['paper']:>9.3f} "
              f"{sm['symplectic']:>9.3f} {sm['symplectic_1pass']:>9.3f} "
              f"{sm.get('symplectic_numba', float('nan')):>9.3f} "
              f"{sm['implicit_iteration']:>10.3f} {1e3 * sm['symplectic'] / r['ncell']:>11.3f} "
              f"{r['peak_rss_mb']:>7.0f}")
    if len(rows) > 1:
        a, b = rows[0], rows[-1]
        ratio = (b["step_ms"]["symplectic"] / b["ncell"]) / (a["step_ms"]["symplectic"] / a["ncell"])
        print(f"per-cell cost of a symplectic step at {b['scale']}x relative to "
              f"{a['scale']}x: {ratio:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
