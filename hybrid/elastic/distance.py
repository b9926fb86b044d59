"""Signed distance fields of closed rigid surfaces (the bones), for contact.

A :class:`DistanceField` holds the signed distance to one closed,
outward-oriented triangle surface on a regular grid in the surface's own
frame (negative inside), and evaluates it and its gradient by trilinear
interpolation: the obstacle of :class:`hybrid.elastic.contact.FieldContact`,
which keeps tissue vertices outside the bones at O(1) per query whatever the
mesh.

Built once (:meth:`DistanceField.from_surface`, 0.05-1.5 s for a bone of a
few hundred triangles at 3 mm): the surface sampled densely (a barycentric
lattice of half the grid spacing on every triangle) and the voxels its
samples fall in marked; every grid point's distance is then the exact one to
the nearest triangle (compiled: the triangle of its nearest marked voxel,
by scipy's Euclidean distance transform, a bound to start from, then every
triangle whose bounding sphere comes nearer). The sign: grid points off the
shell (the marked voxels grown by one) are outside when their 6-connected
region reaches the grid's border (the grid has a margin round the surface,
so its border is outside), inside otherwise; on the shell by the surface's
generalized winding number (above 1/2: inside). So the grid holds the exact
signed distance (tests/test_contact.py: a thin box turned off the axes, to
1e-12 at every grid point; the slope between neighbouring points at most 1,
:attr:`DistanceField.slope`). The sign of the offset from the nearest
triangle along that triangle's normal would be wrong at edges and corners
(five of the knee's six bone fields would have 38-995 edges within 5 mm of
the surface jumping by up to 1.7 cm). Without numba the distance
still is that (:func:`_near_distances`: within 4 spacings the nearest of the
triangles of the 8 nearest samples, farther out the nearest voxel's
triangle's, off by up to half a spacing); the sign is the winding number's
either way.
Measured on a 3-cm sphere at 3 mm (tests/test_contact.py): within 1.5 cm
of the surface 0.16 mm and 4.3 deg off the radial direction (the
trilinear interpolation's and the facets' error). On a thin plate (the hip
bone's wing, 1-2 spacings thick) the grid cannot resolve the surface:
errors of several mm there between the grid points.
Outside the grid the field is not defined: :meth:`DistanceField.contains`
tells, and :attr:`DistanceField.clearance` bounds how far from the surface
such points are (at least about the grid's margin).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from . import kernels
from .geometry import closest_on_triangles, winding_numbers


@dataclasses.dataclass(frozen=True)
class DistanceField:
    """Signed distance on a grid: ``values[i, j, k]`` at ``origin + spacing (i,
    j, k)`` (m; negative inside the surface)."""

    origin: np.ndarray
    spacing: float
    values: np.ndarray

    @property
    def shape(self) -> tuple:
        return self.values.shape

    @property
    def upper(self) -> np.ndarray:
        """``(3,)`` the grid's far corner, m."""
        return self.origin + self.spacing * (np.array(self.values.shape) - 1)

    @classmethod
    def from_surface(cls, corners, spacing: float = 0.003, margin: float = 0.02) -> "DistanceField":
        """The field of the closed, outward-oriented surface ``corners (ntri, 3,
        3)`` (m) on a grid of ``spacing`` reaching ``margin`` beyond its box."""
        from scipy import ndimage
        corners = np.asarray(corners, float)
        if corners.ndim != 3 or corners.shape[1:] != (3, 3) or not len(corners):
            raise ValueError("a distance field needs a closed surface as (ntri, 3, 3) corners")
        if not (spacing > 0 and margin >= 2 * spacing):
            raise ValueError(f"distance field: spacing must be > 0 and margin >= 2 spacings; "
                             f"got {spacing!r}, {margin!r}")
        lo = corners.reshape(-1, 3).min(axis=0) - margin
        n = np.ceil((corners.reshape(-1, 3).max(axis=0) + margin - lo) / spacing).astype(int) + 1
        # the shell: the voxels the surface passes through, grown by one
        samples, owner = _surface_samples(corners, 0.5 * spacing)
        cell = np.clip(np.rint((samples - lo) / spacing).astype(np.int64), 0, n - 1)
        flat = np.ravel_multi_index(cell.T, n)
        hit = np.zeros(n, bool)
        hit.ravel()[flat] = True
        shell = ndimage.binary_dilation(hit, np.ones((3, 3, 3), bool))
        # every voxel's nearest surface voxel, and that voxel's triangle
        tri_of = np.zeros(np.prod(n), np.int64)
        tri_of[flat] = owner
        vox, near = ndimage.distance_transform_edt(~hit, return_indices=True)
        tri = tri_of[np.ravel_multi_index(near.reshape(3, -1), n)]
        axes = [lo[d] + spacing * np.arange(n[d]) for d in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        if kernels.available():  # exact: that triangle's distance a bound to start from
            d = _exact_distances(grid, corners, tri)
        else:
            d = _near_distances(grid, corners, samples, owner, tri, vox.ravel(), spacing)
        # outside: the regions off the shell that reach the grid's border
        regions, _ = ndimage.label(~shell)
        border = np.unique(np.concatenate([
            regions[0].ravel(), regions[-1].ravel(), regions[:, 0].ravel(),
            regions[:, -1].ravel(), regions[:, :, 0].ravel(), regions[:, :, -1].ravel()]))
        outside = np.isin(regions.ravel(), border[border > 0])
        sign = np.where(outside, 1.0, -1.0)
        on = np.flatnonzero(shell.ravel())
        sign[on] = np.where(winding(grid[on], corners) > 0.5, -1.0, 1.0)
        return cls(lo, float(spacing), np.ascontiguousarray((sign * d).reshape(n)))

    @functools.cached_property
    def slope(self) -> float:
        """The largest change of :attr:`values` between neighbouring grid points
        over their spacing, along any axis (1 for an exact distance, which
        :meth:`from_surface` gives with numba). The trilinear field then
        changes by at most ``slope`` times a move's L1 norm (each component of
        its gradient is a blend of its cell's edge differences along that
        axis): the bound :class:`~hybrid.elastic.contact.FieldContact` uses to
        skip reads."""
        v = self.values
        return float(max(np.abs(np.diff(v, axis=a)).max(initial=0.0) for a in range(3))
                     / self.spacing)

    @property
    def clearance(self) -> float:
        """m: how far from the surface every point outside the grid is, at
        least (a point outside is farther from the surface than where its
        nearest surface point's segment crosses the border; that crossing is
        within 0.71 spacings of a border node, and the distance's slope is 1:
        the least value on the border less a spacing)."""
        v = self.values
        return float(min(v[0].min(), v[-1].min(), v[:, 0].min(), v[:, -1].min(),
                         v[:, :, 0].min(), v[:, :, -1].min())) - self.spacing

    def contains(self, points) -> np.ndarray:
        """``(n,)`` whether each point (field frame) lies inside the grid."""
        p = np.asarray(points, float)
        return np.all((p >= self.origin) & (p <= self.upper), axis=-1)

    def sample(self, points) -> tuple[np.ndarray, np.ndarray]:
        """``(phi (n,), gradient (n, 3))`` trilinear at ``points (n, 3)`` in the
        field's frame (clamped to the grid: see :meth:`contains`)."""
        p = np.asarray(points, float).reshape(-1, 3)
        f = (p - self.origin) / self.spacing
        hi = np.array(self.values.shape) - 2
        i = np.clip(np.floor(f).astype(np.int64), 0, hi)
        u = np.clip(f - i, 0.0, 1.0)
        v = self.values
        c = np.empty((len(p), 2, 2, 2))
        for a in (0, 1):
            for b in (0, 1):
                for e in (0, 1):
                    c[:, a, b, e] = v[i[:, 0] + a, i[:, 1] + b, i[:, 2] + e]
        wx, wy, wz = (np.stack([1.0 - u[:, d], u[:, d]], axis=1) for d in range(3))
        phi = np.einsum("nabe,na,nb,ne->n", c, wx, wy, wz)
        dx = np.einsum("nbe,nb,ne->n", c[:, 1] - c[:, 0], wy, wz)
        dy = np.einsum("nae,na,ne->n", c[:, :, 1] - c[:, :, 0], wx, wz)
        dz = np.einsum("nab,na,nb->n", c[:, :, :, 1] - c[:, :, :, 0], wx, wy)
        return phi, np.stack([dx, dy, dz], axis=1) / self.spacing


_FIELDS: dict = {}


def bone_field(mesh, spacing: float, reach: float = 0.0) -> DistanceField:
    """The :class:`DistanceField` of a closed mesh (``vertices``, ``faces``; m)
    whose grid reaches at least ``reach`` (m; and 2 cm, and 2 spacings) past
    the mesh's box, built once per process for each mesh, spacing and reach
    (the scenes that share a bone share its field)."""
    v = np.ascontiguousarray(mesh.vertices, float)
    f = np.ascontiguousarray(mesh.faces, np.int64)
    margin = max(0.02, 2 * spacing, float(reach))
    key = (hash(v.tobytes()), hash(f.tobytes()), v.shape, f.shape, float(spacing), margin)
    if key not in _FIELDS:
        _FIELDS[key] = DistanceField.from_surface(v[f], spacing, margin)
    return _FIELDS[key]


#: grid spacings from the surface within which the distance is the exact one
#: to the nearest of the nearest samples' triangles
BAND = 4


def _surface_samples(corners: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """``(points (n, 3), triangle (n,))``: a barycentric lattice on every
    triangle with its edges cut into pieces no longer than ``step``."""
    edge = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)
    cuts = np.maximum(1, np.ceil(edge / step).astype(int))
    points, owner = [], []
    for k in np.unique(cuts):  # a few lattice sizes
        tri = np.flatnonzero(cuts == k)
        i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        keep = i + j <= k
        b = np.stack([i[keep], j[keep]], axis=1) / k  # (m, 2) weights of corners 1 and 2
        c = corners[tri]
        pts = (c[:, None, 0] + b[None, :, :1] * (c[:, None, 1] - c[:, None, 0])
               + b[None, :, 1:] * (c[:, None, 2] - c[:, None, 0]))
        points.append(pts.reshape(-1, 3))
        owner.append(np.repeat(tri, len(b)))
    return np.concatenate(points), np.concatenate(owner)


def winding(points: np.ndarray, corners: np.ndarray, budget: int = 2_000_000) -> np.ndarray:
    """:func:`~hybrid.elastic.geometry.winding_numbers` of ``points`` about
    ``corners`` (compiled where numba is; else a block of points at a time,
    ``budget`` point-triangle pairs each: bounded memory)."""
    if kernels.available():
        out = np.empty(len(points))
        kernels.winding_numbers(np.ascontiguousarray(points, float),
                                np.ascontiguousarray(corners, float), out)
        return out
    step = max(1, budget // len(corners))
    return np.concatenate([winding_numbers(points[i:i + step], corners)
                           for i in range(0, len(points), step)] or [np.zeros(0)])


def _exact_distances(points: np.ndarray, corners: np.ndarray, first: np.ndarray) -> np.ndarray:
    """``(n,)`` each point's exact distance to the surface (compiled:
    :func:`hybrid.elastic.kernels.surface_distances`), ``first`` a triangle
    near each to start from."""
    centre = corners.mean(axis=1)
    radius = np.linalg.norm(corners - centre[:, None], axis=2).max(axis=1)
    out = np.empty(len(points))
    kernels.surface_distances(np.ascontiguousarray(points), np.ascontiguousarray(corners),
                              np.ascontiguousarray(centre), np.ascontiguousarray(radius),
                              np.ascontiguousarray(first, np.int64), out)
    return out


def _near_distances(grid, corners, samples, owner, tri, vox, spacing) -> np.ndarray:
    """``(n,)`` the distances without numba (approximate): within :data:`BAND`
    spacings of the surface the exact one to the nearest of the triangles of
    the grid point's 8 nearest samples (scipy's k-d tree), farther out the one
    to ``tri``, its nearest surface voxel's triangle (off by up to about half
    a spacing)."""
    from scipy.spatial import cKDTree
    tri = tri.copy()
    band = np.flatnonzero(vox <= BAND)
    dist, idx = cKDTree(samples).query(grid[band], k=8, distance_upper_bound=(BAND + 1) * spacing)
    cand = np.where(np.isfinite(dist), owner[np.minimum(idx, len(owner) - 1)], tri[band][:, None])
    c = corners[cand]
    q = closest_on_triangles(grid[band][:, None], c[:, :, 0], c[:, :, 1], c[:, :, 2])
    best = np.linalg.norm(grid[band][:, None] - q, axis=2).argmin(axis=1)
    tri[band] = cand[np.arange(len(band)), best]
    c = corners[tri]
    return np.linalg.norm(grid - closest_on_triangles(grid, c[:, 0], c[:, 1], c[:, 2]), axis=1)
