"""The bones as obstacles: distance fields sampled, pair lists, the sweeps; the
fields' build (exact distances, winding numbers) (compiled with numba;
:mod:`hybrid.elastic.kernels`)."""

from __future__ import annotations

import numpy as np

from .jit import jit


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


def _project_fields(pos, inv_mass, pairs, grids, pose, compliance, lam, count, scratch, impulse,
                    reaction, stat):
    """One Jacobi sweep of :class:`hybrid.elastic.contact.FieldContact`'s pairs
    (``pairs``, :class:`~.bundles.FieldPairs`, on ``grids``, :class:`~.bundles.FieldGrids`)
    (the numpy reference's formulas and order): each violating pair's ``dl``
    and unit normal from the sweep's start positions into ``scratch (npair,
    4)``, divided by its vertex's count of violating pairs, then applied (the
    violating ones alone visited again)
    (``pair_d``: how far out each pair keeps its vertex).
    ``count (nvert,)`` zero on entry and exit; ``stat`` = (pairs violating,
    deepest ``-phi``). A pair whose last reading (``ref_phi`` at ``ref_y``)
    less :func:`_moved_bound` stays at or beyond ``pair_d`` cannot violate and
    is not read (the same outcome as reading it); a read updates them."""
    pair_v, pair_f, pair_d, ref_y, ref_phi = pairs
    values, grid, shape, offset, slope = grids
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


def _field_gaps(pos, cands, grids, pose, ref_y, ref_phi, gap, local, listed, min_gap):
    """:meth:`hybrid.elastic.contact.FieldContact.begin`'s list of ``cands``
    (:class:`~.bundles.FieldCandidates`) on ``grids``, made anew:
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
    verts, free, keep, clearance, slack, margin = cands
    values, grid, shape, offset, slope = grids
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


def _field_cut(pos, pairs, grids, pose, slack, cut, lam, reaction):
    """The pairs (of ``pairs``, :class:`~.bundles.FieldPairs`, on ``grids``)
    :meth:`hybrid.elastic.contact.FieldContact.begin` cuts from its
    list for a projection's sweeps, those whose vertex lies less than ``slack``
    farther out than ``pair_d`` (``phi < pair_d + slack``; the field clamped to
    its grid), in list order into ``cut`` (a :class:`~.bundles.FieldPairs`
    of buffers; their ``lam`` and ``reaction`` zeroed); returns how many. Where a pair's last reading (``ref_phi`` at
    ``ref_y``) and :func:`_moved_bound` decide it, it is not read; a read
    updates them."""
    pair_v, pair_f, pair_d, ref_y, ref_phi = pairs
    values, grid, shape, offset, slope = grids
    cut_v, cut_f, cut_d, cut_y, cut_phi = cut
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


def _half_solid_angle(ax, ay, az, bx, by, bz, cx, cy, cz):
    """Half the solid angle the triangle of corners ``a, b, c`` (taken from
    the point) subtends at the point, signed by its winding (van
    Oosterom-Strackee's ``atan2``; compiled, inlined into its callers)."""
    la = np.sqrt(ax * ax + ay * ay + az * az)
    lb = np.sqrt(bx * bx + by * by + bz * bz)
    lc = np.sqrt(cx * cx + cy * cy + cz * cz)
    det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
    den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc
           + (bx * cx + by * cy + bz * cz) * la + (cx * ax + cy * ay + cz * az) * lb)
    return np.arctan2(det, den)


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
            total += _half_solid_angle(ax, ay, az, bx, by, bz, cx, cy, cz)
        out[i] = total / (2.0 * np.pi)


# compiled (None without numba); a callee before its callers
_to_field = jit(_to_field)
_field_sample = jit(_field_sample)
_moved_bound = jit(_moved_bound, inline=True)
_project_fields = project_fields = jit(_project_fields)
field_gaps = jit(_field_gaps)
pose_ahead = jit(_pose_ahead)
field_cut = jit(_field_cut)
field_list_holds = jit(_field_list_holds)
_closest_distance2 = jit(_closest_distance2)
_half_solid_angle = jit(_half_solid_angle, inline=True)
surface_distances = jit(_surface_distances)
winding_numbers = jit(_winding_numbers)
