"""The scene's muscles: their Hill-type parameters, pinned ends, tendons and
the :class:`~hybrid.muscles.MuscleSet` that steps them."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..anatomy import TissueModel
from ..muscles import Activation, Contraction, Excitations, MuscleSet
from ..muscles.fibres import FibrePaths, HillParameters
from ..muscles.hill import ActivationDynamics
from ..muscles.pins import Pins

SPECIFIC_TENSION = 61e4  # Pa (61 N/cm^2, Arnold 2010): F0 = PCSA x this where no F0 is tabulated


def hill_parameters(tm: TissueModel, chosen, active, cm, cell_index, rest_length,
                    force_curves: str = "degroote"):
    """:class:`~hybrid.muscles.fibres.HillParameters` of the scene's muscles:
    every one its optimal fibre length (the table's, else the belly's rest
    length) and its normalised length at rest (the table's, else 1), so that
    the normalised fibre lengths recorded for passive muscles are the
    model's too; the active ones F0 (the table's, else its PCSA, else its
    mean cross-section, times :data:`SPECIFIC_TENSION`), the passive ones
    none (F0 = 0: no force, whatever their length). ``force_curves =
    "myoleg"``: every muscle's MuJoCo curves from the table's
    ``force_curves`` (ValueError naming a pulling muscle without them)."""
    n = len(chosen)
    f0, l_opt = np.zeros(n), np.array(rest_length, float)
    norm_rest = np.ones(n)
    cells = np.arange(cm.ncell)
    for i, name in enumerate(chosen):
        t = tm.table.get(name)
        if t.optimal_fibre_length:
            l_opt[i] = t.optimal_fibre_length
        if t.rest_fibre_length_norm:
            norm_rest[i] = t.rest_fibre_length_norm
        if name not in active:
            continue
        mine = cells[cell_muscle_of(cm, tm, cell_index, name)]
        area = cm.cell_volume[mine].sum() / max(rest_length[i], 1e-9)
        f0[i] = t.max_isometric_force or SPECIFIC_TENSION * (t.pcsa or area)
    curves = None
    if force_curves == "myoleg":
        lacking = [n for i, n in enumerate(chosen)
                   if f0[i] > 0 and tm.table.get(n).force_curves is None]
        if lacking:
            raise ValueError(f"[materials] force_curves = 'myoleg' needs each pulling "
                             f"muscle's curves in the tissue table ('force_curves'); "
                             f"{lacking[0]!r} has none (the MyoLeg-based anatomy has them: "
                             f"[anatomy] source = 'myoleg'; or force_curves = 'degroote')")
        curves = np.array([tm.table.get(n).force_curves or (0.5, 1.6, 1.3, 1.4)
                           for n in chosen], float)  # MuJoCo's defaults where F0 = 0
    return HillParameters(f0=f0, l_opt=l_opt, l_rest=np.array(rest_length, float),
                          norm_rest=norm_rest, curves=curves)


def cell_muscle_of(cm, tm, cell_index, name) -> np.ndarray:
    """``(ncell,)`` bool: cells of muscle ``name``."""
    ti = [t.name for t in tm.table.tissues].index(name)
    return tm.cell_tissue[cell_index] == ti


def pin_faces(tm, scene, chosen: list, vert_bone: np.ndarray):
    """``(faces, vert_bone)``: with ``[anatomy] muscle_ends = "pin"`` (the
    paper's model's default), each chosen muscle's end faces as
    ``(muscle, tissue-model face vertex ids, bone, end)`` (0 origin, 1
    insertion), and ``vert_bone`` with those vertices freed (a pin holds
    them, not the bone); else ``([], vert_bone)``. ValueError for a muscle
    ending on its tendon under the paper's model, which carries none."""
    ends = scene.anatomy.muscle_ends
    if ends == "auto":
        ends = "rigid" if scene.materials.muscle_model == "hill" else "pin"
    if scene.materials.muscle_model != "hill":
        free = [n for n in chosen if None in (tm.table.get(n).origin, tm.table.get(n).insertion)]
        if free:
            raise ValueError(f"scene {scene.name!r}: muscle {free[0]!r} ends free, on its "
                             f"tendon, which the paper's muscle model does not carry; use "
                             f"[materials] muscle_model = 'hill', or leave the muscle out")
    faces = []
    if ends == "pin":
        for name in chosen:
            t = tm.table.get(name)
            mc = tm.tissue_cells(name)
            lo, hi = tm.cell_verts[mc[0]], tm.cell_verts[mc[-1]]
            for face, bone, end in ((lo[:len(lo) // 2], t.insertion, 1),
                                    (hi[len(hi) // 2:], t.origin, 0)):
                faces.append((name, face, bone, end))
                vert_bone = vert_bone.copy()
                vert_bone[face] = -1
    return faces, vert_bone


def pins(faces: list, tm, cm, vert_index, cell_index, chosen: list, body_of_bone: dict,
         bidx: dict, body_origin: np.ndarray):
    """The :class:`~hybrid.muscles.pins.Pins` of :func:`pin_faces`' faces (in
    cell-model ids, each pinned at its rest centre on its bone), or None."""
    if not faces:
        return None
    inv = np.full(tm.nvert, -1, np.int64)
    inv[vert_index] = np.arange(len(vert_index))
    cm_faces = [inv[f] for _, f, _, _ in faces]
    pbody = np.array([bidx[body_of_bone[b]] for _, _, b, _ in faces], np.int64)
    centre = np.array([cm.vert_rest[f].mean(axis=0) for f in cm_faces])
    # k_pin = n k / 2 with k the end cell's: per vertex, half the cell's stiffness
    kpin = []
    for (name, _, _, _), f in zip(faces, cm_faces):
        own = np.flatnonzero(np.isin(cm.slot_vert, f)
                             & (cell_muscle_of(cm, tm, cell_index, name)[cm.slot_cell]))
        kpin.append(0.5 * len(f) * cm.slot_k[own].max())
    return Pins(cm_faces, pbody, centre - body_origin[pbody], np.array(kpin),
                np.array([chosen.index(n) for n, _, _, _ in faces]), cm.nvert,
                end=np.array([e for _, _, _, e in faces]))


def muscle_set(scene, tm, cm, cell_index, chosen: list, active: list, excitations,
               vert_body, hinges: list, muscle_bodies, vert_frame_body, motion_names: list,
               motions: list, body_of_bone: dict, bidx: dict):
    """``(MuscleSet, max isometric force N or None)`` of the chosen muscles:
    with the ``hill`` model their Hill-type parameters, their tendons (each a
    path of points on bodies, a point on a coupled motion by its index) and,
    without a curve file, the ``[activation]`` schedule as every active
    muscle's excitation."""
    act = scene.activation
    hill_model = scene.materials.muscle_model == "hill"
    cell_tissue_names = [tm.table.tissues[i].name for i in tm.cell_tissue[cell_index]]
    cell_muscle = np.array([chosen.index(n) if n in chosen else -1 for n in cell_tissue_names],
                           np.int64)
    schedule = Activation(act.start, act.ramp, act.hold, act.release)
    hill, f_max = None, None
    if hill_model:
        rest = FibrePaths(cm, cell_muscle, len(chosen)).lengths(cm.vert_rest)
        hill = hill_parameters(tm, chosen, active, cm, cell_index, rest,
                               scene.materials.force_curves)
        if excitations is None and len(active):  # the schedule is every active muscle's
            times, level = schedule.points()
            excitations = Excitations(times, np.tile(level[:, None], (1, len(active))),
                                      list(active), f"scene {scene.name!r}: [activation]")
        f_max = float(hill.f0.sum())
    tendons = [(i, [(bidx[body_of_bone[p[0]]], *p[1:-1],
                     motion_names.index(p[-1]) if p[-1] is not None else -1) for p in path], end)
               for i, n in enumerate(chosen)
               for path, end in ((tm.table.get(n).tendon, "insertion"),
                                 (tm.table.get(n).origin_tendon, "origin"))
               if path and hill_model]  # the paper's have none
    muscles = MuscleSet(cm, chosen, cell_muscle, tm.cell_axis[cell_index], active, vert_body,
                        hinges, muscle_bodies, schedule,
                        Contraction(act.c, act.period, act.floor), excitations,
                        ActivationDynamics(act.tau_act, act.tau_deact), hill,
                        scene.simulation.backend, tendons, vert_frame_body, motions,
                        [tm.table.get(n).mtu_top for n in chosen])
    if hill is not None:
        # the fibres count from the stepped paths' rest lengths (a pulling
        # muscle's nodes over the polygon vertices it owns, FibrePaths) taut
        belly = muscles.rest_length
        slack = taut_slack(muscles, belly, cm.vert_rest)
        muscles.hill = dataclasses.replace(hill, l_rest=belly - slack)
        muscles.last_norm_length = hill.norm_rest + slack / hill.l_opt  # at rest, slack
    return muscles, f_max


def taut_slack(muscles, belly_rest: np.ndarray, vert_rest: np.ndarray) -> np.ndarray:
    """``(nmuscle,)`` m: how much longer each pulling muscle's (F0 > 0) path
    is at rest than taut (0 for the others: a passive muscle's path has no
    tension to straighten it). At rest a belly's path through its
    cross-sections' centroids is slack, curved with the anatomy; under its
    own tension it straightens (even passive, by the settling of a posture:
    the soleus' by 1.5 cm into a gait trial's first pose), so its fibre
    length counts from the taut length, and a fibre length counted from the
    slack one reads short whenever the muscle pulls (the semimembranosus by
    0.26 of an optimal fibre length, the soleus by 0.40). Taut:

    * a belly hung on tendons at both ends runs straight between them: its
      path (``belly_rest`` and the tendons' rest lengths) against the tendons'
      via points (and cylinders) with both end nodes at the first tendon's
      first via point (the semimembranosus' slack 3.2 cm; taut, it lies on
      MyoLeg's path to 0.1 mm);
    * any other belly runs straight between its end nodes (lowest and
      highest): ``belly_rest`` against their distance (the soleus 1.8 cm, the
      vastus medialis 1.4, the iliopsoas 3.4); a tendon past an end is
      unchanged."""
    td = muscles.tendons
    out = np.zeros(muscles.nmuscle)
    rest = muscles.fibres.ring @ vert_rest  # the path's nodes at rest
    ends = None if td is None else muscles.tendon_ring @ vert_rest
    for m in np.flatnonzero(muscles.hill.f0 > 0):  # a few dozen muscles, at build
        ts = np.flatnonzero(td.muscle == m) if td is not None else ()
        if len(ts) == 2:
            taut = ends.copy()
            taut[ts] = td.point_rest[td.point_adr[ts[0]]]
            path = belly_rest[m] + td.rest_length[ts].sum()
            out[m] = max(path - td.lengths(taut, td.point_rest)[ts].sum(), 0.0)
        else:
            nodes = np.flatnonzero(muscles.fibres.node_muscle == m)
            z = rest[nodes, 2]
            chord = np.linalg.norm(rest[nodes[np.argmax(z)]] - rest[nodes[np.argmin(z)]])
            out[m] = max(belly_rest[m] - chord, 0.0)
    return out
