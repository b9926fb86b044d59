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


def rigid_velocities(pos, body, vel, omega, origin) -> np.ndarray:
    """``(n, 3)`` velocity at ``pos (n, 3)`` of the rigid motion of each point's
    body: ``vel[b] + omega[b] x (pos - origin[b])``, ``b = body (n,)``
    (the numpy reference of :func:`hybrid.elastic.kernels.rigid_velocities`)."""
    return vel[body] + cross_rows(omega[body], pos - origin[body])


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
