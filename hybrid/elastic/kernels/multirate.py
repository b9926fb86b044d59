"""The whole multirate symplectic step (compiled with numba;
:mod:`hybrid.elastic.kernels`)."""

from __future__ import annotations

import numpy as np

from .bodies import _anchor_forces, _cylinder_forces_jit
from .cells import _cell_forces_jit
from .jit import jit


def _multirate_step(st, inp, cells, parts, anchors, cyl, anchor_out, contact_out):
    """One step of :class:`~hybrid.elastic.integrators.MultirateSymplectic`, in place on
    the whole model's ``st`` (:class:`~.bundles.StepState`), from ``inp``
    (:class:`~.bundles.StepInputs`), over ``cells`` (:class:`~.bundles.CellArrays`)
    split by ``parts`` (:class:`~.bundles.MultirateParts`), with ``anchors``
    and ``cyl`` (:class:`~.bundles.AnchorSplit`, :class:`~.bundles.CylinderSplit`).

    ``damping_vel (nvert, 3)``: the velocity the damping acts against (zeros:
    absolute damping). ``force`` gets the step's cell and anchor force per vertex (soft part at the
    start, stiff part averaged over the substeps); the external acceleration is
    ``gravity (nvert, 3)`` (0 on kinematic vertices) plus ``ext_force * inv_mass``.
    ``kin (nk,)`` are the stiff part's kinematic vertices, ``kin_row`` their rows
    in ``kin_end``/``kin_vel``, to which they move linearly. Anchors ``sa_ids``
    (soft) and ``fa_ids`` (stiff) are rows of ``target``/``tvel`` (CSR groups
    ``*_adr``/``*_vert``); contact candidates ``sc_ids``/``fc_ids`` are rows of
    ``contact_out``. ``anchor_out``/``contact_out`` get the reactions on the
    anchors' targets and on the obstacle (stiff part: mean over the substeps).
    """
    pos, vel, rot, cov, force = st
    (inv_mass, gravity, ext_force, damping, damping_vel, h, iterations, slot_rest, kin_end, kin_vel,
     target, tvel) = inp
    substeps, soft_cell_ids, stiff_cell_ids, stiff_verts, drift_verts, kin, kin_row = parts
    sa_ids, sa_adr, sa_vert, sa_k, fa_ids, fa_adr, fa_vert, fa_k = anchors
    sc_ids, sc_verts, sc_k, fc_ids, fc_verts, fc_k, c_point, c_axis, c_radius, c_half = cyl
    nv = pos.shape[0]
    force[:] = 0.0
    # 1. kick by the soft part
    _cell_forces_jit(pos, soft_cell_ids, cells, slot_rest, rot, iterations, False, force, rot,
                     cov)
    fa = np.empty((sa_ids.shape[0], 3))
    _anchor_forces(pos, sa_adr, sa_vert, sa_k, target, tvel, sa_ids, 0.0, force, fa)
    for a in range(sa_ids.shape[0]):
        for j in range(3):
            anchor_out[sa_ids[a], j] = -fa[a, j]
    fc = np.empty((sc_verts.shape[0], 3))
    _cylinder_forces_jit(pos, sc_verts, sc_k, c_point, c_axis, c_radius, c_half, fc)
    for v in range(nv):
        for j in range(3):
            vel[v, j] += h * ((force[v, j] + ext_force[v, j]) * inv_mass[v] + gravity[v, j]
                              - damping * (vel[v, j] - damping_vel[v, j]))
    for c in range(sc_verts.shape[0]):
        v = sc_verts[c]
        for j in range(3):
            vel[v, j] += h * fc[c, j] * inv_mass[v]
            contact_out[sc_ids[c], j] = -fc[c, j]
    # 2. the stiff part, subcycled on its vertices
    hs = h / substeps
    stiff_force = np.zeros((nv, 3))
    fa = np.empty((fa_ids.shape[0], 3))
    fc = np.empty((fc_verts.shape[0], 3))
    kin_start = np.empty((kin.shape[0], 3))
    for e in range(kin.shape[0]):
        for j in range(3):
            kin_start[e, j] = pos[kin[e], j]
    for a in range(fa_ids.shape[0]):
        for j in range(3):
            anchor_out[fa_ids[a], j] = 0.0
    for c in range(fc_verts.shape[0]):
        for j in range(3):
            contact_out[fc_ids[c], j] = 0.0
    for i in range(substeps):
        for v in stiff_verts:
            stiff_force[v, 0] = 0.0
            stiff_force[v, 1] = 0.0
            stiff_force[v, 2] = 0.0
        # later substeps start from the rotation of the last one, 1/n of a step
        # old: one refinement pass is enough there
        _cell_forces_jit(pos, stiff_cell_ids, cells, slot_rest, rot,
                         iterations if i == 0 else 1, False, stiff_force, rot, cov)
        _anchor_forces(pos, fa_adr, fa_vert, fa_k, target, tvel, fa_ids, i * hs, stiff_force, fa)
        _cylinder_forces_jit(pos, fc_verts, fc_k, c_point, c_axis, c_radius, c_half, fc)
        for v in stiff_verts:
            for j in range(3):
                force[v, j] += stiff_force[v, j] / substeps
                vel[v, j] += hs * stiff_force[v, j] * inv_mass[v]
        for c in range(fc_verts.shape[0]):
            v = fc_verts[c]
            for j in range(3):
                vel[v, j] += hs * fc[c, j] * inv_mass[v]
                contact_out[fc_ids[c], j] -= fc[c, j] / substeps
        for a in range(fa_ids.shape[0]):
            for j in range(3):
                anchor_out[fa_ids[a], j] -= fa[a, j] / substeps
        for v in stiff_verts:
            for j in range(3):
                pos[v, j] += hs * vel[v, j]
        frac = (i + 1) / substeps
        for e in range(kin.shape[0]):
            v = kin[e]
            r = kin_row[e]
            for j in range(3):
                pos[v, j] = kin_start[e, j] + frac * (kin_end[r, j] - kin_start[e, j])
                vel[v, j] = kin_vel[r, j]
    # 3. everything else drifts
    for v in drift_verts:
        for j in range(3):
            pos[v, j] += h * vel[v, j]


# compiled (None without numba); a callee before its callers
multirate_step = jit(_multirate_step)
