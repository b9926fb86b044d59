"""Tissue against tissue: triangles, the broad phase, pair lists, the sweeps
(compiled with numba; :mod:`hybrid.elastic.kernels`)."""

from __future__ import annotations

import numpy as np

from .fields import _half_solid_angle
from .jit import jit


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


def _project_contacts(pos, inv_mass, pairs, law, count, scratch, impulse, stat):
    """One Jacobi sweep of :class:`hybrid.elastic.contact.TissueContact`'s
    constraints over the pairs ``(pair_v, tris[pair_t])`` (``pairs``, a
    :class:`~.bundles.TrianglePairs`; ``law``, its :class:`~.bundles.ContactLaw`;
    the same formulas and
    order of sums as its numpy reference): a pair violates where its vertex
    lies ``-depth < s < distance`` off the triangle with its projection
    inside the face, each barycentric weight ``>= -face_tol``; each violating pair's ``dl`` from
    the sweep's start positions, divided by the most pairs one of its free
    vertices is in, its step's total ``lam`` held to ``max_push / denom`` (the
    gap it opens, m), then applied; XPBD with ``compliance`` (``1 / (k h^2)``, per
    unit inverse mass), the pairs' multipliers accumulated in ``scratch[:, 7]``
    (zero at a step's first sweep). ``count (nvert,)`` zero on entry and exit,
    ``scratch (npair, 8)``; ``stat`` = (pairs violating, deepest ``-s``)."""
    pair_v, pair_t, tris = pairs
    distance, depth, face_tol, max_push, compliance = law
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


# compiled (None without numba); a callee before its callers
def _closest_on_triangle(p, a, b, c, q):
    """The point of triangle ``a b c`` nearest ``p`` into ``q`` (Ericson 5.1.5,
    the regions in :func:`hybrid.elastic.geometry.closest_on_triangles`' order:
    the first that holds wins)."""
    ab0, ab1, ab2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    ac0, ac1, ac2 = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    ap0, ap1, ap2 = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    bp0, bp1, bp2 = p[0] - b[0], p[1] - b[1], p[2] - b[2]
    cp0, cp1, cp2 = p[0] - c[0], p[1] - c[1], p[2] - c[2]
    d1 = ab0 * ap0 + ab1 * ap1 + ab2 * ap2
    d2 = ac0 * ap0 + ac1 * ap1 + ac2 * ap2
    d3 = ab0 * bp0 + ab1 * bp1 + ab2 * bp2
    d4 = ac0 * bp0 + ac1 * bp1 + ac2 * bp2
    d5 = ab0 * cp0 + ab1 * cp1 + ab2 * cp2
    d6 = ac0 * cp0 + ac1 * cp1 + ac2 * cp2
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    if d1 <= 0 and d2 <= 0:
        q[0], q[1], q[2] = a[0], a[1], a[2]
    elif d3 >= 0 and d4 <= d3:
        q[0], q[1], q[2] = b[0], b[1], b[2]
    elif d6 >= 0 and d5 <= d6:
        q[0], q[1], q[2] = c[0], c[1], c[2]
    elif vc <= 0 and d1 >= 0 and d3 <= 0:
        t = d1 / (d1 - d3)
        q[0], q[1], q[2] = a[0] + t * ab0, a[1] + t * ab1, a[2] + t * ab2
    elif vb <= 0 and d2 >= 0 and d6 <= 0:
        t = d2 / (d2 - d6)
        q[0], q[1], q[2] = a[0] + t * ac0, a[1] + t * ac1, a[2] + t * ac2
    elif va <= 0 and d4 - d3 >= 0 and d5 - d6 >= 0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        q[0] = b[0] + t * (c[0] - b[0])
        q[1] = b[1] + t * (c[1] - b[1])
        q[2] = b[2] + t * (c[2] - b[2])
    else:
        den = va + vb + vc
        v, w = vb / den, vc / den
        q[0], q[1], q[2] = a[0] + v * ab0 + w * ac0, a[1] + v * ab1 + w * ac1, \
            a[2] + v * ab2 + w * ac2


def _penetration(pos, verts, tris, free, out):
    """:meth:`hybrid.elastic.contact.TissueContact.penetration` compiled: per
    candidate, the nearest free triangle, the winding number of the free
    ones about it (van Oosterom-Strackee) and the depth behind the nearest;
    the same tests (sums in another order: the same to round-off)."""
    q, bq = np.empty(3), np.empty(3)
    for i in range(verts.shape[0]):
        p = pos[verts[i]]
        best, bt, wind = np.inf, -1, 0.0
        for t in range(tris.shape[0]):
            if not free[i, t]:
                continue
            a, b, c = pos[tris[t, 0]], pos[tris[t, 1]], pos[tris[t, 2]]
            _closest_on_triangle(p, a, b, c, q)
            d = np.sqrt((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 + (p[2] - q[2]) ** 2)
            if d < best:
                best, bt = d, t
                bq[0], bq[1], bq[2] = q[0], q[1], q[2]
            ax, ay, az = a[0] - p[0], a[1] - p[1], a[2] - p[2]  # the corners from p
            bx, by, bz = b[0] - p[0], b[1] - p[1], b[2] - p[2]
            cx, cy, cz = c[0] - p[0], c[1] - p[1], c[2] - p[2]
            wind += _half_solid_angle(ax, ay, az, bx, by, bz, cx, cy, cz) / (2.0 * np.pi)
        out[i] = 0.0
        if bt < 0:
            continue
        a, b, c = pos[tris[bt, 0]], pos[tris[bt, 1]], pos[tris[bt, 2]]
        u0, u1, u2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        v0, v1, v2 = c[0] - a[0], c[1] - a[1], c[2] - a[2]
        n0, n1, n2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
        nn = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        if not nn > 0:
            continue
        side = ((p[0] - bq[0]) * n0 + (p[1] - bq[1]) * n1 + (p[2] - bq[2]) * n2) / nn
        if side < 0 and wind > 0.75:
            out[i] = -side


_triangle_frame = jit(_triangle_frame)
_on_triangle = jit(_on_triangle)
_edge_lengths = jit(_edge_lengths)
_near_triangle = jit(_near_triangle)
near_among = jit(_near_among)
near_contacts = jit(_near_contacts)
_slab_move2 = jit(_slab_move2, inline=True)
moved_beyond = jit(_moved_beyond)
slab_allowance = jit(_slab_allowance)
_closest_on_triangle = jit(_closest_on_triangle)
penetration = jit(_penetration)
_project_contacts = project_contacts = jit(_project_contacts)
