"""A run's results in the field's formats: OpenSim motion and storage files.

:func:`export_opensim` writes, from one results file, the files OpenSim's
own tools write for a simulation, with OpenSim's column names where the
tissue table and the skeleton give one (``knee_angle_r``, ``bflh_r``; our
name otherwise):

============================================  ===================================
``NAME.mot``                                  joint angles, degrees (``inDegrees=yes``),
                                              and where a recorded motion moved the
                                              pelvis its coordinates (``pelvis_tilt``
                                              degrees, ``pelvis_tx`` m, ...: the
                                              motion file's own values)
``NAME_controls.sto``                         each muscle's excitation (0..1)
``NAME_states.sto``                           OpenSim's states: ``/forceset/M/activation``,
                                              ``/forceset/M/fiber_length`` (m, the Hill
                                              model's: normalised length x optimal) and
                                              ``/jointset/J/C/value``, ``/speed`` (rad,
                                              rad/s) of every coordinate, the
                                              moving pelvis' too (m, m/s for its
                                              translations)
``NAME_MuscleAnalysis_TendonForce.sto``       force, N (the fibre force: rigid tendon;
                                              ``paper`` model: mean of origin and
                                              insertion)
``NAME_MuscleAnalysis_FiberLength.sto``       fibre length, m (the states' one)
``NAME_MuscleAnalysis_Length.sto``            musculotendon length, m: the belly's
                                              path (below a fleshy origin's
                                              ``mtu_top``) and its tendons'
                                              (files with ``mtu_length``)
``NAME_MuscleAnalysis_NormalizedFiberLength.sto`` fibre length over the
                                              optimal fibre length (Hill model; older
                                              files: over the rest length)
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
``opensim.TimeSeriesTable(path)``, open them in the OpenSim GUI (File > Load
Motion for the ``.mot``, on a Rajagopal 2016 model), or load the states with
``opensim.StatesTrajectory.createFromStatesStorage(model, opensim.Storage(path),
True, False)`` (missing columns allowed, extra ones not).

The states' joints and muscles and the range check come from the user's
model when one is given (``model``, an ``.osim`` file:
:mod:`hybrid.formats.osim`): its joint of each coordinate, its muscles
(those it lacks are left out of the states and controls, with one warning
naming them) and its coordinate ranges; without one, from Rajagopal 2016
(:data:`hybrid.skeleton.leg.RAJAGOPAL_COORDINATES`; the states and controls
then hold the muscles that have an OpenSim name, so that they load into
Rajagopal's model; the others are in the MuscleAnalysis files). A coordinate that
leaves the range is a warning naming it, the frames outside and the range:
OpenSim would clamp it without a word.
"""

from __future__ import annotations

import logging
import pathlib

import numpy as np

from .formats.osim import read_osim
from .formats.storage import write_storage
from .outputs import AtomicDir, check_paths
from .results import Run, open_results
from .skeleton.leg import RAJAGOPAL_COORDINATES, RAJAGOPAL_ROOT_JOINT

log = logging.getLogger("hybrid")


def _muscle_label(run: Run, name: str) -> str:
    return run.opensim_names.get(name) or name


def _fiber_length(run: Run, m: str) -> np.ndarray:
    """OpenSim's ``fiber_length`` state, m: the Hill model's normalised fibre
    length times its optimal fibre length; where the run has no Hill model
    (the paper's, or a file without the attribute), the centroid path."""
    l_opt = run.optimal_fibre_length.get(m, 0.0)
    if l_opt > 0 and "fibre_length_norm" in run.muscles:
        return run.muscles["fibre_length_norm"][m] * l_opt
    return run.muscles["fibre_length"][m]


def _coordinates(run: Run, model) -> dict:
    """Coordinate name -> ``(joint name, (lo, hi) deg)`` of each exported
    joint: the model's where it names the coordinate, else Rajagopal's;
    ``None`` for a coordinate the given model lacks."""
    out = {}
    for j in run.joints:
        c = run.joint_opensim_names[j]
        if model is not None:
            mc = model.coordinates.get(c)
            out[c] = None if mc is None else (mc.joint, tuple(np.degrees(mc.range)))
        else:
            out[c] = RAJAGOPAL_COORDINATES.get(c, (j, (-np.inf, np.inf)))
    return out


def _check_ranges(run: Run, coords: dict, source: str) -> None:
    for j, tab in run.joints.items():
        c = run.joint_opensim_names[j]
        if coords.get(c) is None:
            continue
        lo, hi = coords[c][1]
        a = tab["angle_deg"]
        out = (a < lo - 1e-9) | (a > hi + 1e-9)
        if out.any():
            log.warning("%s leaves %s's range %g-%g deg in %d of %d frames (%.1f to %.1f deg): "
                        "OpenSim clamps it there", c, source, lo, hi, int(out.sum()), len(a),
                        float(a.min()), float(a.max()))


def export_opensim(results, out_dir, model=None) -> list[pathlib.Path]:
    """Write the OpenSim files of a results file (a path or a :class:`Run`) into
    ``out_dir``, checked against ``model`` (an ``.osim`` path, optional; the
    module docstring); returns their paths."""
    osim = read_osim(model) if model is not None else None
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
    coords = _coordinates(run, osim)
    source = f"the model {osim.name}" if osim else "Rajagopal 2016"
    _check_ranges(run, coords, source)
    if osim is None:  # Rajagopal's: the muscles with an OpenSim name
        in_model = [m for m in names if run.opensim_names.get(m)]
        unnamed = [m for m in names if not run.opensim_names.get(m)]
        if unnamed:
            log.info("%d muscles have no OpenSim name (Rajagopal 2016 splits or lacks them) "
                     "and are left out of the states and controls, kept in the "
                     "MuscleAnalysis files: %s", len(unnamed), ", ".join(unnamed))
    else:
        in_model = [m for m in names if labels[m] in osim.muscles]
        lacking = [labels[m] for m in names if labels[m] not in osim.muscles]
        if lacking:
            log.warning("the model %s lacks %d of the run's muscles, left out of the states "
                        "and controls: %s", osim.name, len(lacking), ", ".join(lacking))
        absent = [c for c, v in coords.items() if v is None]
        if absent:
            log.warning("the model %s lacks the coordinate(s) %s, left out of the states",
                        osim.name, ", ".join(absent))
    note = [f"hybrid run {run.path.name}: scene {run.attrs['scene']}, complete: "
            f"{str(run.complete).lower()}"]
    files = {}
    files[f"{stem}.mot"] = ("Coordinates", True, {
        **{n: np.degrees(run.root[n]) if kind == "rotation" else run.root[n]
           for n, kind in run.root_kinds.items()},
        **{run.joint_opensim_names[j]: tab["angle_deg"] for j, tab in run.joints.items()}})
    files[f"{stem}_controls.sto"] = ("controls", False, {
        labels[m]: run.muscles["excitation"][m] for m in in_model})
    states = {}
    for j, tab in run.joints.items():
        c = run.joint_opensim_names[j]
        if coords[c] is not None:
            states[f"/jointset/{coords[c][0]}/{c}/value"] = tab["angle"]
            states[f"/jointset/{coords[c][0]}/{c}/speed"] = tab["velocity"]
    for c in run.root_kinds:  # a moving pelvis: its joint's, the model's or Rajagopal's
        joint = (osim.coordinates[c].joint if osim is not None and c in osim.coordinates
                 else RAJAGOPAL_ROOT_JOINT if osim is None else None)
        if joint is not None:
            states[f"/jointset/{joint}/{c}/value"] = run.root[c]
            states[f"/jointset/{joint}/{c}/speed"] = run.root_speed[c]
    norm = run.muscles.get("fibre_length_norm")
    for m in in_model:
        states[f"/forceset/{labels[m]}/activation"] = run.muscles["activation"][m]
        states[f"/forceset/{labels[m]}/fiber_length"] = _fiber_length(run, m)
    files[f"{stem}_states.sto"] = ("states", False, states)
    files[f"{stem}_MuscleAnalysis_NormalizedFiberLength.sto"] = ("NormalizedFiberLength", False, {
        labels[m]: norm[m] if norm is not None else run.muscles["fibre_length"][m]
        / run.rest_length[m] for m in names})
    files[f"{stem}_MuscleAnalysis_TendonForce.sto"] = ("TendonForce", False, {
        labels[m]: run.muscles["tension"][m] for m in names})
    files[f"{stem}_MuscleAnalysis_FiberLength.sto"] = ("FiberLength", False, {
        labels[m]: _fiber_length(run, m) for m in names})
    if "mtu_length" in run.muscles:  # MuscleAnalysis' Length: the musculotendon path
        files[f"{stem}_MuscleAnalysis_Length.sto"] = ("Length", False, {
            labels[m]: run.muscles["mtu_length"][m] for m in names})
    if "fibre_velocity_norm" in run.muscles:
        files[f"{stem}_MuscleAnalysis_NormFiberVelocity.sto"] = ("NormFiberVelocity", False, {
            labels[m]: run.muscles["fibre_velocity_norm"][m] for m in names})
    for j in run.joints:  # MuscleAnalysis writes one moment-arm file per coordinate
        coord = run.joint_opensim_names[j]
        arm = run.muscles.get(f"excursion_arm/{j}", run.muscles[f"moment_arm/{j}"])
        files[f"{stem}_MuscleAnalysis_MomentArm_{coord}.sto"] = (f"MomentArm_{coord}", False, {
            labels[m]: arm[m] for m in names})
    inputs = {"results file": run.path, **({"--opensim-model": osim.path} if osim else {})}
    check_paths(inputs, {f"--opensim {k}": out / k for k in files})
    tables = {}
    for fname, (title, degrees, cols) in files.items():  # all checked before any is written
        cols = {k: np.asarray(v, float) for k, v in cols.items()}
        bad = [k for k, v in cols.items() if not np.isfinite(v).all()]
        if bad:
            raise ValueError(f"{run.path}: non-finite values in {', '.join(bad[:3])} "
                             f"(a damaged results file); nothing written")
        tables[fname] = (title, degrees, cols)
    with AtomicDir(out) as d:  # all written, then moved in together (hybrid.outputs)
        for fname, (title, degrees, cols) in tables.items():
            write_storage(d.tmp / fname, t, cols, name=title, in_degrees=degrees, comments=note)
    return [out / fname for fname in tables]
