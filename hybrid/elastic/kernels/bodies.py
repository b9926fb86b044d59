"""Points on rigid bodies: riding vertices and their velocities, per-body
resultants, anchors, the wrapping cylinder's penalty (compiled with numba;
:mod:`hybrid.elastic.kernels`)."""

from __future__ import annotations

import numpy as np

from .jit import jit


def _cylinder_forces(pos, verts, k, point, axis, radius, half_length, out):
    """:meth:`hybrid.elastic.contact.CylinderContact.forces` into ``out (ncand, 3)``."""
    for i in range(verts.shape[0]):
        v = verts[i]
        r0 = pos[v, 0] - point[0]
        r1 = pos[v, 1] - point[1]
        r2 = pos[v, 2] - point[2]
        al = r0 * axis[0] + r1 * axis[1] + r2 * axis[2]
        q0 = r0 - al * axis[0]
        q1 = r1 - al * axis[1]
        q2 = r2 - al * axis[2]
        r = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
        depth = radius - r
        if depth > 0.0 and abs(al) <= half_length and r > 0.0:
            s = k[i] * depth / r
            out[i, 0] = s * q0
            out[i, 1] = s * q1
            out[i, 2] = s * q2
        else:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
            out[i, 2] = 0.0


def _rigid_velocities(pos, body, vel, omega, origin, out):
    """``out[v] = vel[b] + omega[b] x (pos[v] - origin[b])``, ``b = body[v]``
    (:func:`hybrid.elastic.geometry.rigid_velocities` compiled)."""
    for v in range(pos.shape[0]):
        b = body[v]
        r0 = pos[v, 0] - origin[b, 0]
        r1 = pos[v, 1] - origin[b, 1]
        r2 = pos[v, 2] - origin[b, 2]
        out[v, 0] = vel[b, 0] + omega[b, 1] * r2 - omega[b, 2] * r1
        out[v, 1] = vel[b, 1] + omega[b, 2] * r0 - omega[b, 0] * r2
        out[v, 2] = vel[b, 2] + omega[b, 0] * r1 - omega[b, 1] * r0


def _rigid_points(body, local, rot, origin, omega, vel, out_x, out_v):
    """:func:`hybrid.elastic.geometry.rigid_points` compiled, into ``out_x``
    and ``out_v``."""
    for i in range(body.shape[0]):
        b = body[i]
        l0, l1, l2 = local[i, 0], local[i, 1], local[i, 2]
        r0 = rot[b, 0, 0] * l0 + rot[b, 0, 1] * l1 + rot[b, 0, 2] * l2
        r1 = rot[b, 1, 0] * l0 + rot[b, 1, 1] * l1 + rot[b, 1, 2] * l2
        r2 = rot[b, 2, 0] * l0 + rot[b, 2, 1] * l1 + rot[b, 2, 2] * l2
        out_x[i, 0] = origin[b, 0] + r0
        out_x[i, 1] = origin[b, 1] + r1
        out_x[i, 2] = origin[b, 2] + r2
        out_v[i, 0] = vel[b, 0] + omega[b, 1] * r2 - omega[b, 2] * r1
        out_v[i, 1] = vel[b, 1] + omega[b, 2] * r0 - omega[b, 0] * r2
        out_v[i, 2] = vel[b, 2] + omega[b, 0] * r1 - omega[b, 1] * r0


def _body_resultants_rows(body, pos, rows, load, divisor, out):
    """Each body's resultant force and moment about the world origin of the
    loads ``load / divisor`` on the points ``pos[rows]`` (the same arithmetic
    as gathering them first), into the zeroed ``out (nbody, 6)``."""
    for i in range(body.shape[0]):
        b = body[i]
        v = rows[i]
        f0, f1, f2 = load[i, 0] / divisor, load[i, 1] / divisor, load[i, 2] / divisor
        out[b, 0] += f0
        out[b, 1] += f1
        out[b, 2] += f2
        out[b, 3] += pos[v, 1] * f2 - pos[v, 2] * f1
        out[b, 4] += pos[v, 2] * f0 - pos[v, 0] * f2
        out[b, 5] += pos[v, 0] * f1 - pos[v, 1] * f0


def _body_resultants(body, x, load, out):
    """:func:`hybrid.elastic.geometry.body_resultants` compiled, into the zeroed
    ``out (nbody, 6)`` (the loads on the points ``x`` themselves; a division
    by 1 changes no bit)."""
    _body_resultants_rows_jit(body, x, np.arange(body.shape[0]), load, 1.0, out)


def _anchor_forces(pos, adr, verts, k, target, tvel, ids, t, force, out):
    """Springs of the anchors ``ids`` (rows of ``target``/``tvel``, groups in CSR
    ``adr``/``verts``): ``-k (mean(x_group) - (target + t tvel))`` into ``out
    (len(ids), 3)``, each group vertex's share ``/ n`` added to ``force``."""
    for a in range(ids.shape[0]):
        row = ids[a]
        n = adr[a + 1] - adr[a]
        m0 = 0.0
        m1 = 0.0
        m2 = 0.0
        for s in range(adr[a], adr[a + 1]):
            m0 += pos[verts[s], 0]
            m1 += pos[verts[s], 1]
            m2 += pos[verts[s], 2]
        f0 = -k[a] * (m0 / n - (target[row, 0] + t * tvel[row, 0]))
        f1 = -k[a] * (m1 / n - (target[row, 1] + t * tvel[row, 1]))
        f2 = -k[a] * (m2 / n - (target[row, 2] + t * tvel[row, 2]))
        out[a, 0] = f0
        out[a, 1] = f1
        out[a, 2] = f2
        for s in range(adr[a], adr[a + 1]):
            force[verts[s], 0] += f0 / n
            force[verts[s], 1] += f1 / n
            force[verts[s], 2] += f2 / n


def _body_motion(bodies, root_of, xmat, xpos, cvel, subtree_com, rot, origin, omega, vel):
    """The bodies' poses and motion from MuJoCo's ``xmat``, ``xpos``, ``cvel``
    and ``subtree_com`` (:meth:`hybrid.coupling.HybridSimulator.body_poses`,
    the same arithmetic): ``rot (n, 3, 3)``, ``origin``, and the angular and
    linear velocity at the origin, ``omega`` and ``vel = v_com - (origin -
    com) x omega`` (``cvel`` is at the subtree's centre of mass of each
    body's tree root ``root_of``)."""
    for i in range(bodies.shape[0]):
        b = bodies[i]
        r = root_of[i]
        for k in range(3):
            for j in range(3):
                rot[i, k, j] = xmat[b, 3 * k + j]
        o0, o1, o2 = xpos[b, 0], xpos[b, 1], xpos[b, 2]
        w0, w1, w2 = cvel[b, 0], cvel[b, 1], cvel[b, 2]
        a0, a1, a2 = o0 - subtree_com[r, 0], o1 - subtree_com[r, 1], o2 - subtree_com[r, 2]
        origin[i, 0], origin[i, 1], origin[i, 2] = o0, o1, o2
        omega[i, 0], omega[i, 1], omega[i, 2] = w0, w1, w2
        vel[i, 0] = cvel[b, 3] - (a1 * w2 - a2 * w1)
        vel[i, 1] = cvel[b, 4] - (a2 * w0 - a0 * w2)
        vel[i, 2] = cvel[b, 5] - (a0 * w1 - a1 * w0)


def _com_torques(moment, com, force, out):
    """``out = moment - com x force`` (row-wise; the moment about the world
    origin moved to each body's centre of mass)."""
    for i in range(moment.shape[0]):
        c0, c1, c2 = com[i, 0], com[i, 1], com[i, 2]
        f0, f1, f2 = force[i, 0], force[i, 1], force[i, 2]
        out[i, 0] = moment[i, 0] - (c1 * f2 - c2 * f1)
        out[i, 1] = moment[i, 1] - (c2 * f0 - c0 * f2)
        out[i, 2] = moment[i, 2] - (c0 * f1 - c1 * f0)


def _set_rows(pos, vel, rows, new_pos, new_vel):
    """``pos[rows] = new_pos[:len(rows)]`` and ``vel[rows] = new_vel[:len(rows)]``."""
    for i in range(rows.shape[0]):
        v = rows[i]
        for j in range(3):
            pos[v, j] = new_pos[i, j]
            vel[v, j] = new_vel[i, j]


def _axial_moments(owner, x, xrows, f, frows, point, axis, out):
    """``out[owner[i]] += ((x[xrows[i]] - point) x f[frows[i]]) . axis``: the
    moments of loads about an axis, summed per owner (a results frame's
    torques and excursion arms)."""
    for i in range(owner.shape[0]):
        a, b = xrows[i], frows[i]
        r0, r1, r2 = x[a, 0] - point[0], x[a, 1] - point[1], x[a, 2] - point[2]
        f0, f1, f2 = f[b, 0], f[b, 1], f[b, 2]
        out[owner[i]] += ((r1 * f2 - r2 * f1) * axis[0] + (r2 * f0 - r0 * f2) * axis[1]
                          + (r0 * f1 - r1 * f0) * axis[2])


def _add_rows(out, a, b, rows):
    """``out += a[rows] + b[rows]`` (the loads a stage adds on the riding
    vertices, the same arithmetic as numpy's)."""
    for i in range(rows.shape[0]):
        v = rows[i]
        for j in range(3):
            out[i, j] += a[v, j] + b[v, j]


# compiled (None without numba); a callee before its callers
_cylinder_forces_jit = cylinder_forces = jit(_cylinder_forces)
rigid_velocities = jit(_rigid_velocities)
rigid_points = jit(_rigid_points)
body_motion = jit(_body_motion)
add_rows = jit(_add_rows)
axial_moments = jit(_axial_moments)
com_torques = jit(_com_torques)
set_rows = jit(_set_rows)
_body_resultants_rows_jit = body_resultants_rows = jit(_body_resultants_rows)
body_resultants = jit(_body_resultants)
_anchor_forces = jit(_anchor_forces)
