"""A run's results in the field's formats: OpenSim motion and storage files.

:func:`export_opensim` writes, from one results file, the files OpenSim's
own tools write for a simulation, with OpenSim's column names where the
tissue table and the skeleton give one (``knee_angle_r``, ``bflh_r``; our
name otherwise):

============================================  ===================================
``NAME.mot``                                  joint angles, degrees (``inDegrees=yes``)
``NAME_controls.sto``                         each muscle's excitation (0..1)
``NAME_states.sto``                           ``/forceset/M/activation`` and
                                              ``/forceset/M/normalized_fiber_length``
                                              (the Hill model's; older files: length
                                              over rest length)
``NAME_MuscleAnalysis_TendonForce.sto``       force, N (the fibre force: rigid tendon;
                                              ``paper`` model: mean of origin and
                                              insertion)
``NAME_MuscleAnalysis_FiberLength.sto``       fibre length, m (path through the
                                              cells' cross-section centroids)
``NAME_MuscleAnalysis_NormFiberVelocity.sto`` fibre velocity in maximum shortening
                                              velocities (schema 3 files)
``NAME_MuscleAnalysis_MomentArm_COORD.sto``   moment arm about each joint, m: the
                                              excursion arm ``-dL/dq`` (what OpenSim
                                              reports; older files: joint torque /
                                              force)
============================================  ===================================

``NAME`` is the results file's stem. Muscles driven by excitations have
their activation from the activation dynamics; under the ``[activation]``
schedule the two are the same. Load them with
``opensim.TimeSeriesTable(path)`` or open them in the OpenSim GUI
(File > Load Motion for the ``.mot``, on a Rajagopal 2016 model).
"""

from __future__ import annotations

import pathlib

import numpy as np

from .formats.storage import write_storage
from .outputs import check_paths
from .results import Run, open_results


def _muscle_label(run: Run, name: str) -> str:
    return run.opensim_names.get(name) or name


def export_opensim(results, out_dir) -> list[pathlib.Path]:
    """Write the OpenSim files of a results file (a path or a :class:`Run`) into
    ``out_dir``; returns their paths."""
    run = results if isinstance(results, Run) else open_results(results)
    out = pathlib.Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--opensim {out} is a file; give a directory")
    if run.nframe == 0:
        raise ValueError(f"{run.path} holds no frames")
    missing = [q for q in ("excitation", "activation", "fibre_length") if q not in run.muscles]
    if missing:
        raise ValueError(f"{run.path} is a version 1 results file without {', '.join(missing)}; "
                         f"simulate the scene again to export it")
    stem = run.path.stem
    t = run.time
    names = run.muscle_names
    labels = {m: _muscle_label(run, m) for m in names}
    note = [f"hybrid run {run.path.name} (scene {run.attrs['scene']!r}, complete = "
            f"{str(run.complete).lower()})"]
    files = {}
    files[f"{stem}.mot"] = ("Coordinates", True, {
        run.joint_opensim_names[j]: tab["angle_deg"] for j, tab in run.joints.items()})
    files[f"{stem}_controls.sto"] = ("controls", False, {
        labels[m]: run.muscles["excitation"][m] for m in names})
    states = {}
    norm = run.muscles.get("fibre_length_norm")
    for m in names:
        states[f"/forceset/{labels[m]}/activation"] = run.muscles["activation"][m]
        states[f"/forceset/{labels[m]}/normalized_fiber_length"] = (
            norm[m] if norm is not None else run.muscles["fibre_length"][m] / run.rest_length[m])
    files[f"{stem}_states.sto"] = ("states", False, states)
    files[f"{stem}_MuscleAnalysis_TendonForce.sto"] = ("TendonForce", False, {
        labels[m]: run.muscles["tension"][m] for m in names})
    files[f"{stem}_MuscleAnalysis_FiberLength.sto"] = ("FiberLength", False, {
        labels[m]: run.muscles["fibre_length"][m] for m in names})
    if "fibre_velocity_norm" in run.muscles:
        files[f"{stem}_MuscleAnalysis_NormFiberVelocity.sto"] = ("NormFiberVelocity", False, {
            labels[m]: run.muscles["fibre_velocity_norm"][m] for m in names})
    for j in run.joints:  # MuscleAnalysis writes one moment-arm file per coordinate
        coord = run.joint_opensim_names[j]
        arm = run.muscles.get(f"excursion_arm/{j}", run.muscles[f"moment_arm/{j}"])
        files[f"{stem}_MuscleAnalysis_MomentArm_{coord}.sto"] = (f"MomentArm_{coord}", False, {
            labels[m]: arm[m] for m in names})
    check_paths({"results file": run.path}, {f"--opensim {k}": out / k for k in files})
    written = []
    for fname, (title, degrees, cols) in files.items():
        cols = {k: np.asarray(v, float) for k, v in cols.items()}
        written.append(write_storage(out / fname, t, cols, name=title, in_degrees=degrees,
                                     comments=note))
    return written
