"""Render surfaces carried by the cells: a layered moving least-squares binding.

The cells are stacked between the sampled slices of the label volume
(:mod:`hybrid.anatomy.build`): at rest every cell vertex lies on one of a
few slice planes ``z = z_s``, and a cell is linear between its two. A render
vertex (rest position ``P``) of a surface is bound, once, to the cell
vertices of its tissue (the skin to the fat cells', a muscle to its own
cells') on the two slice planes around it, ``s`` below and ``s + 1`` above:

* on each plane, the shape functions of a 2-D moving least-squares fit of an
  affine map to that plane's vertices near ``(P_x, P_y)`` (the :data:`K`
  nearest; a Wendland kernel whose radius is the distance to the next
  one), ``phi_i = w_i b_i^T M^-1 e_1`` with ``b_i = (1, (X_i - P)_xy / h)``;
* between the planes, linearly in ``z`` (``t = (P_z - z_s) / (z_s+1 - z_s)``;
  beyond the end planes the end pair, extrapolated).

A frame moves it to ``y = P + sum_i phi_i (x_i - X_i)``: one compiled sum
over ``2 K`` entries per vertex (:func:`deform`), followed by the
area-weighted normals (:func:`normals`).

Why this binding and not the containing cell's barycentric weights, nor a
plain 3-D fit:

* **no cracks**: the weights are one continuous function of ``P``: on a
  plane the kernel reaches zero exactly at its radius (continuous in
  ``P``), and at a slice plane only that plane's weights are left, the same
  from both sides; there are no cell boundaries for the surface to tear at;
* **affine motion exactly**: each plane's fit reproduces affine maps, and
  linear blending between planes keeps them, so a rigid motion of the cells
  moves the surface rigidly and the rest pose is ``P`` itself;
* **well posed**: a 3-D fit to the nearest cell vertices often finds them
  all on one slice plane (a slice's polygons are dense, slices 25 mm apart)
  and amplifies the motion along ``z`` without bound (spikes); on a plane
  the polygons surround the point;
* **outside the cells too**: the marching-cubes surface of the fine label
  volume lies partly outside the coarse cells (the ray polygons are
  inscribed); the fit extrapolates smoothly where a containing cell's
  weights would not exist. A render vertex farther than :data:`FAR` from
  every cell vertex of its tissue is still bound and counted
  (:attr:`Binding.far`), never left out or NaN.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from ..elastic.kernels.jit import jit

#: the cell vertices of each of its two slice planes a render vertex is bound to
K = 12
#: m: a render vertex farther than this from every cell vertex of its tissue
#: is counted as outside the cells (:attr:`Binding.far`)
FAR = 0.03
#: a ridge on the fit's linear part (normalized coordinates): keeps a plane
#: whose vertices are nearly collinear solvable
RIDGE = 1e-10
#: a render vertex outside a plane's vertices is fitted where it is pulled
#: back to within this many kernel radii of its neighbours' weighted centre
PULL = 0.5
#: m: cell vertices whose rest heights differ by less than this share a slice plane
PLANE_TOL = 1e-6


@dataclasses.dataclass(frozen=True, eq=False)
class Binding:
    """A surface's render vertices bound to cell vertices: ``index (n, k)``
    into the frame's ``vert_pos``, ``weight (n, k)`` (zero-padded),
    ``base (n, 3)`` (rest position minus the weighted rest cell vertices, so
    ``y = base + sum w x``), and ``far`` (how many render vertices lie
    farther than :data:`FAR` from every cell vertex)."""

    index: np.ndarray
    weight: np.ndarray
    base: np.ndarray
    far: int

    def deform(self, vert_pos: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``(n, 3)`` render vertices at the frame ``vert_pos (nvert, 3)``."""
        if out is None:
            out = np.empty_like(self.base)
        return deform(self.base, self.index, self.weight, np.ascontiguousarray(vert_pos, float),
                      out)

    def values(self, vert_values: np.ndarray) -> np.ndarray:
        """``(n,)`` per-vertex ``vert_values (nvert,)`` interpolated onto the
        render vertices (for colour maps)."""
        return np.einsum("nk,nk->n", self.weight, np.asarray(vert_values, float)[self.index])


def slice_planes(z: np.ndarray) -> np.ndarray:
    """``(nplane,)`` the distinct heights of ``z`` (within :data:`PLANE_TOL`), ascending."""
    z = np.sort(np.asarray(z, float))
    return z[np.concatenate([[True], np.diff(z) > PLANE_TOL])]


def _kernel(tree, X: np.ndarray, pts: np.ndarray, k: int):
    """The ``k`` plane points nearest each of ``pts`` (ids ``(n, k)``), their
    Wendland weights and the kernel radius ``(n, 1)`` (module docstring)."""
    kk = min(k + 1, len(X))
    d, j = tree.query(pts, kk)
    d, j = d.reshape(len(pts), kk), j.reshape(len(pts), kk)
    if kk <= k:  # the whole plane: every vertex weighted, a radius beyond the farthest
        h = 1.5 * np.maximum(d[:, -1], 1e-9)[:, None]
    else:
        h = np.maximum(d[:, -1], 1e-9)[:, None]
        d, j = d[:, :-1], j[:, :-1]
    r = d / h
    return j, (1.0 - r) ** 4 * (4.0 * r + 1.0), h


def _plane_weights(pts: np.ndarray, X: np.ndarray, k: int):
    """2-D moving least-squares shape functions ``(n, m)`` of the plane points
    ``X (m, 2)`` at ``pts (n, 2)`` and the ids they belong to.

    A point outside the plane's vertices is fitted where it is pulled back
    towards them (to within half a kernel radius of its neighbours'
    weighted centre, a continuous map) and the affine map found there is
    applied to the point itself: exact for affine motion, and without the
    one-sided neighbourhood that makes an extrapolated fit blow up."""
    tree = cKDTree(X)
    if len(X) < 3:  # too few for a plane's affine map: inverse-distance weights
        d, j = tree.query(pts, len(X))
        d, j = d.reshape(len(pts), -1), j.reshape(len(pts), -1)
        w = 1.0 / np.maximum(d, 1e-9) ** 2
        return w / w.sum(1, keepdims=True), j
    j, kern, h = _kernel(tree, X, pts, k)
    centre = np.einsum("nk,nkd->nd", kern, X[j]) / np.maximum(kern.sum(1), 1e-300)[:, None]
    off = pts - centre
    dist = np.linalg.norm(off, axis=1, keepdims=True)
    fit_at = centre + off * np.minimum(1.0, PULL * h / np.maximum(dist, 1e-300))
    j, kern, h = _kernel(tree, X, fit_at, k)
    b = np.concatenate([np.ones(kern.shape + (1,)), (X[j] - fit_at[:, None, :]) / h[..., None]],
                       axis=2)
    m = np.einsum("nk,nka,nkb->nab", kern, b, b)
    m += RIDGE * kern.sum(1)[:, None, None] * np.diag([0.0, 1.0, 1.0])
    q = np.concatenate([np.ones((len(pts), 1)), (pts - fit_at) / h], axis=1)[..., None]
    a = np.linalg.solve(m, q)[..., 0]
    return kern * np.einsum("nka,na->nk", b, a), j


def bind(points: np.ndarray, vert_rest: np.ndarray, source: np.ndarray, k: int = K) -> Binding:
    """Bind render vertices ``points (n, 3)`` to the cell vertices ``source``
    (ids into ``vert_rest (nvert, 3)``; module docstring)."""
    points = np.asarray(points, float)
    vert_rest = np.asarray(vert_rest, float)
    source = np.unique(np.asarray(source, np.int64))
    if len(source) == 0:
        raise ValueError("a render surface needs cell vertices to be bound to; its tissue has "
                         "none")
    X = vert_rest[source]
    n = len(points)
    far = int(np.count_nonzero(cKDTree(X).query(points)[0] > FAR))
    planes = slice_planes(X[:, 2])
    level = np.searchsorted(planes, X[:, 2] - PLANE_TOL)  # each source vertex's plane
    width = min(k, max(np.bincount(level).max(), 1))
    index = np.zeros((n, 2 * width), np.int64)
    weight = np.zeros((n, 2 * width))
    if len(planes) == 1:  # one plane: the surface follows it alone
        lower = np.zeros(n, np.int64)
        t = np.zeros(n)
    else:
        lower = np.clip(np.searchsorted(planes, points[:, 2], side="right") - 1, 0,
                        len(planes) - 2)
        t = (points[:, 2] - planes[lower]) / (planes[lower + 1] - planes[lower])
    for side, blend in ((0, 1.0 - t), (1, t)):
        if len(planes) == 1 and side == 1:
            break
        plane = lower + side
        for s in np.unique(plane):  # build time: a loop over the slice planes
            rows = np.flatnonzero(plane == s)
            ids = source[level == s]
            w, j = _plane_weights(points[rows, :2], vert_rest[ids, :2], width)
            cols = slice(side * width, side * width + w.shape[1])
            index[rows, cols] = ids[j]
            weight[rows, cols] = w * blend[rows, None]
    base = points - np.einsum("nk,nkd->nd", weight, vert_rest[index])
    if not (np.isfinite(weight).all() and np.isfinite(base).all()):  # pragma: no cover
        raise RuntimeError("render-surface binding: non-finite weights")
    return Binding(index, weight, base, far)


def _deform_py(base, index, weight, x, out):
    out[:] = base + np.einsum("nk,nkd->nd", weight, x[index])
    return out


def _deform_nb(base, index, weight, x, out):  # pragma: no cover - compiled
    n, k = index.shape
    for i in range(n):
        a0, a1, a2 = base[i, 0], base[i, 1], base[i, 2]
        for j in range(k):
            w = weight[i, j]
            v = index[i, j]
            a0 += w * x[v, 0]
            a1 += w * x[v, 1]
            a2 += w * x[v, 2]
        out[i, 0], out[i, 1], out[i, 2] = a0, a1, a2
    return out


def _normals_py(pos, faces, out):
    fn = np.cross(pos[faces[:, 1]] - pos[faces[:, 0]], pos[faces[:, 2]] - pos[faces[:, 0]])
    out[:] = 0.0
    for c in range(3):
        np.add.at(out, faces[:, c], fn)
    out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-300)
    return out


def _normals_nb(pos, faces, out):  # pragma: no cover - compiled
    out[:] = 0.0
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        u0, u1, u2 = pos[b, 0] - pos[a, 0], pos[b, 1] - pos[a, 1], pos[b, 2] - pos[a, 2]
        v0, v1, v2 = pos[c, 0] - pos[a, 0], pos[c, 1] - pos[a, 1], pos[c, 2] - pos[a, 2]
        n0, n1, n2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
        out[a, 0] += n0
        out[a, 1] += n1
        out[a, 2] += n2
        out[b, 0] += n0
        out[b, 1] += n1
        out[b, 2] += n2
        out[c, 0] += n0
        out[c, 1] += n1
        out[c, 2] += n2
    for i in range(out.shape[0]):
        s = np.sqrt(out[i, 0] ** 2 + out[i, 1] ** 2 + out[i, 2] ** 2)
        if s > 1e-300:
            r = 1.0 / s  # one division, three products
            out[i, 0] *= r
            out[i, 1] *= r
            out[i, 2] *= r
    return out


_DEFORM = jit(_deform_nb)
_NORMALS = jit(_normals_nb)


def deform(base, index, weight, x, out):
    """``out = base + sum_k weight * x[index]`` (compiled where numba is)."""
    return (_DEFORM or _deform_py)(base, index, weight, x, out)


def normals(pos: np.ndarray, faces: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``(n, 3)`` unit area-weighted vertex normals of the triangles ``faces``."""
    if out is None:
        out = np.empty_like(pos)
    return (_NORMALS or _normals_py)(np.ascontiguousarray(pos, float), faces, out)
