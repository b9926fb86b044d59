"""Cell topology and volumes.

A cell is a list of vertex indices. Two kinds exist, told apart by the count:

* 4 vertices: a tetrahedron ``(v0, v1, v2, v3)``, positive when
  ``(v1 - v0) . ((v2 - v0) x (v3 - v0)) > 0``.
* ``2 n`` vertices, ``n >= 3``: a prism over an n-gon, the bottom polygon
  ``b_0 .. b_{n-1}`` followed by the top polygon ``t_0 .. t_{n-1}`` with
  ``t_i`` above ``b_i``; the bottom is listed counter-clockwise seen from the
  top. Muscle prisms (3- to 8-gons, 6 to 16 vertices) and the paper's 8-vertex
  fat ring sectors (quad prisms) are of this kind.

Volumes come from the divergence theorem over the cell's boundary, with every
face split into triangles (caps fanned from vertex 0, side quads split along
``b_i - t_{i+1}``), so non-planar faces are handled consistently.

Points and triangle surfaces (the tissue contact, the anatomy's slicing and
checks): the nearest point of a triangle, solid angles and generalized
winding numbers.
"""

from __future__ import annotations

import numpy as np

_TET_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of ``(..., 3)`` arrays (np.cross costs several
    times more on the short arrays of a time step)."""
    a, b = np.asarray(a), np.asarray(b)
    return a[..., _I1] * b[..., _I2] - a[..., _I2] * b[..., _I1]


_I1, _I2 = np.array([1, 2, 0]), np.array([2, 0, 1])


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle`` (rad) about unit ``axis``."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def sum_rows(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """``(n, k)``: the rows of ``values (m, k)`` summed by ``index (m,)`` (one
    ``bincount`` over the flattened rows: the same sums, in the same order,
    as one per column)."""
    values = np.asarray(values, float)
    k = values.shape[1]
    flat = (np.asarray(index) * k)[:, None] + np.arange(k)
    return np.bincount(flat.ravel(), values.ravel(), n * k).reshape(n, k)


def across_axis(point, centre, axis) -> np.ndarray:
    """``(3,)`` the part of ``point - centre`` across the line through
    ``centre`` along ``axis`` (any length but zero)."""
    off = np.subtract(point, centre).astype(float)
    axis = np.asarray(axis, float)
    return off - (off @ axis) / (axis @ axis) * axis


def rigid_velocities(pos, body, vel, omega, origin) -> np.ndarray:
    """``(n, 3)`` velocity at ``pos (n, 3)`` of the rigid motion of each point's
    body: ``vel[b] + omega[b] x (pos - origin[b])``, ``b = body (n,)``
    (the numpy reference of :func:`hybrid.elastic.kernels.rigid_velocities`)."""
    return vel[body] + cross_rows(omega[body], pos - origin[body])


def rigid_points(body, local, rot, origin, omega, vel):
    """``(x (n, 3), v (n, 3))``: the world positions and velocities of points
    fixed on bodies, ``local (n, 3)`` in the frames of ``body (n,)`` (``rot
    (nbody, 3, 3)``, ``origin``, angular ``omega`` and linear ``vel`` (nbody,
    3) the bodies' poses and motions): ``x = origin[b] + rot[b] local``, ``v =
    vel[b] + omega[b] x (x - origin[b])`` (the numpy reference of
    :func:`hybrid.elastic.kernels.rigid_points`)."""
    r = rot[body]
    rel = (r[:, :, 0] * local[:, 0:1] + r[:, :, 1] * local[:, 1:2]
           + r[:, :, 2] * local[:, 2:3])
    return origin[body] + rel, vel[body] + cross_rows(omega[body], rel)


def body_resultants(body, x, load, nbody: int) -> np.ndarray:
    """``(nbody, 6)``: per body the resultant force of the ``load (n, 3)`` on its
    points ``x (n, 3)`` (``body (n,)``) and its moment about the world origin,
    ``sum x x load`` (the numpy reference of
    :func:`hybrid.elastic.kernels.body_resultants`)."""
    fm = np.concatenate([load, cross_rows(x, load)], axis=1)
    return sum_rows(body, fm, nbody)


def cell_kind(nvert: int) -> str:
    """Name of the cell kind with ``nvert`` vertices; ValueError if none."""
    if nvert == 4:
        return "tetrahedron"
    if nvert >= 6 and nvert % 2 == 0:
        return f"prism of {nvert // 2}-gons"
    raise ValueError(
        f"a cell needs 4 vertices (tetrahedron) or an even count >= 6 (prism: "
        f"bottom n-gon then top n-gon); got {nvert}"
    )


def local_boundary_triangles(nvert: int) -> np.ndarray:
    """Outward-oriented boundary triangles of a cell, in local slot indices.

    Returns:
        ``(ntri, 3)`` int array; for a prism over an n-gon ``ntri = 4 n - 4``.
    """
    cell_kind(nvert)
    if nvert == 4:
        return _TET_FACES.copy()
    n = nvert // 2
    tris = []
    for i in range(1, n - 1):
        tris.append((0, i + 1, i))  # bottom cap, normal points down (outward)
        tris.append((n, n + i, n + i + 1))  # top cap, normal up
    for i in range(n):
        j = (i + 1) % n
        tris.append((i, j, n + j))
        tris.append((i, n + j, n + i))
    return np.asarray(tris, dtype=np.int64)


def boundary_triangles(cell_verts: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Boundary triangles of many cells, in global vertex indices.

    Args:
        cell_verts: one int array of vertex indices per cell.

    Returns:
        ``tri_vert (ntri, 3)`` and ``tri_cell (ntri,)``.
    """
    cache: dict[int, np.ndarray] = {}
    tv, tc = [], []
    for c, verts in enumerate(cell_verts):
        local = cache.get(len(verts))
        if local is None:
            local = cache[len(verts)] = local_boundary_triangles(len(verts))
        tv.append(np.asarray(verts)[local])
        tc.append(np.full(len(local), c, dtype=np.int64))
    if not tv:
        return np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    return np.concatenate(tv), np.concatenate(tc)


def signed_volumes(
    vert_pos: np.ndarray, tri_vert: np.ndarray, tri_cell: np.ndarray, ncell: int
) -> np.ndarray:
    """Signed volume of every cell, ``(ncell,)`` in m^3 (vectorized).

    Args:
        vert_pos: ``(nvert, 3)`` positions, m.
        tri_vert: ``(ntri, 3)`` outward boundary triangles.
        tri_cell: ``(ntri,)`` owning cell of each triangle.
        ncell: number of cells.
    """
    xt = np.ascontiguousarray(np.asarray(vert_pos, float).T)  # (3, nvert)
    a, b, c = (np.take(xt, tri_vert[:, i], axis=1) for i in range(3))
    with np.errstate(over="ignore", invalid="ignore"):  # a blown-up state: NaN volumes
        six_v = (a[0] * (b[1] * c[2] - b[2] * c[1]) + a[1] * (b[2] * c[0] - b[0] * c[2])
                 + a[2] * (b[0] * c[1] - b[1] * c[0]))
    return np.bincount(tri_cell, weights=six_v, minlength=ncell) / 6.0


def closest_on_triangles(p, a, b, c) -> np.ndarray:
    """``(..., 3)`` the point of each triangle ``(a, b, c)`` nearest to ``p``
    (arrays broadcasting to ``(..., 3)``; Ericson, *Real-Time Collision
    Detection* 5.1.5, region by region, vectorized)."""
    p, a, b, c = np.broadcast_arrays(*(np.asarray(x, float) for x in (p, a, b, c)))
    ab, ac, ap = b - a, c - a, p - a
    dot = lambda x, y: np.einsum("...i,...i->...", x, y)  # noqa: E731
    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp, cp = p - b, p - c
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(invalid="ignore", divide="ignore"):
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        den = va + vb + vc
        v, w = vb / den, vc / den
    face = a + v[..., None] * ab + w[..., None] * ac
    conds = [(d1 <= 0) & (d2 <= 0), (d3 >= 0) & (d4 <= d3), (d6 >= 0) & (d5 <= d6),
             (vc <= 0) & (d1 >= 0) & (d3 <= 0), (vb <= 0) & (d2 >= 0) & (d6 <= 0),
             (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)]
    picks = [a, b, c, a + t_ab[..., None] * ab, a + t_ac[..., None] * ac,
             b + t_bc[..., None] * (c - b)]
    out = face
    for cond, pick in zip(conds[::-1], picks[::-1]):  # the first true condition wins
        out = np.where(cond[..., None], pick, out)
    return out


def solid_angles(points, tri_pos) -> np.ndarray:
    """``(n, m)`` the solid angle of each triangle (``tri_pos (m, 3, 3)``,
    outward-oriented) seen from each point, over ``4 pi`` (van Oosterom-Strackee)."""
    p = np.asarray(points, float)[:, None, None, :]
    r = np.asarray(tri_pos, float)[None] - p  # (n, m, 3, 3)
    ln = np.linalg.norm(r, axis=-1)
    a, b, c = r[:, :, 0], r[:, :, 1], r[:, :, 2]
    det = np.einsum("nmi,nmi->nm", a, np.cross(b, c))
    la, lb, lc = ln[..., 0], ln[..., 1], ln[..., 2]
    den = (la * lb * lc + np.einsum("nmi,nmi->nm", a, b) * lc
           + np.einsum("nmi,nmi->nm", b, c) * la + np.einsum("nmi,nmi->nm", c, a) * lb)
    return np.arctan2(det, den) / (2 * np.pi)


def winding_numbers(points, tri_pos) -> np.ndarray:
    """``(n,)`` generalized winding number of each point about a closed,
    outward-oriented triangle surface (``tri_pos (m, 3, 3)``): ~1 inside, ~0
    outside (Jacobson et al. 2013)."""
    return solid_angles(points, tri_pos).sum(axis=1)


def _segments_cross(p0, p1, a, b, c) -> np.ndarray:
    """``(n,)`` whether each segment ``p0 p1`` crosses its triangle ``a b c``
    (Moeller-Trumbore; rows of ``(n, 3)`` arrays)."""
    d, e1, e2 = p1 - p0, b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    scale = np.linalg.norm(d, axis=1) * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    ok = np.abs(det) > 1e-9 * scale  # an edge in the triangle's plane does not cross it
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = p0 - a
    u = inv * np.einsum("ij,ij->i", s, h)
    q = np.cross(s, e1)
    v = inv * np.einsum("ij,ij->i", d, q)
    t = inv * np.einsum("ij,ij->i", e2, q)
    return ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)


def self_intersections(pos: np.ndarray, faces: np.ndarray, among=None):
    """``(i, j)``: the pairs of triangles of ``faces`` (of the points ``pos``;
    only those ``among``, ids, where given) that cut through each other,
    triangles sharing a corner left out: an edge of one crosses the other.
    Candidates: triangles whose bounding spheres overlap (a k-d tree)."""
    from scipy.spatial import cKDTree
    among = np.arange(len(faces)) if among is None else np.asarray(among, np.int64)
    f = np.asarray(faces)[among]
    if len(f) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    p = np.asarray(pos, float)[f]
    centre = p.mean(axis=1)
    r = np.linalg.norm(p - centre[:, None], axis=2).max(axis=1)
    pairs = cKDTree(centre).query_pairs(2 * r.max(), output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    near = np.linalg.norm(centre[i] - centre[j], axis=1) <= r[i] + r[j]
    i, j = i[near], j[near]
    keep = ~(f[i][:, :, None] == f[j][:, None, :]).any(axis=(1, 2))
    i, j = i[keep], j[keep]
    hit = np.zeros(len(i), bool)
    for x, y in ((i, j), (j, i)):
        for k in range(3):
            hit |= _segments_cross(p[x, k], p[x, (k + 1) % 3], p[y, 0], p[y, 1], p[y, 2])
    return among[i[hit]], among[j[hit]]
