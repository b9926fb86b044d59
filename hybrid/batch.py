"""Many independent runs at once: :func:`run_many`.

A parameter sweep, a population of excitation patterns, every shipped scene:
each scene runs whole in one worker process (a run is deterministic and
carries its own inputs, so where it ran does not change a bit of it), the
workers spread over this machine's cores, or over a Dask cluster's
machines through its executor (:func:`hybrid.report.cluster.executor`).

Every scene is read and checked here, before anything starts, and every
results file's name is checked against every other's: a bad scene or two
runs onto one file is refused with nothing run. A run that diverges or is
stopped is a summary with its ``error``, as :func:`hybrid.run.run_scene`
reports it; the other runs go on.
"""

from __future__ import annotations

import concurrent.futures as cf
import pathlib

from .outputs import check_paths
from .progress import bar


def _load(scene, index: int):
    from .scene import Scene, load_scene
    if isinstance(scene, (str, pathlib.Path)):
        return load_scene(scene)
    if not isinstance(scene, Scene):
        raise TypeError(f"run_many: scene {index} is a {type(scene).__name__}; give a Scene "
                        f"(hybrid.scene.load_scene), a shipped scene's name or a .toml path")
    return scene


#: the kinds of scene this process has stepped (:func:`warm`)
_WARMED: set = set()


def warm(scene) -> None:
    """Two steps of ``scene`` here, before the workers are forked from this
    process: they inherit the compiled kernels instead of each loading them
    from numba's cache (measured: 4 short knee runs on 2 workers 1.9x one
    worker's speed after, 1.1x without). Once per kind of scene (its
    integrator, backend, muscle model, anatomy) in a process."""
    from .solvers import make_simulator
    s, kind = scene.simulation, scene.anatomy.source
    key = (s.solver, s.integrator, s.stiff_substeps > 1, s.backend,
           scene.materials.muscle_model, kind)
    if key in _WARMED:
        return
    sim = make_simulator(scene.with_overrides(duration=2 * s.dt))
    for _ in range(2):
        sim.step()
    _WARMED.add(key)


def _run_one(scene, out) -> dict:
    """One run in a worker: :func:`hybrid.run.run_scene`'s summary and its file."""
    from .run import run_scene
    summary = run_scene(scene, out=out, progress=False, handle_signals=False)
    summary["results"] = None if out is None else str(out)
    return summary


def run_many(scenes, out_dir=None, workers: int | None = None, executor=None,
             progress: bool = True) -> list[dict]:
    """Run ``scenes`` (each a :class:`~hybrid.scene.Scene`, a shipped scene's
    name or a ``.toml`` path) at once; return their summaries in the order
    given (:func:`hybrid.run.run_scene`'s, plus ``results``: the results
    file, or None).

    Args:
        out_dir: where the results files go, ``NNN_<scene name>.h5`` (NNN the
            scene's place in ``scenes``); None: no files.
        workers: processes on this machine (default: its cores); ignored
            with ``executor``.
        executor: any :class:`concurrent.futures.Executor` (a Dask cluster's,
            :func:`hybrid.report.cluster.executor`).
        progress: a progress bar of finished runs (stderr).
    """
    import os

    from .report.cluster import given_or_pool, local_pool
    loaded = [_load(s, i) for i, s in enumerate(scenes)]
    outs = [None] * len(loaded)
    if out_dir is not None:
        out_dir = pathlib.Path(out_dir)
        if out_dir.exists() and not out_dir.is_dir():
            raise ValueError(f"out_dir {out_dir} is a file; give a directory")
        width = max(3, len(str(len(loaded) - 1)))
        outs = [out_dir / f"{i:0{width}d}_{s.name}.h5" for i, s in enumerate(loaded)]
        check_paths({}, {f"results file {i}": p for i, p in enumerate(outs)})
        out_dir.mkdir(parents=True, exist_ok=True)
    if not loaded:
        return []
    nworker = min(workers or os.cpu_count() or 1, len(loaded))
    if executor is None and nworker > 1:
        warm(loaded[0])
    pool = (given_or_pool(executor) if executor is not None else local_pool(nworker))
    summaries = [None] * len(loaded)
    with pool as ex, bar(len(loaded), "runs", "run", enabled=progress) as pb:
        jobs = {ex.submit(_run_one, s, o): i for i, (s, o) in enumerate(zip(loaded, outs))}
        try:
            for fut in cf.as_completed(jobs):
                i = jobs[fut]
                try:
                    summaries[i] = fut.result()
                except ValueError as e:  # bad input found in the run: name the run
                    raise ValueError(f"run {i} ({loaded[i].name}): {e}") from e
                pb.update()
        except BaseException:
            for fut in jobs:
                fut.cancel()
            raise
    return summaries
