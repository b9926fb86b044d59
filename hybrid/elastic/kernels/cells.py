"""Eq. (3) over cells: the per-cell helpers, forces, slot forces, the step-size
check (compiled with numba; :mod:`hybrid.elastic.kernels`)."""

from __future__ import annotations

import numpy as np

from .jit import jit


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


def _cell_forces(pos, cells, model, slot_rest, rot, iterations, goal_only, force, rot_out,
                 cov_out):
    """Forces of the cells ``cells`` (ids) of ``model`` (a
    :class:`~.bundles.CellArrays`), added to ``force (nvert, 3)``; their
    rotations (warm-started from ``rot``) and covariances into ``rot_out`` and
    ``cov_out`` (all ``(3, 3, ncell)``; ``rot_out`` may be ``rot``). The volume
    term's boundary of cell ``c`` is rows ``quad_adr[c]:quad_adr[c+1]`` of
    ``quad_local``, its triangles paired, in slot-local vertex numbers
    (:func:`local_quads`).

    ``goal_only``: the force is ``sum k Q R0_i`` (the implicit integrator's
    local step) plus the volume term, as in the numpy backend.
    """
    slot_vert, cell_adr, cell_nvert, cell_k, quad_local, quad_adr, cell_kvol, cell_v0 = model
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


def _signed_volumes(pos, tri, owner, out):
    """:func:`hybrid.elastic.geometry.signed_volumes` into the zeroed ``out``
    (the same products and sums in the same order)."""
    for t in range(tri.shape[0]):
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        out[owner[t]] += (pos[a, 0] * (pos[b, 1] * pos[c, 2] - pos[b, 2] * pos[c, 1])
                          + pos[a, 1] * (pos[b, 2] * pos[c, 0] - pos[b, 0] * pos[c, 2])
                          + pos[a, 2] * (pos[b, 0] * pos[c, 1] - pos[b, 1] * pos[c, 0]))
    for c in range(out.shape[0]):
        out[c] /= 6.0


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


# compiled (None without numba); a callee before its callers
_centroid = jit(_centroid, inline=True)
_gather_centred = jit(_gather_centred, inline=True)
_gather_relative = jit(_gather_relative, inline=True)
_volume_gradient = jit(_volume_gradient, inline=True)
_cell_forces_jit = cell_forces = jit(_cell_forces)
slot_forces = jit(_slot_forces)
worst_step_ratio2 = jit(_worst_step_ratio2)
signed_volumes = jit(_signed_volumes)
