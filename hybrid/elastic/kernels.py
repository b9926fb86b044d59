"""The time step's hot loops compiled (numba): eq. (3) over cells, contact,
anchors, and the whole multirate symplectic step.

:class:`~hybrid.elastic.forces.ForceEvaluator` has two backends that compute
the same thing:

* ``numpy`` -- the reference: two fixed sparse products and the rotation
  refinement as long vector operations over ``(3, 3, ncell)`` arrays
  (:mod:`hybrid.elastic.forces`, :mod:`hybrid.elastic.rotation`). Its cost
  has a floor of some hundred numpy calls per evaluation, whatever the
  model's size: ~0.1 ms for the knee's 154 stiff cells, which a multirate
  step evaluates six times per millisecond.
* ``numba`` -- this module: per cell, the centroid, ``A = sum_i r_i R0_i^T``,
  the same safeguarded Newton iteration for ``Q`` (scalar 3x3 arithmetic,
  the same formulas as :func:`hybrid.elastic.rotation._newton_step_t`), the
  forces ``k (Q R0_i - r_i)`` and the volume term, in one pass
  (:func:`cell_forces`); :func:`cylinder_forces` is
  :class:`~hybrid.elastic.contact.CylinderContact`'s penalty, and
  :func:`multirate_step` the whole step of
  :class:`~hybrid.elastic.integrators.MultirateSymplectic`. Results agree
  with the numpy backend to round-off (summation order differs;
  tests/test_multirate.py compares forces, contact, trajectories and
  reactions); each is deterministic (no fastmath, no threads).

numba is a dependency because this is what lets an explicit step of the knee
run at about real time on one core; it compiles on first use
(a few seconds) and caches the machine code beside this file. Where numba is
missing, ``backend = "auto"`` falls back to numpy.
"""

from __future__ import annotations

import numpy as np

try:  # pragma: no cover - exercised by whichever is installed
    import numba

    _AVAILABLE = True
except ImportError:  # pragma: no cover
    numba = None
    _AVAILABLE = False

BACKENDS = ("auto", "numpy", "numba")


def available() -> bool:
    """Whether the numba backend can be used here."""
    return _AVAILABLE


def resolve_backend(name: str) -> str:
    """``"numpy"`` or ``"numba"`` for a backend setting (``auto``: numba if installed)."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    if name == "auto":
        return "numba" if _AVAILABLE else "numpy"
    if name == "numba" and not _AVAILABLE:
        raise ValueError("backend 'numba' needs the numba package: pip install numba, or use "
                         "backend = 'numpy'")
    return name


def _centroid(pos, slot_vert, s0, n):
    """The centroid of the vertices of slots ``s0:s0+n`` (one cell's)."""
    cx = 0.0
    cy = 0.0
    cz = 0.0
    for i in range(n):
        v = slot_vert[s0 + i]
        cx += pos[v, 0]
        cy += pos[v, 1]
        cz += pos[v, 2]
    return cx / n, cy / n, cz / n


def _gather_centred(pos, slot_vert, s0, n, loc):
    """``loc[:n]``: the positions of slots ``s0:s0+n`` about their centroid (the
    centred positions give the same volume and a better-conditioned one)."""
    cx, cy, cz = _centroid(pos, slot_vert, s0, n)
    for i in range(n):
        v = slot_vert[s0 + i]
        loc[i, 0] = pos[v, 0] - cx
        loc[i, 1] = pos[v, 1] - cy
        loc[i, 2] = pos[v, 2] - cz


def _gather_relative(pos, slot_vert, s0, n, loc):
    """``loc[:n]``: the positions of slots ``s0:s0+n`` less the first one's (a
    cell's volume and its gradient are the same about any origin; one near
    the cell keeps their products as small as the cell, one pass)."""
    v = slot_vert[s0]
    ox, oy, oz = pos[v, 0], pos[v, 1], pos[v, 2]
    for i in range(n):
        v = slot_vert[s0 + i]
        loc[i, 0] = pos[v, 0] - ox
        loc[i, 1] = pos[v, 1] - oy
        loc[i, 2] = pos[v, 2] - oz


def _volume_gradient(loc, n, quad_local, q0, q1, grad):
    """Six times the volume of a cell whose boundary is rows ``q0:q1`` of
    ``quad_local`` (:func:`local_quads`: pairs of its triangles, corners in
    the cell's own numbering), at the positions ``loc[:n]``; ``grad[:n]`` is set
    to six times ``dV/dx_i``. A pair ``(a, b, c, d)`` is the triangles ``(a, b,
    c)`` and ``(a, c, d)``, whose six volumes sum to ``a . (c x (d - b))``: its
    gradient ``c x e``, ``-a x c``, ``e x a``, ``a x c`` at ``a, b, c, d`` (``e =
    d - b``), three cross products where the two triangles take six."""
    for i in range(n):
        grad[i, 0] = 0.0
        grad[i, 1] = 0.0
        grad[i, 2] = 0.0
    six = 0.0
    for t in range(q0, q1):
        ia = quad_local[t, 0]
        ib = quad_local[t, 1]
        ic = quad_local[t, 2]
        id_ = quad_local[t, 3]
        ax, ay, az = loc[ia, 0], loc[ia, 1], loc[ia, 2]
        cx, cy, cz = loc[ic, 0], loc[ic, 1], loc[ic, 2]
        ex, ey, ez = loc[id_, 0] - loc[ib, 0], loc[id_, 1] - loc[ib, 1], loc[id_, 2] - loc[ib, 2]
        gx = cy * ez - cz * ey  # c x e, at a
        gy = cz * ex - cx * ez
        gz = cx * ey - cy * ex
        hx = ay * cz - az * cy  # a x c, at d (and minus it at b)
        hy = az * cx - ax * cz
        hz = ax * cy - ay * cx
        grad[ia, 0] += gx
        grad[ia, 1] += gy
        grad[ia, 2] += gz
        grad[ib, 0] -= hx
        grad[ib, 1] -= hy
        grad[ib, 2] -= hz
        grad[ic, 0] += ey * az - ez * ay  # e x a
        grad[ic, 1] += ez * ax - ex * az
        grad[ic, 2] += ex * ay - ey * ax
        grad[id_, 0] += hx
        grad[id_, 1] += hy
        grad[id_, 2] += hz
        six += ax * gx + ay * gy + az * gz
    return six


def _cell_forces(pos, cells, slot_vert, cell_adr, cell_nvert, cell_k, slot_rest, rot, iterations,
                 quad_local, quad_adr, cell_kvol, cell_v0, goal_only, force, rot_out, cov_out):
    """Forces of the cells ``cells`` (ids), added to ``force (nvert, 3)``; their
    rotations (warm-started from ``rot``) and covariances into ``rot_out`` and
    ``cov_out`` (all ``(3, 3, ncell)``; ``rot_out`` may be ``rot``). The volume
    term's boundary of cell ``c`` is rows ``quad_adr[c]:quad_adr[c+1]`` of
    ``quad_local``, its triangles paired, in slot-local vertex numbers
    (:func:`local_quads`).

    ``goal_only``: the force is ``sum k Q R0_i`` (the implicit integrator's
    local step) plus the volume term, as in the numpy backend.
    """
    q = np.empty((3, 3))
    a = np.empty((3, 3))
    r = np.empty((3, 3))
    qn = np.empty((3, 3))
    loc = np.empty((32, 3))  # the cell's vertex offsets from its centroid (grown if needed)
    grad = np.empty((32, 3))  # its volume gradient per vertex, times 6
    for c in cells:
        s0 = cell_adr[c]
        n = cell_nvert[c]
        if loc.shape[0] < n:
            loc = np.empty((n, 3))
            grad = np.empty((n, 3))
        _gather_centred(pos, slot_vert, s0, n, loc)
        for i in range(3):
            for j in range(3):
                a[i, j] = 0.0
                q[i, j] = rot[i, j, c]
        for i in range(n):
            rx = loc[i, 0]
            ry = loc[i, 1]
            rz = loc[i, 2]
            for j in range(3):
                w = slot_rest[s0 + i, j]
                a[0, j] += rx * w
                a[1, j] += ry * w
                a[2, j] += rz * w
        scale = 0.0
        for i in range(3):
            for j in range(3):
                scale += abs(a[i, j])
        scale = 1e-12 * scale + 1e-300
        for _ in range(iterations):
            # gradient g = sum_j Q_j x A_j and M = A Q^T
            g0 = 0.0
            g1 = 0.0
            g2 = 0.0
            for j in range(3):
                g0 += q[1, j] * a[2, j] - q[2, j] * a[1, j]
                g1 += q[2, j] * a[0, j] - q[0, j] * a[2, j]
                g2 += q[0, j] * a[1, j] - q[1, j] * a[0, j]
            for i in range(3):
                for j in range(3):
                    r[i, j] = a[i, 0] * q[j, 0] + a[i, 1] * q[j, 1] + a[i, 2] * q[j, 2]
            tr = r[0, 0] + r[1, 1] + r[2, 2]
            ha = tr - r[0, 0]
            hb = tr - r[1, 1]
            hc = tr - r[2, 2]
            hd = -0.5 * (r[0, 1] + r[1, 0])
            he = -0.5 * (r[0, 2] + r[2, 0])
            hf = -0.5 * (r[1, 2] + r[2, 1])
            c00 = hb * hc - hf * hf
            c01 = he * hf - hd * hc
            c02 = hd * hf - hb * he
            c11 = ha * hc - he * he
            c12 = hd * he - ha * hf
            c22 = ha * hb - hd * hd
            det = ha * c00 + hd * c01 + he * c02
            if ha > scale and c22 > scale * scale and det > scale ** 3:
                inv = 1.0 / det
                w0 = (c00 * g0 + c01 * g1 + c02 * g2) * inv
                w1 = (c01 * g0 + c11 * g1 + c12 * g2) * inv
                w2 = (c02 * g0 + c12 * g1 + c22 * g2) * inv
            else:
                inv = 1.0 / (abs(tr) + scale)
                w0 = g0 * inv
                w1 = g1 * inv
                w2 = g2 * inv
            theta = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
            if theta > 0.0:
                x0 = w0 / theta
                x1 = w1 / theta
                x2 = w2 / theta
            else:
                x0 = w0
                x1 = w1
                x2 = w2
            co = np.cos(theta)
            si = np.sin(theta)
            oc = 1.0 - co
            r[0, 0] = oc * x0 * x0 + co
            r[1, 1] = oc * x1 * x1 + co
            r[2, 2] = oc * x2 * x2 + co
            r[0, 1] = oc * x0 * x1 - si * x2
            r[1, 0] = oc * x1 * x0 + si * x2
            r[0, 2] = oc * x0 * x2 + si * x1
            r[2, 0] = oc * x2 * x0 - si * x1
            r[1, 2] = oc * x1 * x2 - si * x0
            r[2, 1] = oc * x2 * x1 + si * x0
            for i in range(3):
                for j in range(3):
                    qn[i, j] = r[i, 0] * q[0, j] + r[i, 1] * q[1, j] + r[i, 2] * q[2, j]
            q[:, :] = qn
        for i in range(3):
            for j in range(3):
                rot_out[i, j, c] = q[i, j]
                cov_out[i, j, c] = a[i, j]
        # the volume term: dV/dx_i = (1/6) sum over the triangles at i of the cross
        # product of the other two corners (centred positions: the same volume)
        kv = cell_kvol[c]
        coef = 0.0
        if kv > 0.0:
            six = _volume_gradient(loc, n, quad_local, quad_adr[c], quad_adr[c + 1], grad)
            coef = -kv * (six / 6.0 - cell_v0[c]) / 6.0
        k = cell_k[c]
        for i in range(n):
            s = s0 + i
            v = slot_vert[s]
            p0 = slot_rest[s, 0]
            p1 = slot_rest[s, 1]
            p2 = slot_rest[s, 2]
            f0 = q[0, 0] * p0 + q[0, 1] * p1 + q[0, 2] * p2
            f1 = q[1, 0] * p0 + q[1, 1] * p1 + q[1, 2] * p2
            f2 = q[2, 0] * p0 + q[2, 1] * p1 + q[2, 2] * p2
            if not goal_only:
                f0 -= loc[i, 0]
                f1 -= loc[i, 1]
                f2 -= loc[i, 2]
            f0 *= k
            f1 *= k
            f2 *= k
            if kv > 0.0:
                f0 += coef * grad[i, 0]
                f1 += coef * grad[i, 1]
                f2 += coef * grad[i, 2]
            force[v, 0] += f0
            force[v, 1] += f1
            force[v, 2] += f2


def local_triangles(model) -> tuple[np.ndarray, np.ndarray]:
    """``(tri_local (ntri, 3), tri_adr (ncell + 1,))``: every cell's boundary
    triangles (``model.tri_vert``) in the cell's own slot numbering (int8
    where that fits), and where
    each cell's rows start (triangles are stored cell by cell)."""
    tri_adr = np.searchsorted(model.tri_cell, np.arange(model.ncell + 1))
    # a (cell, vertex) pair names one slot (no cell repeats a vertex)
    slot_key = model.slot_cell * model.nvert + model.slot_vert
    order = np.argsort(slot_key)
    tri_key = model.tri_cell[:, None] * model.nvert + model.tri_vert
    slot = order[np.searchsorted(slot_key[order], tri_key)]
    local = slot - model.cell_adr[model.tri_cell][:, None]
    # small numbers (a cell has a few dozen vertices at most): one byte each
    # where they fit keeps the sweeps' reads in fewer cache lines
    small = np.int8 if local.max(initial=0) < 128 else np.int32
    return np.ascontiguousarray(local, small), tri_adr


def local_quads(model) -> tuple[np.ndarray, np.ndarray]:
    """``(quad_local (nquad, 4), quad_adr (ncell + 1,))``: every cell's boundary
    triangles (:func:`local_triangles`) paired, what the compiled volume
    gradient reads (:func:`_volume_gradient`: three cross products a pair
    where its two triangles take six). A row ``(a, b, c, d)`` is the
    triangles ``(a, b, c)`` and ``(a, c, d)``, two that share the edge ``a-c``
    (crossed the other way by the second: a closed, oriented surface); a
    triangle left without a partner is the row ``(a, b, c, c)``, the same
    sum. Paired greedily, in row order (each triangle with the first later
    one it shares an edge with); cells whose triangles read alike share one
    pairing, found once (the lattice's cells are a few patterns)."""
    tri_local, tri_adr = local_triangles(model)
    patterns: dict = {}
    rows, counts = [], np.zeros(model.ncell, np.int64)
    for c in range(model.ncell):  # setup: a dictionary look-up per cell
        block = tri_local[tri_adr[c]:tri_adr[c + 1]]
        key = block.tobytes()
        if key not in patterns:
            patterns[key] = _pair_triangles(block)
        rows.append(patterns[key])
        counts[c] = len(patterns[key])
    quad_adr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    quads = np.concatenate(rows) if rows else np.zeros((0, 4), np.int64)
    return np.ascontiguousarray(quads, tri_local.dtype), quad_adr


def _pair_triangles(tris: np.ndarray) -> np.ndarray:
    """``(nquad, 4)``: the triangles ``tris (m, 3)`` paired (:func:`local_quads`)."""
    tris = [tuple(int(v) for v in t) for t in tris]
    used = [False] * len(tris)
    out = []
    for i, t in enumerate(tris):  # a cell's dozen triangles
        if used[i]:
            continue
        used[i] = True
        for j in range(i + 1, len(tris)):
            if used[j]:
                continue
            u = tris[j]
            # an edge p -> q of t that u crosses q -> p: t as (a, b, c) with
            # c -> a that edge, u as (a, c, d)
            for r in range(3):
                a, b, c = t[r], t[(r + 1) % 3], t[(r + 2) % 3]
                if (a, c) in ((u[0], u[1]), (u[1], u[2]), (u[2], u[0])):
                    k = (u.index(c) + 1) % 3
                    out.append((a, b, c, u[k]))
                    used[j] = True
                    break
            if used[j]:
                break
        else:
            out.append((t[0], t[1], t[2], t[2]))
    return np.array(out, np.int64).reshape(-1, 4)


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


def _slot_forces(pos, slots, slot_vert, slot_cell, cell_adr, cell_nvert, slot_k, slot_rest, rot,
                 out):
    """:class:`~hybrid.elastic.forces.SlotForces` compiled: ``out[i]`` the
    force ``k (Q R0 - r)`` on slot ``slots[i]``'s vertex (its cell's centroid
    found once for a run of slots of one cell)."""
    last = -1
    cx = cy = cz = 0.0
    for i in range(slots.shape[0]):
        s = slots[i]
        c = slot_cell[s]
        if c != last:
            last = c
            cx, cy, cz = _centroid(pos, slot_vert, cell_adr[c], cell_nvert[c])
        v = slot_vert[s]
        r0, r1, r2 = slot_rest[s, 0], slot_rest[s, 1], slot_rest[s, 2]
        k = slot_k[s]
        out[i, 0] = k * (rot[0, 0, c] * r0 + rot[0, 1, c] * r1 + rot[0, 2, c] * r2
                         - (pos[v, 0] - cx))
        out[i, 1] = k * (rot[1, 0, c] * r0 + rot[1, 1, c] * r1 + rot[1, 2, c] * r2
                         - (pos[v, 1] - cy))
        out[i, 2] = k * (rot[2, 0, c] * r0 + rot[2, 1, c] * r1 + rot[2, 2, c] * r2
                         - (pos[v, 2] - cz))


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


def _body_resultants(body, x, load, out):
    """:func:`hybrid.elastic.geometry.body_resultants` compiled, into the zeroed
    ``out (nbody, 6)``."""
    for i in range(body.shape[0]):
        b = body[i]
        f0, f1, f2 = load[i, 0], load[i, 1], load[i, 2]
        out[b, 0] += f0
        out[b, 1] += f1
        out[b, 2] += f2
        out[b, 3] += x[i, 1] * f2 - x[i, 2] * f1
        out[b, 4] += x[i, 2] * f0 - x[i, 0] * f2
        out[b, 5] += x[i, 0] * f1 - x[i, 1] * f0


def _lu_solve(l_ptr, l_idx, l_val, u_ptr, u_idx, u_diag, u_val, perm_r, perm_c, b, work, out):
    """``out = A^-1 b`` for ``b (n, 3)`` from SuperLU's factors ``Pr A Pc = L
    U`` (``L`` unit lower without its diagonal, ``U`` upper without its
    diagonal ``u_diag``, both CSC): ``work = Pr b``, a forward substitution
    through ``L``, a backward one through ``U``, ``out = Pc`` of it. What
    ``scipy.sparse.linalg.splu(...).solve`` does, without its per-call
    overhead (the implicit step solves once an iteration)."""
    n = b.shape[0]
    for i in range(n):
        r = perm_r[i]
        work[r, 0] = b[i, 0]
        work[r, 1] = b[i, 1]
        work[r, 2] = b[i, 2]
    for j in range(n):  # L z = y, column by column
        z0, z1, z2 = work[j, 0], work[j, 1], work[j, 2]
        for p in range(l_ptr[j], l_ptr[j + 1]):
            i, a = l_idx[p], l_val[p]
            work[i, 0] -= a * z0
            work[i, 1] -= a * z1
            work[i, 2] -= a * z2
    for j in range(n - 1, -1, -1):  # U w = z, from the last column
        inv = 1.0 / u_diag[j]
        w0, w1, w2 = work[j, 0] * inv, work[j, 1] * inv, work[j, 2] * inv
        work[j, 0], work[j, 1], work[j, 2] = w0, w1, w2
        for p in range(u_ptr[j], u_ptr[j + 1]):
            i, a = u_idx[p], u_val[p]
            work[i, 0] -= a * w0
            work[i, 1] -= a * w1
            work[i, 2] -= a * w2
    for i in range(n):
        c = perm_c[i]
        out[i, 0] = work[c, 0]
        out[i, 1] = work[c, 1]
        out[i, 2] = work[c, 2]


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


def _multirate_step(pos, vel, rot, cov, force, inv_mass, gravity, ext_force, damping,
                    damping_vel, h,
                    substeps, iterations, slot_vert, cell_adr, cell_nvert, cell_k, slot_rest,
                    quad_local, quad_adr, cell_kvol, cell_v0, soft_cell_ids, stiff_cell_ids, stiff_verts,
                    drift_verts, kin, kin_row, kin_end, kin_vel,
                    sa_ids, sa_adr, sa_vert, sa_k, fa_ids, fa_adr, fa_vert, fa_k, target, tvel,
                    sc_ids, sc_verts, sc_k, fc_ids, fc_verts, fc_k, c_point, c_axis, c_radius,
                    c_half, anchor_out, contact_out):
    """One step of :class:`~hybrid.elastic.integrators.MultirateSymplectic`, in place on
    the whole model's ``pos``/``vel (nvert, 3)``, ``rot``/``cov (3, 3, ncell)``.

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
    nv = pos.shape[0]
    force[:] = 0.0
    # 1. kick by the soft part
    _cell_forces_jit(pos, soft_cell_ids, slot_vert, cell_adr, cell_nvert, cell_k, slot_rest, rot,
                     iterations, quad_local, quad_adr, cell_kvol, cell_v0, False, force, rot, cov)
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
        _cell_forces_jit(pos, stiff_cell_ids, slot_vert, cell_adr, cell_nvert, cell_k, slot_rest,
                         rot, iterations if i == 0 else 1, quad_local, quad_adr, cell_kvol, cell_v0,
                         False, stiff_force, rot, cov)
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


def _worst_step_ratio2(pos, old, slot_vert, cell_adr, cell_nvert, vert_cell0, inv_size2):
    """The largest squared step of a vertex against its first cell's mean step,
    over the cell size squared (:func:`hybrid.elastic.diagnostics.check_step`'s
    runaway measure); NaN if any is NaN."""
    worst = 0.0
    for v in range(pos.shape[0]):
        c = vert_cell0[v]
        m0 = 0.0
        m1 = 0.0
        m2 = 0.0
        if c >= 0:
            n = cell_nvert[c]
            for s in range(cell_adr[c], cell_adr[c] + n):
                u = slot_vert[s]
                m0 += pos[u, 0] - old[u, 0]
                m1 += pos[u, 1] - old[u, 1]
                m2 += pos[u, 2] - old[u, 2]
            m0 /= n
            m1 /= n
            m2 /= n
        d0 = pos[v, 0] - old[v, 0] - m0
        d1 = pos[v, 1] - old[v, 1] - m1
        d2 = pos[v, 2] - old[v, 2] - m2
        r = (d0 * d0 + d1 * d1 + d2 * d2) * inv_size2[v]
        if not r <= worst:  # a NaN sticks
            worst = r
            if r != r:
                return r
    return worst


def _project_volumes(pos, inv_mass, cells, slot_vert, cell_adr, cell_nvert, quad_local, quad_adr,
                     v0, tol, iterations, impulse, omega, relax_below):
    """Gauss-Seidel projection of the volume constraints ``V_c(x) = v0[j]`` of the
    cells ``cells[j]``, in that order (:class:`hybrid.elastic.volume.VolumeConstraint`
    orders them by colour, so this is its numpy sweep to round-off). Each
    cell: ``dl = -(V - V0) / sum_i w_i |g_i|^2``, ``x_i += w_i g_i dl``
    (``g_i = dV/dx_i``, ``w_i = inv_mass[v]``, 0 on kinematic vertices);
    ``impulse[v] += g_i dl`` on every vertex (m times the displacement on free
    ones, the reaction on kinematic ones). A cell within ``tol`` of its volume
    (relative) is left as it is (and not looked at again until one of its
    vertices moves), and once a sweep leaves every cell so the rest are
    skipped (they would change nothing). ``omega``: the over-relaxation, ``dl`` times
    it (1: plain Gauss-Seidel), for cells within ``relax_below`` of their
    volume (relative; the others plain)."""
    nmax = 1
    for j in range(cells.shape[0]):
        nmax = max(nmax, cell_nvert[cells[j]])
    loc = np.empty((nmax, 3))  # the cell's vertices about its centroid
    grad = np.empty((nmax, 3))  # six times dV/dx_i
    w = np.empty(nmax)
    # with tol: when each vertex last moved and each cell was last found within
    # tol (a count of the updates): a cell none of whose vertices moved since
    # needs no second look
    clock = 0
    moved_at = np.zeros(pos.shape[0] if tol > 0.0 else 0, np.int64)  # (read only with tol)
    checked_at = np.full(cells.shape[0] if tol > 0.0 else 0, -1, np.int64)
    for _ in range(iterations):
        moved = False
        for j in range(cells.shape[0]):
            c = cells[j]
            s0 = cell_adr[c]
            n = cell_nvert[c]
            if tol > 0.0 and checked_at[j] >= 0:
                latest = 0
                for i in range(n):
                    latest = max(latest, moved_at[slot_vert[s0 + i]])
                if latest <= checked_at[j]:
                    continue
            _gather_relative(pos, slot_vert, s0, n, loc)
            if tol > 0.0:  # the volume alone first: a cell within tol needs no update
                six = 0.0
                for t in range(quad_adr[c], quad_adr[c + 1]):  # a . (c x (d - b)) a pair
                    a0, a2 = quad_local[t, 0], quad_local[t, 2]
                    a1, a3 = quad_local[t, 1], quad_local[t, 3]
                    ex = loc[a3, 0] - loc[a1, 0]
                    ey = loc[a3, 1] - loc[a1, 1]
                    ez = loc[a3, 2] - loc[a1, 2]
                    six += (loc[a0, 0] * (loc[a2, 1] * ez - loc[a2, 2] * ey)
                            + loc[a0, 1] * (loc[a2, 2] * ex - loc[a2, 0] * ez)
                            + loc[a0, 2] * (loc[a2, 0] * ey - loc[a2, 1] * ex))
                if abs(six / 6.0 - v0[j]) <= tol * v0[j]:
                    checked_at[j] = clock
                    continue
            for i in range(n):
                w[i] = inv_mass[slot_vert[s0 + i]]
            six = _volume_gradient(loc, n, quad_local, quad_adr[c], quad_adr[c + 1], grad)
            denom = 0.0
            for i in range(n):
                denom += w[i] * (grad[i, 0] * grad[i, 0] + grad[i, 1] * grad[i, 1]
                                 + grad[i, 2] * grad[i, 2])
            if not denom > 0.0:
                continue
            # g = grad / 6, so dl = -C / (sum w |grad|^2 / 36) and g dl = grad * 6 * (-C) / denom
            off = six / 6.0 - v0[j]
            w_c = omega if abs(off) < relax_below * v0[j] else 1.0
            dl6 = -6.0 * w_c * off / denom
            moved = True
            clock += 1
            for i in range(n):
                v = slot_vert[s0 + i]
                wi = w[i]
                if tol > 0.0 and wi != 0.0:
                    moved_at[v] = clock
                g0, g1, g2 = grad[i, 0] * dl6, grad[i, 1] * dl6, grad[i, 2] * dl6
                pos[v, 0] += wi * g0
                pos[v, 1] += wi * g1
                pos[v, 2] += wi * g2
                impulse[v, 0] += g0
                impulse[v, 1] += g1
                impulse[v, 2] += g2
        if not moved:  # every cell within tol: the sweeps left would change nothing
            break


def _triangle_frame(pos, ia, ib, ic):
    """Triangle ``(ia, ib, ic)`` for point projections: its edges ``e1 = b - a``,
    ``e2 = c - a``, unit normal ``n`` (``nn``: the normal's length before, 0
    for a degenerate one) and the Gram terms ``d00, d01, d11, den`` of the
    barycentric solve, as one tuple."""
    e1x, e1y, e1z = pos[ib, 0] - pos[ia, 0], pos[ib, 1] - pos[ia, 1], pos[ib, 2] - pos[ia, 2]
    e2x, e2y, e2z = pos[ic, 0] - pos[ia, 0], pos[ic, 1] - pos[ia, 1], pos[ic, 2] - pos[ia, 2]
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    if nn > 0.0:
        nx /= nn
        ny /= nn
        nz /= nn
    d00 = e1x * e1x + e1y * e1y + e1z * e1z
    d01 = e1x * e2x + e1y * e2y + e1z * e2z
    d11 = e2x * e2x + e2y * e2y + e2z * e2z
    return (e1x, e1y, e1z, e2x, e2y, e2z, nx, ny, nz, nn, d00, d01, d11, d00 * d11 - d01 * d01)


def _on_triangle(rx, ry, rz, f):
    """``(s, wa, wb, wc)``: the signed distance along the unit normal of a point
    at ``r`` from the triangle's first corner and its projection's barycentric
    weights (``f``: :func:`_triangle_frame`)."""
    e1x, e1y, e1z, e2x, e2y, e2z, nx, ny, nz, _, d00, d01, d11, den = f
    s = rx * nx + ry * ny + rz * nz
    qx, qy, qz = rx - s * nx, ry - s * ny, rz - s * nz
    d20 = qx * e1x + qy * e1y + qz * e1z
    d21 = qx * e2x + qy * e2y + qz * e2z
    wb = (d11 * d20 - d01 * d21) / den
    wc = (d00 * d21 - d01 * d20) / den
    return s, 1.0 - wb - wc, wb, wc


def _edge_lengths(f):
    """``(l_a, l_b, l_c)``: the lengths of the edges opposite each corner of the
    triangle whose :func:`_triangle_frame` is ``f``."""
    return (np.sqrt((f[3] - f[0]) ** 2 + (f[4] - f[1]) ** 2 + (f[5] - f[2]) ** 2),
            np.sqrt(f[3] ** 2 + f[4] ** 2 + f[5] ** 2),
            np.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2))


def _near_triangle(rx, ry, rz, f, lengths, reach_out, reach_in, face_tol, edge_tol):
    """Whether a point at ``r`` from the triangle's first corner lies ``-reach_in
    < s < reach_out`` off it with its projection inside the face grown by
    ``face_tol`` (barycentric) or less than ``edge_tol`` m outside that
    (``w_i >= -face_tol - edge_tol / h_i``, ``h_i = 2 A / l_i`` the height
    onto the edge opposite corner ``i``; ``f``: :func:`_triangle_frame`,
    ``lengths``: :func:`_edge_lengths`)."""
    s, wa, wb, wc = _on_triangle(rx, ry, rz, f)
    nn = f[9]
    return (s < reach_out and s > -reach_in and (wa + face_tol) * nn >= -edge_tol * lengths[0]
            and (wb + face_tol) * nn >= -edge_tol * lengths[1]
            and (wc + face_tol) * nn >= -edge_tol * lengths[2])


def _near_among(pos, pair_v, pair_t, tris, reach_out, reach_in, face_tol, edge_tol):
    """``(npair,)`` bool: which of the pairs (vertex ``pair_v``, triangle
    ``tris[pair_t]``) are near (:func:`_near_triangle`; a degenerate triangle
    is not): the fine list :meth:`hybrid.elastic.contact.TissueContact.begin`
    cuts from its coarse one."""
    out = np.zeros(pair_v.shape[0], np.bool_)
    for p in range(pair_v.shape[0]):
        v, t = pair_v[p], pair_t[p]
        ia, ib, ic = tris[t, 0], tris[t, 1], tris[t, 2]
        frame = _triangle_frame(pos, ia, ib, ic)
        if frame[9] > 0.0:
            out[p] = _near_triangle(pos[v, 0] - pos[ia, 0], pos[v, 1] - pos[ia, 1],
                                    pos[v, 2] - pos[ia, 2], frame, _edge_lengths(frame),
                                    reach_out, reach_in, face_tol, edge_tol)
    return out


def _near_contacts(pos, verts, tris, reach_out, reach_in, excl_adr, excl_tri, excl_mask,
                   face_tol, edge_tol):
    """:class:`hybrid.elastic.contact.TissueContact`'s broad and near phase in one
    pass (sort and sweep): the candidates ``verts`` sorted along the axis on
    which they spread most (the limb's), each triangle's box grown by the
    reach cut out of that order by two binary searches and its candidates
    tested against the box's other two sides; of those, the pairs kept that
    are near (:func:`_near_triangle`) and whose triangle is not among the candidate's
    excluded ones (``excl_tri[excl_adr[i]:excl_adr[i + 1]]``, sorted; or, where
    ``excl_mask`` (``(ntri, ceil(ncand / 8))`` bits, little-endian, as
    :func:`numpy.packbits`) is not empty, where its bit is set: one read).
    Returns the pairs' ``(cand, tri)`` sorted (the numpy reference finds the
    same)."""
    nv = verts.shape[0]
    ntri = tris.shape[0]
    if nv == 0 or ntri == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    ax, spread = 0, -1.0
    for d in range(3):
        lo, hi = np.inf, -np.inf
        for i in range(nv):
            lo, hi = min(lo, pos[verts[i], d]), max(hi, pos[verts[i], d])
        if hi - lo > spread:
            ax, spread = d, hi - lo
    o1, o2 = (ax + 1) % 3, (ax + 2) % 3
    along = np.empty(nv)
    for i in range(nv):
        along[i] = pos[verts[i], ax]
    order = np.argsort(along)
    s_key = along[order]
    s1, s2 = np.empty(nv), np.empty(nv)  # the other two coordinates, in sorted order
    for j in range(nv):
        s1[j], s2[j] = pos[verts[order[j]], o1], pos[verts[order[j]], o2]
    reach = max(reach_out, reach_in)
    dense = excl_mask.shape[0] > 0
    keys = []
    hit = np.empty(nv, np.int64)
    for t in range(ntri):
        ia, ib, ic = tris[t, 0], tris[t, 1], tris[t, 2]
        frame = _triangle_frame(pos, ia, ib, ic)
        if not frame[9] > 0.0:
            continue
        lengths = _edge_lengths(frame)
        a0 = min(pos[ia, ax], min(pos[ib, ax], pos[ic, ax])) - reach
        a1 = max(pos[ia, ax], max(pos[ib, ax], pos[ic, ax])) + reach
        p0 = min(pos[ia, o1], min(pos[ib, o1], pos[ic, o1])) - reach
        p1 = max(pos[ia, o1], max(pos[ib, o1], pos[ic, o1])) + reach
        q0 = min(pos[ia, o2], min(pos[ib, o2], pos[ic, o2])) - reach
        q1 = max(pos[ia, o2], max(pos[ib, o2], pos[ic, o2])) + reach
        n = 0  # the slab's candidates inside the box, compacted without a branch
        for j in range(np.searchsorted(s_key, a0), np.searchsorted(s_key, a1, side="right")):
            hit[n] = j
            n += (p0 <= s1[j]) & (s1[j] <= p1) & (q0 <= s2[j]) & (s2[j] <= q1)
        for m in range(n):
            i = order[hit[m]]
            if dense:  # most of a box's candidates are the triangle's own neighbours
                if (excl_mask[t, i >> 3] >> (i & 7)) & 1:
                    continue
            else:
                lo_e, hi_e = excl_adr[i], excl_adr[i + 1]
                while lo_e < hi_e:  # binary search of the candidate's row
                    mid = (lo_e + hi_e) // 2
                    if excl_tri[mid] < t:
                        lo_e = mid + 1
                    else:
                        hi_e = mid
                if lo_e < excl_adr[i + 1] and excl_tri[lo_e] == t:
                    continue
            v = verts[i]
            if _near_triangle(pos[v, 0] - pos[ia, 0], pos[v, 1] - pos[ia, 1],
                              pos[v, 2] - pos[ia, 2], frame, lengths, reach_out, reach_in,
                              face_tol, edge_tol):
                keys.append(i * ntri + t)
    out = np.empty(len(keys), np.int64)
    for k in range(len(keys)):
        out[k] = keys[k]
    out.sort()
    return out // ntri, out % ntri


def _slab_move2(pos, v, ref, i, u, b):
    """How far vertex ``v`` moved from ``ref[i]`` besides its slab ``b``'s mean
    move ``u[b]``, squared."""
    return ((pos[v, 0] - ref[i, 0] - u[b, 0]) ** 2 + (pos[v, 1] - ref[i, 1] - u[b, 1]) ** 2
            + (pos[v, 2] - ref[i, 2] - u[b, 2]) ** 2)


def _moved_beyond(pos, idx, ref, block, cand, tri_adr, tri_corner, allow):
    """Whether the surface vertices ``idx`` may have moved, since ``ref`` (their
    places then), enough for a pair left out of a list to have come near
    (:meth:`hybrid.elastic.contact.TissueContact.begin`): per slab ``b``
    (``block``, one per vertex) the mean move ``u_b`` of its vertices, the
    most its candidates (``cand``) and the corners of its triangles
    (``tri_corner[tri_adr[b]:tri_adr[b + 1]]``, into ``idx``) moved besides,
    ``D_b`` and ``T_b``; a candidate of slab ``a`` and a corner of slab ``b``
    have come nearer by at most ``D_a + T_b + |u_a - u_b|``, which must stay
    below ``allow[a, b]``."""
    nb = allow.shape[0]
    u = np.zeros((nb, 3))
    n = np.zeros(nb)
    for i in range(idx.shape[0]):
        b, v = block[i], idx[i]
        n[b] += 1.0
        for d in range(3):
            u[b, d] += pos[v, d] - ref[i, d]
    for b in range(nb):
        if n[b] > 0.0:
            for d in range(3):
                u[b, d] /= n[b]
    dv = np.full(nb, -np.inf)
    for i in range(idx.shape[0]):
        if cand[i]:
            b = block[i]
            dv[b] = max(dv[b], _slab_move2(pos, idx[i], ref, i, u, b))
    dt = np.full(nb, -np.inf)
    for b in range(nb):
        for k in range(tri_adr[b], tri_adr[b + 1]):
            i = tri_corner[k]
            dt[b] = max(dt[b], _slab_move2(pos, idx[i], ref, i, u, b))
    for b in range(nb):  # the largest moves, from their squares
        dv[b] = np.sqrt(dv[b]) if dv[b] >= 0.0 else -np.inf
        dt[b] = np.sqrt(dt[b]) if dt[b] >= 0.0 else -np.inf
    for a in range(nb):
        if dv[a] == -np.inf:
            continue
        for b in range(nb):
            if dt[b] == -np.inf:
                continue
            du = np.sqrt((u[a, 0] - u[b, 0]) ** 2 + (u[a, 1] - u[b, 1]) ** 2
                         + (u[a, 2] - u[b, 2]) ** 2)
            if not (dv[a] + dt[b] + du) * (1.0 + 1e-9) < allow[a, b]:
                return True
    return False


def _slab_allowance(surface, block, cand, tri_adr, tri_corner, tris, slack, reach, face_tol,
                    allow):
    """``allow (nslab, nslab)``: :meth:`hybrid.elastic.contact.TissueContact._allowance`
    (``slack``, or the gap between the candidates' box of slab ``a`` and its
    triangles' corners' box of slab ``b`` less ``reach`` plus ``face_tol``
    times the longest edge of ``tris`` (corners into ``surface``), whichever
    is more)."""
    edge2 = 0.0
    for t in range(tris.shape[0]):
        for e in range(3):
            i, j = tris[t, e], tris[t, (e + 1) % 3]
            edge2 = max(edge2, (surface[i, 0] - surface[j, 0]) ** 2
                        + (surface[i, 1] - surface[j, 1]) ** 2
                        + (surface[i, 2] - surface[j, 2]) ** 2)
    reach += face_tol * np.sqrt(edge2)
    nb = allow.shape[0]
    lo_c = np.full((nb, 3), np.inf)
    hi_c = np.full((nb, 3), -np.inf)
    lo_t = np.full((nb, 3), np.inf)
    hi_t = np.full((nb, 3), -np.inf)
    for i in range(surface.shape[0]):
        if cand[i]:
            b = block[i]
            for d in range(3):
                lo_c[b, d] = min(lo_c[b, d], surface[i, d])
                hi_c[b, d] = max(hi_c[b, d], surface[i, d])
    for b in range(nb):
        for k in range(tri_adr[b], tri_adr[b + 1]):
            i = tri_corner[k]
            for d in range(3):
                lo_t[b, d] = min(lo_t[b, d], surface[i, d])
                hi_t[b, d] = max(hi_t[b, d], surface[i, d])
    for a in range(nb):
        for b in range(nb):
            g2 = 0.0
            for d in range(3):
                g = max(0.0, max(lo_c[a, d] - hi_t[b, d], lo_t[b, d] - hi_c[a, d]))
                if g < np.inf:  # an empty slab's box: no gap (the check passes it over)
                    g2 += g * g
            allow[a, b] = max(slack, np.sqrt(g2) - reach)


def _project_contacts(pos, inv_mass, pair_v, pair_t, tris, distance, depth, face_tol,
                      max_push, compliance, count, scratch, impulse, stat):
    """One Jacobi sweep of :class:`hybrid.elastic.contact.TissueContact`'s
    constraints over the pairs ``(pair_v, tris[pair_t])`` (the same formulas and
    order of sums as its numpy reference): a pair violates where its vertex
    lies ``-depth < s < distance`` off the triangle with its projection
    inside the face, each barycentric weight ``>= -face_tol``; each violating pair's ``dl`` from
    the sweep's start positions, divided by the most pairs one of its free
    vertices is in, its step's total ``lam`` held to ``max_push / denom`` (the
    gap it opens, m), then applied; XPBD with ``compliance`` (``1 / (k h^2)``, per
    unit inverse mass), the pairs' multipliers accumulated in ``scratch[:, 7]``
    (zero at a step's first sweep). ``count (nvert,)`` zero on entry and exit,
    ``scratch (npair, 8)``; ``stat`` = (pairs violating, deepest ``-s``)."""
    npair = pair_v.shape[0]
    for i in range(npair):
        scratch[i, 0] = 0.0  # dl (0: not violating)
        v = pair_v[i]
        ia, ib, ic = tris[pair_t[i], 0], tris[pair_t[i], 1], tris[pair_t[i], 2]
        frame = _triangle_frame(pos, ia, ib, ic)
        s, wa, wb, wc = _on_triangle(pos[v, 0] - pos[ia, 0], pos[v, 1] - pos[ia, 1],
                                     pos[v, 2] - pos[ia, 2], frame)
        if not (frame[9] > 0.0 and s < distance and s > -depth and wa >= -face_tol
                and wb >= -face_tol and wc >= -face_tol):
            continue
        nx, ny, nz = frame[6], frame[7], frame[8]
        denom = (inv_mass[v] + wa * wa * inv_mass[ia] + wb * wb * inv_mass[ib]
                 + wc * wc * inv_mass[ic])
        if not denom > 0.0:
            continue
        alpha = compliance * denom  # k per pair: m_eff (w h)^2 ... see TissueContact
        scratch[i, 0] = (-(s - distance) - alpha * scratch[i, 7]) / (denom + alpha)
        scratch[i, 1], scratch[i, 2], scratch[i, 3] = nx, ny, nz
        scratch[i, 4], scratch[i, 5], scratch[i, 6] = wa, wb, wc
        for u in (v, ia, ib, ic):
            if inv_mass[u] > 0.0:
                count[u] += 1
        stat[0] += 1.0
        if -s > stat[1]:
            stat[1] = -s
    for i in range(npair):
        if scratch[i, 0] == 0.0:
            continue
        v = pair_v[i]
        ends = (v, tris[pair_t[i], 0], tris[pair_t[i], 1], tris[pair_t[i], 2])
        most = 0
        for u in ends:
            if inv_mass[u] > 0.0 and count[u] > most:
                most = count[u]
        ia, ib, ic = ends[1], ends[2], ends[3]
        wa, wb, wc = scratch[i, 4], scratch[i, 5], scratch[i, 6]
        denom = (inv_mass[v] + wa * wa * inv_mass[ia] + wb * wb * inv_mass[ib]
                 + wc * wc * inv_mass[ic])
        dl = min(scratch[i, 0] / most, max(max_push / denom - scratch[i, 7], 0.0))
        scratch[i, 7] += dl
        for k in range(4):
            u = ends[k]
            g = dl if k == 0 else -scratch[i, 3 + k] * dl
            for d in range(3):
                gd = g * scratch[i, 1 + d]
                pos[u, d] += inv_mass[u] * gd
                impulse[u, d] += gd
    for i in range(npair):
        if scratch[i, 0] != 0.0:
            count[pair_v[i]] = 0
            for k in range(3):
                count[tris[pair_t[i], k]] = 0


def _to_field(pos, v, pose, f, y):
    """``y (3,)``: vertex ``v``'s position in field ``f``'s frame, ``R^T x + t``
    (:meth:`hybrid.elastic.contact.FieldContact.local`)."""
    for d in range(3):
        y[d] = (pos[v, 0] * pose[f, 0, d] + pos[v, 1] * pose[f, 1, d]
                + pos[v, 2] * pose[f, 2, d] + pose[f, 3, d])


def _field_sample(values, off, shape, grid, y0, y1, y2, out):
    """Trilinear ``phi`` and its gradient (``out[0:4]``) of the packed field at
    ``offset off`` (``shape (3,)``, ``grid`` origin and spacing) at ``y`` (its
    frame; clamped to the grid): :meth:`hybrid.elastic.distance.DistanceField.sample`."""
    h = grid[3]
    fx, fy, fz = (y0 - grid[0]) / h, (y1 - grid[1]) / h, (y2 - grid[2]) / h
    i = min(max(int(np.floor(fx)), 0), shape[0] - 2)
    j = min(max(int(np.floor(fy)), 0), shape[1] - 2)
    k = min(max(int(np.floor(fz)), 0), shape[2] - 2)
    x = min(max(fx - i, 0.0), 1.0)
    y = min(max(fy - j, 0.0), 1.0)
    z = min(max(fz - k, 0.0), 1.0)
    ny, nz = shape[1], shape[2]
    base = off + (i * ny + j) * nz + k
    c000, c001 = values[base], values[base + 1]
    c010, c011 = values[base + nz], values[base + nz + 1]
    c100, c101 = values[base + ny * nz], values[base + ny * nz + 1]
    c110, c111 = values[base + ny * nz + nz], values[base + ny * nz + nz + 1]
    # along x first, then y, then z (the numpy reference's order)
    c00 = c000 * (1 - x) + c100 * x
    c01 = c001 * (1 - x) + c101 * x
    c10 = c010 * (1 - x) + c110 * x
    c11 = c011 * (1 - x) + c111 * x
    c0 = c00 * (1 - y) + c10 * y
    c1 = c01 * (1 - y) + c11 * y
    out[0] = c0 * (1 - z) + c1 * z
    out[1] = (((c100 - c000) * (1 - y) + (c110 - c010) * y) * (1 - z)
              + ((c101 - c001) * (1 - y) + (c111 - c011) * y) * z) / h
    out[2] = (((c010 - c000) * (1 - x) + (c110 - c100) * x) * (1 - z)
              + ((c011 - c001) * (1 - x) + (c111 - c101) * x) * z) / h
    out[3] = (((c001 - c000) * (1 - x) + (c101 - c100) * x) * (1 - y)
              + ((c011 - c010) * (1 - x) + (c111 - c110) * x) * y) / h


def _moved_bound(y, r0, r1, r2, slope):
    """How much ``phi`` can have changed since a reading at ``(r0, r1, r2)``
    (field frame): ``slope`` (:attr:`hybrid.elastic.distance.DistanceField.
    slope`) times the move's L1 norm, widened by 1e-9 of itself and 1e-15 m
    so that round-off never makes it say less than the reading would."""
    m = abs(y[0] - r0) + abs(y[1] - r1) + abs(y[2] - r2)
    return slope * m * (1.0 + 1e-9) + 1e-15


def _project_fields(pos, inv_mass, pair_v, pair_f, pose, values, grid, shape, offset, pair_d,
                    compliance, lam, count, scratch, impulse, reaction, stat, ref_y, ref_phi,
                    slope):
    """One Jacobi sweep of :class:`hybrid.elastic.contact.FieldContact`'s pairs
    (the numpy reference's formulas and order): each violating pair's ``dl``
    and unit normal from the sweep's start positions into ``scratch (npair,
    4)``, divided by its vertex's count of violating pairs, then applied (the
    violating ones alone visited again)
    (``pair_d``: how far out each pair keeps its vertex).
    ``count (nvert,)`` zero on entry and exit; ``stat`` = (pairs violating,
    deepest ``-phi``). A pair whose last reading (``ref_phi`` at ``ref_y``)
    less :func:`_moved_bound` stays at or beyond ``pair_d`` cannot violate and
    is not read (the same outcome as reading it); a read updates them."""
    npair = pair_v.shape[0]
    s = np.empty(4)
    y = np.empty(3)
    hit = np.empty(npair, np.int64)  # the violating pairs, in order
    nhit = 0
    for p in range(npair):
        v, f = pair_v[p], pair_f[p]
        w = inv_mass[v]
        if not w > 0.0:
            continue
        _to_field(pos, v, pose, f, y)
        bound = _moved_bound(y, ref_y[p, 0], ref_y[p, 1], ref_y[p, 2], slope[f])
        if ref_phi[p] - bound >= pair_d[p]:
            continue
        _field_sample(values, offset[f], shape[f], grid[f], y[0], y[1], y[2], s)
        ref_phi[p] = s[0]
        ref_y[p, 0], ref_y[p, 1], ref_y[p, 2] = y[0], y[1], y[2]
        if not s[0] < pair_d[p]:
            continue
        gx = pose[f, 0, 0] * s[1] + pose[f, 0, 1] * s[2] + pose[f, 0, 2] * s[3]
        gy = pose[f, 1, 0] * s[1] + pose[f, 1, 1] * s[2] + pose[f, 1, 2] * s[3]
        gz = pose[f, 2, 0] * s[1] + pose[f, 2, 1] * s[2] + pose[f, 2, 2] * s[3]
        norm = np.sqrt(gx * gx + gy * gy + gz * gz)
        if not norm > 0.0:
            continue
        alpha = compliance * w
        scratch[p, 0] = (-(s[0] - pair_d[p]) - alpha * lam[p]) / (w + alpha)
        scratch[p, 1], scratch[p, 2], scratch[p, 3] = gx / norm, gy / norm, gz / norm
        count[v] += 1
        hit[nhit] = p
        nhit += 1
        stat[0] += 1.0
        if -s[0] > stat[1]:
            stat[1] = -s[0]
    for k in range(nhit):
        p = hit[k]
        v = pair_v[p]
        dl = scratch[p, 0] / count[v]
        lam[p] += dl
        for d in range(3):
            g = scratch[p, 1 + d] * dl
            pos[v, d] += g * inv_mass[v]
            impulse[v, d] += g
            reaction[p, d] -= g
    for k in range(nhit):
        count[pair_v[hit[k]]] = 0


def _field_gaps(pos, verts, free, keep, pose, values, grid, shape, offset, clearance, slack,
                margin, slope, ref_y, ref_phi, gap, local, listed, min_gap):
    """:meth:`hybrid.elastic.contact.FieldContact.begin`'s list, made anew:
    ``gap (ncand, nfield)`` a lower bound on each pair's ``phi - keep -
    slack`` (``phi`` read where the candidate lies inside the field's grid,
    else the field's ``clearance``; ``inf`` where the pair is not ``free``),
    ``listed`` where it is below ``margin`` (``gap`` then set to ``inf``, the
    check's form), ``min_gap (ncand,)`` each candidate's smallest gap left,
    ``local (ncand, nfield, 3)`` the candidates in the fields' frames. A pair's
    last reading (``ref_phi`` at ``ref_y``, NaN: none) less
    :func:`_moved_bound` that leaves it beyond ``margin`` is its gap without a
    read, and one whose reading plus that bound stays within it is listed
    without one (most of the pairs: the fat moves little in its bones'
    frames); a read updates them. Returns the list: ``(vertices, fields, keeping
    distances, last readings' places, their phi)``, field by field."""
    nf, nc = free.shape[1], verts.shape[0]
    y = np.empty(3)
    s = np.empty(4)
    for c in range(nc):
        min_gap[c] = np.inf
    for f in range(nf):
        h = grid[f, 3]
        for c in range(nc):
            listed[c, f] = False
            if not free[c, f]:
                gap[c, f] = np.inf
                continue
            _to_field(pos, verts[c], pose, f, y)
            local[c, f, 0], local[c, f, 1], local[c, f, 2] = y[0], y[1], y[2]
            bound = _moved_bound(y, ref_y[c, f, 0], ref_y[c, f, 1], ref_y[c, f, 2], slope[f])
            low = ref_phi[c, f] - bound - keep[c, f] - slack
            if low >= margin:  # left out (NaN: not decided)
                gap[c, f] = low
                min_gap[c] = min(min_gap[c], low)
                continue
            if ref_phi[c, f] + bound - keep[c, f] - slack < margin:  # listed
                listed[c, f] = True
                gap[c, f] = np.inf
                continue
            inside = True
            for d in range(3):
                if not (y[d] >= grid[f, d] and y[d] <= grid[f, d] + h * (shape[f, d] - 1)):
                    inside = False
            if inside:
                _field_sample(values, offset[f], shape[f], grid[f], y[0], y[1], y[2], s)
                ref_phi[c, f] = s[0]
                ref_y[c, f, 0], ref_y[c, f, 1], ref_y[c, f, 2] = y[0], y[1], y[2]
                g = s[0] - keep[c, f] - slack
            else:
                ref_phi[c, f] = np.nan
                g = clearance[f] - keep[c, f] - slack
            if g < margin:
                listed[c, f] = True
                gap[c, f] = np.inf
            else:
                gap[c, f] = g
                min_gap[c] = min(min_gap[c], g)
    # the list, field by field, candidates in order: its pairs' vertices,
    # fields, keeping distances and last readings
    n = 0
    for f in range(nf):
        for c in range(nc):
            n += listed[c, f]
    lv = np.empty(n, np.int64)
    lf = np.empty(n, np.int64)
    ld = np.empty(n)
    ly = np.empty((n, 3))
    lphi = np.empty(n)
    k = 0
    for f in range(nf):
        for c in range(nc):
            if listed[c, f]:
                lv[k], lf[k], ld[k], lphi[k] = verts[c], f, keep[c, f], ref_phi[c, f]
                for d in range(3):
                    ly[k, d] = ref_y[c, f, d]
                k += 1
    return lv, lf, ld, ly, lphi


def _pose_ahead(rot, origin, omega, vel, bodies, ahead, rest_origin, pose):
    """:meth:`hybrid.elastic.contact.FieldContact.place_ahead`: each field's pose
    ``ahead`` s past its body's (``rot``, ``origin``; turned on by ``omega``
    (Rodrigues), moved on by ``vel``) into ``pose (nfield, 4, 3)``: rows 0-2
    the rotation ``R``, row 3 ``rest_origin - R^T o``."""
    r = np.empty((3, 3))
    for f in range(bodies.shape[0]):
        b = bodies[f]
        wx, wy, wz = omega[b, 0] * ahead, omega[b, 1] * ahead, omega[b, 2] * ahead
        th = np.sqrt(wx * wx + wy * wy + wz * wz)
        c, s = np.cos(th), np.sin(th)
        if th > 0.0:
            wx, wy, wz = wx / th, wy / th, wz / th
        k = 1.0 - c
        r[0, 0], r[0, 1], r[0, 2] = c + k * wx * wx, k * wx * wy - s * wz, k * wx * wz + s * wy
        r[1, 0], r[1, 1], r[1, 2] = k * wy * wx + s * wz, c + k * wy * wy, k * wy * wz - s * wx
        r[2, 0], r[2, 1], r[2, 2] = k * wz * wx - s * wy, k * wz * wy + s * wx, c + k * wz * wz
        for i in range(3):
            for j in range(3):
                pose[f, i, j] = (r[i, 0] * rot[b, 0, j] + r[i, 1] * rot[b, 1, j]
                                 + r[i, 2] * rot[b, 2, j])
        for i in range(3):
            t = rest_origin[f, i]
            for j in range(3):
                t -= pose[f, j, i] * (origin[b, j] + ahead * vel[b, j])
            pose[f, 3, i] = t


def _field_cut(pos, pair_v, pair_f, pair_d, pose, values, grid, shape, offset, slack, ref_y,
               ref_phi, slope, cut_v, cut_f, cut_d, cut_y, cut_phi, lam, reaction):
    """The pairs :meth:`hybrid.elastic.contact.FieldContact.begin` cuts from its
    list for a projection's sweeps, those whose vertex lies less than ``slack``
    farther out than ``pair_d`` (``phi < pair_d + slack``; the field clamped to
    its grid), in list order into ``cut_v``, ``cut_f``, ``cut_d`` and their
    last readings into ``cut_y``, ``cut_phi`` (their ``lam`` and ``reaction``
    zeroed); returns how many. Where a pair's last reading (``ref_phi`` at
    ``ref_y``) and :func:`_moved_bound` decide it, it is not read; a read
    updates them."""
    y = np.empty(3)
    s = np.empty(4)
    k = 0
    for p in range(pair_v.shape[0]):
        f = pair_f[p]
        _to_field(pos, pair_v[p], pose, f, y)
        bound = _moved_bound(y, ref_y[p, 0], ref_y[p, 1], ref_y[p, 2], slope[f])
        if ref_phi[p] - bound >= pair_d[p] + slack:
            continue
        if not ref_phi[p] + bound < pair_d[p] + slack:
            _field_sample(values, offset[f], shape[f], grid[f], y[0], y[1], y[2], s)
            ref_phi[p] = s[0]
            ref_y[p, 0], ref_y[p, 1], ref_y[p, 2] = y[0], y[1], y[2]
            if not s[0] < pair_d[p] + slack:
                continue
        cut_v[k], cut_f[k], cut_d[k], cut_phi[k] = pair_v[p], f, pair_d[p], ref_phi[p]
        lam[k] = 0.0
        for d in range(3):
            cut_y[k, d] = ref_y[p, d]
            reaction[k, d] = 0.0
        k += 1
    return k


def _field_list_holds(pos, verts, pose, local, gap, world0, pose0, reach, min_gap, slope):
    """Whether :meth:`hybrid.elastic.contact.FieldContact.begin`'s list still
    holds: for every pair left out of it, ``phi`` cannot have changed by its
    ``gap`` (``inf`` for the listed ones) since the list was made: the
    candidate's move in the field's frame (from ``local (ncand, nfield, 3)``,
    where it was then), its L1 norm times the field's ``slope``, stays below
    it (the trilinear field's change is bounded so; widened as
    :func:`_moved_bound`).

    A bound first spares most of the transforms: with ``y = R^T x + t``, the
    move is ``R^T (x - x0) + (R - R0)^T x0 + (t - t0)``, no longer than
    ``|x - x0| + e_f``, ``e_f = |R - R0|_F reach + |t - t0|`` (``x0`` the
    candidate's world place then, ``world0``; ``R0, t0`` the field's pose
    then, ``pose0``; ``reach`` the largest ``|x0|``), its L1 norm no more
    than sqrt(3) times that; a candidate whose bound stays below its smallest
    gap (``min_gap``), or a pair below its own, holds without one (the bound
    widened by 1e-9 of itself, so it never says so where the exact test would
    not: the answer is the exact test's)."""
    nf, nc = gap.shape[1], verts.shape[0]
    e = np.empty(nf)
    emax = 0.0
    smax = 0.0
    for f in range(nf):
        dr = 0.0
        for i in range(3):
            for j in range(3):
                dr += (pose[f, i, j] - pose0[f, i, j]) ** 2
        dt = 0.0
        for j in range(3):
            dt += (pose[f, 3, j] - pose0[f, 3, j]) ** 2
        e[f] = np.sqrt(dr) * reach + np.sqrt(dt)
        emax = max(emax, e[f])
        smax = max(smax, slope[f])
    root3 = np.sqrt(3.0) * (1.0 + 1e-9)
    y = np.empty(3)
    for c in range(nc):
        v = verts[c]
        d = np.sqrt((pos[v, 0] - world0[c, 0]) ** 2 + (pos[v, 1] - world0[c, 1]) ** 2
                    + (pos[v, 2] - world0[c, 2]) ** 2)
        if root3 * smax * (d + emax) * (1.0 + 1e-9) + 1e-15 < min_gap[c]:
            continue  # no pair of it can have come that near
        for f in range(nf):
            if (gap[c, f] == np.inf
                    or root3 * slope[f] * (d + e[f]) * (1.0 + 1e-9) + 1e-15 < gap[c, f]):
                continue
            _to_field(pos, v, pose, f, y)
            if not _moved_bound(y, local[c, f, 0], local[c, f, 1], local[c, f, 2],
                                slope[f]) < gap[c, f]:
                return False
    return True


def _sweep_triangles(pos, inv_mass, args, impulse):
    """One :func:`_project_contacts` sweep of a tissue contact's ``args``
    (:meth:`hybrid.elastic.contact.TissueContact.kernel_args`), its ``stat``
    reset first as each of the contact's own sweeps has it."""
    pair_v, pair_t, tris, distance, depth, face_tol, max_push, compliance, count, scratch, \
        stat = args
    stat[0] = 0.0
    stat[1] = -np.inf
    _project_contacts(pos, inv_mass, pair_v, pair_t, tris, distance, depth, face_tol, max_push,
                      compliance, count, scratch, impulse, stat)


def _sweep_fields(pos, inv_mass, args, impulse):
    """One :func:`_project_fields` sweep of a bone contact's ``args``
    (:meth:`hybrid.elastic.contact.FieldContact.kernel_args`), ``stat`` reset."""
    pair_v, pair_f, pose, values, grid, shape, offset, pair_d, compliance, lam, count, \
        scratch, reaction, stat, ref_y, ref_phi, slope = args
    stat[0] = 0.0
    stat[1] = -np.inf
    _project_fields(pos, inv_mass, pair_v, pair_f, pose, values, grid, shape, offset, pair_d,
                    compliance, lam, count, scratch, impulse, reaction, stat, ref_y, ref_phi,
                    slope)


def _project_stage(pos, inv_mass, cells, slot_vert, cell_adr, cell_nvert, quad_local, quad_adr,
                   v0, tol, sweeps, impulse, omega, relax_below, triangles, fields,
                   triangles_first):
    """A volume stage's ``sweeps`` with the contacts swept after each, in one
    call (what :meth:`hybrid.elastic.volume.VolumeConstraint.project` does
    call by call otherwise, the same operations in the same order, so the same
    numbers): per sweep one :func:`_project_volumes` sweep of the cells, then
    the tissue contact's (``triangles``) and the bone contact's (``fields``)
    sweep, in that order or, ``triangles_first`` false, the other (a contact
    with no pairs changes nothing)."""
    for _ in range(sweeps):
        _project_volumes(pos, inv_mass, cells, slot_vert, cell_adr, cell_nvert, quad_local,
                         quad_adr, v0, tol, 1, impulse, omega, relax_below)
        if triangles_first:
            _sweep_triangles(pos, inv_mass, triangles, impulse)
            _sweep_fields(pos, inv_mass, fields, impulse)
        else:
            _sweep_fields(pos, inv_mass, fields, impulse)
            _sweep_triangles(pos, inv_mass, triangles, impulse)


def _closest_distance2(px, py, pz, corners, t):
    """The squared distance from ``p`` to triangle ``corners[t]`` (Ericson,
    *Real-Time Collision Detection* 5.1.5, region by region:
    :func:`hybrid.elastic.geometry.closest_on_triangles`)."""
    ax, ay, az = corners[t, 0, 0], corners[t, 0, 1], corners[t, 0, 2]
    abx, aby, abz = corners[t, 1, 0] - ax, corners[t, 1, 1] - ay, corners[t, 1, 2] - az
    acx, acy, acz = corners[t, 2, 0] - ax, corners[t, 2, 1] - ay, corners[t, 2, 2] - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:  # vertex a
        return apx * apx + apy * apy + apz * apz
    bpx, bpy, bpz = apx - abx, apy - aby, apz - abz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:  # vertex b
        return bpx * bpx + bpy * bpy + bpz * bpz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:  # edge ab
        v = d1 / (d1 - d3)
        qx, qy, qz = apx - v * abx, apy - v * aby, apz - v * abz
        return qx * qx + qy * qy + qz * qz
    cpx, cpy, cpz = apx - acx, apy - acy, apz - acz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:  # vertex c
        return cpx * cpx + cpy * cpy + cpz * cpz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:  # edge ac
        w = d2 / (d2 - d6)
        qx, qy, qz = apx - w * acx, apy - w * acy, apz - w * acz
        return qx * qx + qy * qy + qz * qz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:  # edge bc
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        qx, qy, qz = bpx - w * (acx - abx), bpy - w * (acy - aby), bpz - w * (acz - abz)
        return qx * qx + qy * qy + qz * qz
    den = 1.0 / (va + vb + vc)  # the face
    v, w = vb * den, vc * den
    qx, qy, qz = apx - v * abx - w * acx, apy - v * aby - w * acy, apz - v * abz - w * acz
    return qx * qx + qy * qy + qz * qz


def _surface_distances(points, corners, centre, radius, first, out):
    """``out (n,)``: the distance from each of ``points (n, 3)`` to the nearest of
    the triangles ``corners (m, 3, 3)``, exactly: ``first[i]``'s distance an
    upper bound to start from, then every triangle whose bounding sphere
    (``centre (m, 3)``, ``radius (m,)``) comes nearer than the best so far
    (:meth:`hybrid.elastic.distance.DistanceField.from_surface`)."""
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        best = np.sqrt(_closest_distance2(px, py, pz, corners, first[i]))
        for t in range(corners.shape[0]):
            dx, dy, dz = px - centre[t, 0], py - centre[t, 1], pz - centre[t, 2]
            lower = np.sqrt(dx * dx + dy * dy + dz * dz) - radius[t]
            if lower >= best:
                continue
            d = np.sqrt(_closest_distance2(px, py, pz, corners, t))
            if d < best:
                best = d
        out[i] = best


def _winding_numbers(points, corners, out):
    """``out (n,)``: the generalized winding number of each of ``points (n, 3)``
    about the triangles ``corners (m, 3, 3)`` (the sum of their solid angles
    over ``4 pi``, van Oosterom-Strackee:
    :func:`hybrid.elastic.geometry.winding_numbers`)."""
    for i in range(points.shape[0]):
        total = 0.0
        for t in range(corners.shape[0]):
            ax = corners[t, 0, 0] - points[i, 0]
            ay = corners[t, 0, 1] - points[i, 1]
            az = corners[t, 0, 2] - points[i, 2]
            bx = corners[t, 1, 0] - points[i, 0]
            by = corners[t, 1, 1] - points[i, 1]
            bz = corners[t, 1, 2] - points[i, 2]
            cx = corners[t, 2, 0] - points[i, 0]
            cy = corners[t, 2, 1] - points[i, 1]
            cz = corners[t, 2, 2] - points[i, 2]
            la = np.sqrt(ax * ax + ay * ay + az * az)
            lb = np.sqrt(bx * bx + by * by + bz * bz)
            lc = np.sqrt(cx * cx + cy * cy + cz * cz)
            det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
            den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc
                   + (bx * cx + by * cy + bz * cz) * la + (cx * ax + cy * ay + cz * az) * lb)
            total += np.arctan2(det, den)
        out[i] = total / (2.0 * np.pi)


def idle_triangle_args():
    """:meth:`~hybrid.elastic.contact.TissueContact.kernel_args` of no pairs
    (for :func:`project_stage` where a stage has no tissue contact; made once:
    nothing reads or writes them but the kernel's reset of their counts)."""
    return _IDLE_TRIANGLES


def idle_field_args():
    """:meth:`~hybrid.elastic.contact.FieldContact.kernel_args` of no pairs (made once)."""
    return _IDLE_FIELDS


_IDLE_TRIANGLES = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3), np.int64), 0.0,
                   0.0, 0.0, 0.0, 0.0, np.zeros(0, np.int64), np.zeros((0, 8)), np.zeros(2))
_IDLE_FIELDS = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 4, 3)), np.zeros(0),
                np.zeros((0, 4)), np.zeros((0, 3), np.int64), np.zeros(0, np.int64), np.zeros(0),
                0.0, np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros((0, 3)),
                np.zeros(2), np.zeros((0, 3)), np.zeros(0), np.zeros(0))

if _AVAILABLE:
    _options = dict(cache=True, nogil=True, error_model="numpy")
    # before its callers (numba's cache does not see a change to a callee: edit
    # a caller too, or clear hybrid/elastic/__pycache__, when changing it)
    # the cell helpers inlined into their loops (a call each cost ~15 % of a
    # volume sweep)
    _volume_gradient = numba.njit(inline="always", **_options)(_volume_gradient)
    _centroid = numba.njit(inline="always", **_options)(_centroid)
    _gather_centred = numba.njit(inline="always", **_options)(_gather_centred)
    _gather_relative = numba.njit(inline="always", **_options)(_gather_relative)
    _triangle_frame = numba.njit(**_options)(_triangle_frame)
    _on_triangle = numba.njit(**_options)(_on_triangle)
    _edge_lengths = numba.njit(**_options)(_edge_lengths)
    _near_triangle = numba.njit(**_options)(_near_triangle)
    _cell_forces_jit = cell_forces = numba.njit(**_options)(_cell_forces)
    _cylinder_forces_jit = cylinder_forces = numba.njit(**_options)(_cylinder_forces)
    _anchor_forces = numba.njit(**_options)(_anchor_forces)
    multirate_step = numba.njit(**_options)(_multirate_step)
    worst_step_ratio2 = numba.njit(**_options)(_worst_step_ratio2)
    rigid_velocities = numba.njit(**_options)(_rigid_velocities)
    rigid_points = numba.njit(**_options)(_rigid_points)
    slot_forces = numba.njit(**_options)(_slot_forces)
    body_resultants = numba.njit(**_options)(_body_resultants)
    lu_solve = numba.njit(**_options)(_lu_solve)
    _project_volumes = project_volumes = numba.njit(**_options)(_project_volumes)
    _project_contacts = project_contacts = numba.njit(**_options)(_project_contacts)
    near_contacts = numba.njit(**_options)(_near_contacts)
    _slab_move2 = numba.njit(inline="always", **_options)(_slab_move2)
    moved_beyond = numba.njit(**_options)(_moved_beyond)
    slab_allowance = numba.njit(**_options)(_slab_allowance)
    near_among = numba.njit(**_options)(_near_among)
    _to_field = numba.njit(**_options)(_to_field)
    _field_sample = numba.njit(**_options)(_field_sample)
    _moved_bound = numba.njit(inline="always", **_options)(_moved_bound)
    _project_fields = project_fields = numba.njit(**_options)(_project_fields)
    field_gaps = numba.njit(**_options)(_field_gaps)
    field_cut = numba.njit(**_options)(_field_cut)
    pose_ahead = numba.njit(**_options)(_pose_ahead)
    field_list_holds = numba.njit(**_options)(_field_list_holds)
    _sweep_triangles = numba.njit(**_options)(_sweep_triangles)
    _sweep_fields = numba.njit(**_options)(_sweep_fields)
    project_stage = numba.njit(**_options)(_project_stage)
    winding_numbers = numba.njit(**_options)(_winding_numbers)
    _closest_distance2 = numba.njit(**_options)(_closest_distance2)
    surface_distances = numba.njit(**_options)(_surface_distances)
else:  # pragma: no cover
    cell_forces = cylinder_forces = multirate_step = worst_step_ratio2 = None
    rigid_velocities = rigid_points = body_resultants = lu_solve = None
    project_volumes = project_contacts = near_contacts = near_among = None
    project_fields = field_gaps = field_cut = field_list_holds = pose_ahead = None
    project_stage = moved_beyond = slab_allowance = winding_numbers = surface_distances = None
