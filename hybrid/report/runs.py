"""One run of a sweep: a scene with settings, measured against time.

:func:`measure` simulates and samples, at fixed report times, the knee angle,
every muscle's tension and the skin vertices' positions; it returns them with
the wall time, or the reason the run could not be made: ``refused`` (the
scene's validation said no, e.g. an explicit step past its limit) or
``diverged`` (the typed divergence error while running). Runs are plain
functions of picklable arguments, so any ``concurrent.futures.Executor`` (a
process pool, or dask.distributed's: :mod:`hybrid.report.cluster`) can run them.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..anatomy import tissue as T
from ..elastic import DivergenceError
from ..scene import load_scene


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """What to run: a scene name with overrides (SI)."""

    scene: str
    solver: str
    integrator: str
    dt: float
    substeps: int = 1
    stiff_substeps: int = 1  # > 1: the multirate symplectic step (stiff cells subcycled)
    iterations: int = 10
    duration: float = 0.3
    sample_dt: float = 0.01
    materials: tuple = ()  # (key, value) overrides of [materials]
    joint: tuple = ()  # (key, value) overrides of the main joint's [joints.<name>] settings
    check_dt: bool = True
    steps: int | None = None  # if set, run this many steps instead of the duration
    riding_velocity: str = "auto"  # [simulation] riding_velocity

    def label(self) -> str:
        return (f"{self.solver} "
                f"{variant(self.integrator, self.iterations, self.stiff_substeps, self.riding_velocity)}")


#: how a sweep names a riding velocity other than the default's
RIDING_LABELS = {"start": "start velocity", "extrapolated": "extrapolated"}


def variant(integrator: str, iterations=None, stiff_substeps=1, riding="auto") -> str:
    """How a sweep names an integrator setting: ``implicit it10``, ``symplectic``,
    ``symplectic multirate`` (the stiff-substep count follows dt in a sweep);
    the riding vertices' velocity appended where it is not the default's
    (`` start velocity``, `` extrapolated``: ``riding_velocity``)."""
    if integrator == "implicit":
        name = f"implicit it{iterations}"
    elif integrator == "symplectic" and stiff_substeps not in (1, "", None):
        name = "symplectic multirate"
    else:
        name = integrator
    return name + (f" {RIDING_LABELS[riding]}" if riding in RIDING_LABELS else "")


def smooth_points(from_deg: float, to_deg: float, ramp_s: float, hold_until: float) -> tuple:
    """``((t s, angle deg), ...)``: from ``from_deg`` to ``to_deg`` along a
    smoothstep through 9 points over ``ramp_s`` s (no sudden start or stop),
    then held to ``hold_until`` s."""
    x = np.linspace(0.0, 1.0, 9)
    ramp = tuple((float(ramp_s * t), float(from_deg + (to_deg - from_deg) * t * t * (3 - 2 * t)))
                 for t in x)
    return ramp + ((float(hold_until), float(to_deg)),)


def smooth_drive(scene, angle_deg: float, ramp_s: float, hold_until: float):
    """``scene`` with its main joint (the anatomy's,
    :meth:`hybrid.scene.Scene.joint_or_main`) driven kinematically from 0 to
    ``angle_deg`` (:func:`smooth_points`)."""
    return scene.with_joint(scene.joint_or_main(""), drive="kinematic", initial_deg=0.0,
                            drive_deg=smooth_points(0.0, angle_deg, ramp_s, hold_until))


def build_scene(spec: RunSpec):
    sc = load_scene(spec.scene)
    sim = dataclasses.replace(sc.simulation, solver=spec.solver, integrator=spec.integrator,
                              dt=spec.dt, substeps=spec.substeps,
                              stiff_substeps=spec.stiff_substeps, duration=spec.duration,
                              implicit_iterations=spec.iterations, implicit_tol=0.0,
                              check_dt=spec.check_dt, riding_velocity=spec.riding_velocity)
    mat = dataclasses.replace(sc.materials, **dict(spec.materials))
    sc = dataclasses.replace(sc, simulation=sim, materials=mat)
    return sc.with_joint(sc.joint_or_main(""), **dict(spec.joint)) if spec.joint else sc


def _report_steps(nsteps: int, dt: float, sample_dt: float):
    """Where the report times ``k sample_dt`` (``k >= 1``, up to the run's end)
    fall among the steps: ``(times (n,), lo (n,), hi (n,), weight (n,))``, each
    report time between step counts ``lo`` and ``hi = lo + 1`` (0: the start)
    at ``weight`` from ``lo`` (1 where a step ends on it: ``lo = hi``). A step
    that does not divide ``sample_dt`` is sampled by linear interpolation
    between the two steps round each report time, so that runs at any step
    are compared at the same instants (rounding to the nearest step instead
    shifts them by up to half a step, an error of its own)."""
    end = nsteps * dt
    times = sample_dt * np.arange(1, int(np.floor(end / sample_dt + 1e-9)) + 1)
    pos = times / dt
    hi = np.ceil(pos - 1e-9).astype(np.int64)
    exact = np.abs(hi - pos) <= 1e-9 * np.maximum(1.0, pos)
    lo = np.where(exact, hi, hi - 1)
    weight = np.where(exact, 1.0, pos - lo)
    return np.round(times, 12), lo, np.minimum(hi, nsteps), weight


def measure(spec: RunSpec) -> dict:
    """Simulate ``spec``; samples at the report times ``k sample_dt`` (s),
    interpolated between steps where ``dt`` does not divide ``sample_dt``
    (:func:`_report_steps`); ``wall_s`` is the stepping's alone (the samples'
    frames left out, whose count differs with the step). Never raises for a
    run that fails: the result says ``status`` and ``error``."""
    from ..solvers import make_simulator
    out = {"spec": spec, "status": "ok", "error": "", "wall_s": 0.0}
    try:
        sim = make_simulator(build_scene(spec))
    except ValueError as e:
        out.update(status="refused", error=str(e))
        return out
    skin = np.flatnonzero((sim.sm.tissue.vert_class[sim.sm.vert_index] & T.SKIN) > 0)
    nsteps = spec.steps if spec.steps is not None else int(round(spec.duration / spec.dt))
    sample_dt = spec.sample_dt if spec.steps is None else max(spec.sample_dt, spec.dt)
    times, lo, hi, weight = _report_steps(nsteps, spec.dt, sample_dt)
    wanted = set(lo.tolist()) | set(hi.tolist())
    snaps = {}  # step count -> (angle, tension, skin)
    sampling = 0.0  # the samples' own time, left out of the run's wall time

    def snap(count):
        nonlocal sampling
        t = time.perf_counter()
        fr = sim.frame(with_positions=False)
        snaps[count] = (sim.angle, np.asarray(fr["muscle"]["tension"], float),
                        sim.state.vert_pos[skin].copy())
        sampling += time.perf_counter() - t

    t0 = time.perf_counter()
    if 0 in wanted:
        snap(0)
    # a run that diverges is a result here, not a warning on stderr
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        try:
            for i in range(nsteps):
                sim.step()
                if i + 1 in wanted:
                    snap(i + 1)
        except DivergenceError as e:
            out.update(status="diverged", error=str(e))
    out["wall_s"] = time.perf_counter() - t0 - sampling
    out["simulated_s"] = sim.time
    done = [k for k in range(len(times)) if hi[k] in snaps and lo[k] in snaps]
    nm = sim.sm.muscles.nmuscle

    def at(k, item):
        a, b = np.asarray(snaps[lo[k]][item]), np.asarray(snaps[hi[k]][item])
        return b if lo[k] == hi[k] else a + weight[k] * (b - a)

    out["time"] = times[done]
    out["angle"] = np.array([at(k, 0) for k in done], float)
    out["tension"] = np.array([at(k, 1) for k in done], float).reshape(len(done), nm)
    out["skin"] = np.array([at(k, 2) for k in done], float).reshape(len(done), len(skin), 3)
    return out


def errors_against(run: dict, ref: dict) -> dict:
    """Errors of ``run`` against ``ref`` at the report times they share."""
    if run["status"] != "ok" or len(run["time"]) == 0:
        return {}
    common, ir, jr = np.intersect1d(np.round(run["time"], 9), np.round(ref["time"], 9),
                                    return_indices=True)
    if len(common) == 0:
        return {}
    da = np.degrees(run["angle"][ir] - ref["angle"][jr])
    out = {"angle_max_deg": float(np.abs(da).max()),
           "angle_rms_deg": float(np.sqrt(np.mean(da**2)))}
    if run["skin"].shape[1]:
        ds = run["skin"][ir] - ref["skin"][jr]
        out["skin_rms_mm"] = 1000 * float(np.sqrt(np.mean(np.sum(ds**2, axis=2))))
    tr, tf = run["tension"][ir], ref["tension"][jr]
    if tf.size and np.any(tf):
        out["tension_rel_rms"] = float(np.sqrt(np.mean((tr - tf) ** 2)) / np.sqrt(np.mean(tf**2)))
    return out
