"""Smooth render surfaces from the label volume: what a person sees.

The simulation's cells are coarse (one ring of polygons every ~25 mm); the
label volume they are built from is fine (1 x 1 x 5 mm voxels). For the skin
(the outer surface of everything labelled) and every muscle,
:func:`extract` makes a closed triangle surface at the volume's full
resolution:

1. the tissue's voxels, cropped to their box, are blurred by a Gaussian of
   :data:`BLUR_MM` (so the 5-mm slice steps become a slope, not stairs) and
   cut at 1/2 by marching cubes (PyMCubes);
2. decimated to the budget (quadric error, ``fast-simplification``);
3. smoothed by Taubin's filter (lambda/mu: no shrinking; trimesh), and
   its vertex normals are those of the deformed surface, made per frame by
   the renderer;
4. a muscle is then kept :data:`MUSCLE_INSIDE` inside the skin, where the
   anatomy has one (where a
   belly reaches the labelled boundary, its blurred, decimated surface and
   the skin's would cross by a millimetre or two and show through it).

A surface is built once per anatomy and settings and kept in the model
cache (:mod:`hybrid.anatomy.cache`). It is carried by the cells when drawn
(:mod:`hybrid.render.binding`). Bones keep the tissue model's meshes.

Settings (``[anatomy]`` in a scene, :class:`SurfaceSettings`): the skin's
and each muscle's triangle budgets and the smoothing passes.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage

from ..rules import Number, rules_of
from ..rules import field as _f

#: the skin's surface name (muscles are named as their tissues)
SKIN = "skin"
#: the blur before marching cubes, per axis (slice, row, column), mm
BLUR_MM = (3.5, 1.2, 1.2)
#: m: how far inside the skin every muscle surface is kept
MUSCLE_INSIDE = 1.5e-3


@dataclasses.dataclass(frozen=True)
class SurfaceSettings:
    """Triangle budgets and smoothing of the render surfaces."""

    skin_triangles: int = _f(40_000, Number(500, 500_000, integer=True, unit="triangles"))
    muscle_triangles: int = _f(2_000, Number(100, 50_000, integer=True, unit="triangles"))
    smoothing: int = _f(10, Number(0, 200, integer=True, unit="passes"))

    def __post_init__(self):
        for name, rule in rules_of(SurfaceSettings).items():
            rule.check(getattr(self, name), name)


@dataclasses.dataclass(frozen=True, eq=False)
class RenderSurface:
    """One closed surface at rest: ``vertices (n, 3)`` m, ``faces (f, 3)``
    (counter-clockwise seen from outside)."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self):
        v = np.ascontiguousarray(self.vertices, np.float64)
        f = np.ascontiguousarray(self.faces, np.int32)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"surface {self.name!r}: vertices must be (n, 3) and faces (f, 3)")
        if len(f) and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError(f"surface {self.name!r}: a face names a vertex it does not have")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)


def _mesh_of(mask: np.ndarray, volume, target: int, passes: int, what: str) -> RenderSurface:
    import fast_simplification
    import mcubes
    import trimesh
    where = np.argwhere(mask)
    if len(where) == 0:
        raise ValueError(f"{what} yields no surface: it has no voxels in the label volume "
                         f"(check its label in the tissue table)")
    sp = np.asarray(volume.spacing, float)
    sigma = np.asarray(BLUR_MM) * 1e-3 / sp
    pad = np.ceil(3 * sigma).astype(int) + 2
    lo, hi = where.min(0), where.max(0) + 1
    box = np.zeros(tuple(hi - lo + 2 * pad), np.float32)
    box[tuple(slice(p, p + h - l) for p, l, h in zip(pad, lo, hi))] = \
        mask[tuple(slice(l, h) for l, h in zip(lo, hi))]
    field = ndimage.gaussian_filter(box, sigma, mode="constant")
    v, f = mcubes.marching_cubes(field, 0.5)
    if len(f) < 4:
        raise ValueError(f"{what} yields no surface: its region is thinner than the blur "
                         f"({BLUR_MM} mm)")
    kij = (v + lo - pad) * sp  # (slice, row, col) in metres from voxel [0, 0, 0]
    verts = np.asarray(volume.origin, float) + kij[:, [2, 1, 0]]
    faces = f[:, [0, 2, 1]]  # (k, i, j) -> (x, y, z) mirrors the order: outward again
    mesh = trimesh.Trimesh(verts, faces, process=True)
    if len(mesh.faces) > target:
        vd, fd = fast_simplification.simplify(mesh.vertices, mesh.faces,
                                              target_reduction=1.0 - target / len(mesh.faces))
        mesh = trimesh.Trimesh(vd, fd, process=True)
    if passes:
        trimesh.smoothing.filter_taubin(mesh, lamb=0.5, nu=0.53, iterations=passes)
    if mesh.volume < 0:
        mesh.invert()
    return RenderSurface(what, mesh.vertices, mesh.faces)


def _vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def keep_inside(surface: RenderSurface, skin: RenderSurface,
                margin: float = MUSCLE_INSIDE) -> RenderSurface:
    """``surface`` with every vertex at least ``margin`` inside ``skin``
    (its depth judged against the nearest skin vertex and its normal: the
    skin is fine, a few millimetres between vertices), moved along that
    normal."""
    from scipy.spatial import cKDTree
    normal = _vertex_normals(skin.vertices, skin.faces)
    _, j = cKDTree(skin.vertices).query(surface.vertices)
    out = np.einsum("ij,ij->i", surface.vertices - skin.vertices[j], normal[j])
    push = np.maximum(out + margin, 0.0)
    return RenderSurface(surface.name, surface.vertices - push[:, None] * normal[j],
                         surface.faces)


def extract(volume, table, settings: SurfaceSettings = SurfaceSettings(),
            names=None) -> dict:
    """``{name: RenderSurface}``: the skin (where the table has fat) and each
    muscle of ``table`` in ``volume`` (or only ``names``). A tissue without
    voxels is a ValueError naming it."""
    labels = volume.labels
    out = {}
    muscles = [t for t in table.muscles if names is None or t.name in names]
    if any(t.kind == "fat" for t in table.tissues) and (names is None or SKIN in names):
        out[SKIN] = _mesh_of(labels > 0, volume, settings.skin_triangles, settings.smoothing,
                             SKIN)
    for t in muscles:  # kept inside the skin where the anatomy has one (fat)
        m = _mesh_of(labels == t.label, volume, settings.muscle_triangles, settings.smoothing,
                     t.name)
        out[t.name] = keep_inside(m, out[SKIN]) if SKIN in out else m
    return out
