"""Running a scene: the loop, progress bar, results file, optional live video.

``run_scene(scene, out=..., video=...)`` builds the simulator the scene names,
steps it to the scene's duration, writes a frame every ``frame_every`` steps,
and returns a summary. Rendering code is imported only when a video is asked
for.
"""

from __future__ import annotations

import contextlib
import pathlib
import time

import numpy as np

from .elastic import DivergenceError
from .progress import bar
from .solvers import make_simulator


def _whole_steps(scene):
    """``scene`` with its duration a whole number of steps: a duration that
    is not one is rounded to the nearest (at least one step), with one line
    saying so, and the results file records what runs."""
    from .progress import log
    sc = scene.simulation
    nstep = max(1, int(round(sc.duration / sc.dt)))
    ran = nstep * sc.dt
    if abs(ran - sc.duration) > 1e-9 * sc.dt:
        log.warning("duration %g s is not a whole number of steps of %g s: running %d steps, "
                    "%.9g s", sc.duration, sc.dt, nstep, ran)
        return scene.with_overrides(source="run_scene", duration=ran)
    return scene


def run_scene(scene, out=None, video=None, camera: str = "side", width: int = 640,
              height: int = 480, fps: int = 30, progress: bool = True,
              colormap: str = "none", handle_signals: bool = True,
              surface: str = "smooth", antialias: bool = False) -> dict:
    """Simulate ``scene`` (a :class:`hybrid.scene.Scene`, or a shipped scene's
    name or a scene file's path); write results (``out``) and a video
    (``video``, its skin and muscles drawn as ``surface``: ``smooth`` or
    ``cells``, :mod:`hybrid.render.stage`; ``antialias``: 4x multisampling,
    off by default, :func:`hybrid.render.render_results`) if given.

    The video settings and both paths are checked before anything is built
    or written. With ``handle_signals`` (in the main thread), SIGINT (Ctrl-C)
    and SIGTERM stop the run at the end of the current step: the frames so
    far are written, the results file says ``complete = false`` and why, and
    the summary's ``stopped_by`` names the signal. A divergence stops it the
    same way (``error``). Any other exception drops the unfinished files
    (:mod:`hybrid.outputs`) and propagates.

    Returns a summary dict: per moving joint its final, lowest and highest
    angle (deg: ``final_deg``, ``min_deg``, ``peak_deg``, joint name -> value),
    peak tension per muscle (N), wall time (s), real-time factor, frames, steps, error,
    stopped_by (a signal name or "").
    """
    from .interrupt import StopSignals
    from .outputs import check_paths
    from .scene import Scene, load_scene
    if isinstance(scene, (str, pathlib.Path)):
        scene = load_scene(scene)
    if not isinstance(scene, Scene):
        raise TypeError(f"run_scene takes a Scene (hybrid.scene.load_scene) or a scene name "
                        f"or path, got {type(scene).__name__}")
    if video is not None:
        from .render.video import video_settings
        video_settings(video, width=width, height=height, fps=fps, camera=camera,
                       colormap=colormap, surface=surface)
        from .render.stage import check_camera
        check_camera(camera, [name for name, _ in scene.moving_joints()])
    check_paths(scene.input_files(), {"results file": out, "video": video})
    scene = _whole_steps(scene)
    sim = make_simulator(scene)
    sc = scene.simulation
    nstep = int(round(sc.duration / sc.dt))
    every = scene.output.frame_every
    writer = None
    live = None
    names = sim.sm.muscles.names
    peak = np.zeros(len(names))
    peak_angle = low_angle = sim.angles
    error = stopped_by = ""
    frames = 0
    signals = StopSignals()
    try:
        if out is not None:
            from .results import ResultsWriter
            writer = ResultsWriter(out, sim)
        if video is not None:
            from .render import LiveVideo
            live = LiveVideo(sim, video, camera=camera, colormap=colormap, width=width,
                             height=height, fps=fps, surface=surface, antialias=antialias)
        prog = bar(nstep, scene.name, "step", enabled=progress)
        t0 = time.perf_counter()
        with (signals if handle_signals else contextlib.nullcontext()), signals.deferred():
            try:
                for i in range(nstep + 1):
                    if i % every == 0 or i == nstep:
                        fr = sim.frame(with_positions=writer is not None or live is not None)
                        peak = np.maximum(peak, fr["muscle"]["tension"])
                        if writer is not None:
                            writer.append(fr)
                        if live is not None:
                            live.add(fr)
                        frames += 1
                    q = sim.angles
                    peak_angle, low_angle = np.maximum(peak_angle, q), np.minimum(low_angle, q)
                    if i == nstep:
                        break
                    if signals.pending:
                        stopped_by = signals.pending
                        error = (f"interrupted by {stopped_by} at step {sim.steps}, "
                                 f"t = {sim.time:.6g} s")
                        break
                    sim.step()
                    prog.update()
            except DivergenceError as e:
                error = str(e)
            wall = time.perf_counter() - t0
            prog.close()
            if writer is not None:
                writer.close(wall, sim.steps, error)
            if live is not None:
                live.close()
    except BaseException:
        for w in (writer, live):
            if w is not None:
                w.abort()
        raise
    return {
        "scene": scene.name, "solver": sim.solver, "integrator": sc.integrator, "dt": sc.dt,
        "stiff_substeps": sc.stiff_substeps, "backend": sim.integrator.backend,
        "final_deg": dict(zip(sim.joint_names, np.degrees(sim.angles).tolist())),
        "min_deg": dict(zip(sim.joint_names, np.degrees(low_angle).tolist())),
        "peak_deg": dict(zip(sim.joint_names, np.degrees(peak_angle).tolist())),
        "peak_tension_n": dict(zip(names, peak.tolist())),
        "wall_time_s": wall, "simulated_s": sim.time,
        "real_time_factor": sim.time / wall if wall > 0 else float("inf"),
        "frames": frames, "steps": sim.steps, "error": error, "stopped_by": stopped_by,
    }


def format_summary(s: dict) -> str:
    mr = (f" x {s['stiff_substeps']} stiff substeps" if s.get("stiff_substeps", 1) > 1 else "")
    lines = [f"{s['scene']} ({s['solver']}, {s['integrator']}, dt = {s['dt']:g} s{mr}, "
             f"{s.get('backend', 'numpy')}): "
             f"{s['steps']} steps, {s['simulated_s']:.3f} s simulated in {s['wall_time_s']:.2f} s "
             f"wall (real-time factor {s['real_time_factor']:.2f})",
             ] + [f"{j} angle: final {s['final_deg'][j]:.1f} deg, range reached "
                  f"{s['min_deg'][j]:.1f} to {s['peak_deg'][j]:.1f} deg" for j in s["final_deg"]]
    top = sorted(s["peak_tension_n"].items(), key=lambda kv: -kv[1])[:4]
    if top:
        lines.append("peak tensions: " + ", ".join(f"{n} {t:.0f} N" for n, t in top))
    return "\n".join(lines)
