"""Surfaces of the tissue model: muscle hulls, the skin, per-cell skin faces.

Faces index the tissue model's vertices, so the same topology draws the rest
shape and every simulated frame (``vert_pos`` of a frame in place of the rest
positions). Triangles are oriented outward.
"""

from __future__ import annotations

import numpy as np
import trimesh

from .tissue import TissueModel

#: slots of a fat cell's skin face (outer vertices), counter-clockwise seen
#: from outside: bottom s, bottom s+1, top s+1, top s
SKIN_QUAD = np.array([1, 2, 6, 5])


def _cap(ring: np.ndarray, centre: int, flip: bool) -> list:
    n = len(ring)
    tris = [(centre, ring[(j + 1) % n], ring[j]) for j in range(n)]
    return [(a, c, b) for a, b, c in tris] if flip else tris


def muscle_faces(tm: TissueModel, name: str, cap_vertex_base: int) -> tuple[np.ndarray, np.ndarray]:
    """Closed surface of one muscle.

    Returns ``(faces (nf, 3), cap_centres (2,))``: the faces index the tissue
    vertices plus two extra cap-centre vertices numbered ``cap_vertex_base``
    and ``cap_vertex_base + 1`` (the centroids of the end polygons; see
    :func:`cap_centres`).
    """
    cells = tm.tissue_cells(name)
    cv = [tm.cell_verts[c] for c in cells]
    n = len(cv[0]) // 2
    rings = [c[:n] for c in cv] + [cv[-1][n:]]
    faces = []
    for lo, hi in zip(rings[:-1], rings[1:]):
        for j in range(n):
            q = (j + 1) % n
            faces += [(lo[j], lo[q], hi[q]), (lo[j], hi[q], hi[j])]
    faces += _cap(rings[0], cap_vertex_base, flip=False)
    faces += _cap(rings[-1], cap_vertex_base + 1, flip=True)
    return np.array(faces, np.int64), np.array([rings[0], rings[-1]], dtype=object)


def skin_faces(tm: TissueModel) -> np.ndarray:
    """``(nfat, 4)`` the skin quad of every fat cell (vertex ids), in fat-cell order."""
    fat = tm.kind_cells("fat")
    return np.array([tm.cell_verts[c][SKIN_QUAD] for c in fat], np.int64).reshape(-1, 4)


def skin_mesh(tm: TissueModel, vert_pos: np.ndarray | None = None) -> trimesh.Trimesh:
    """Closed skin surface (side quads split in two, end rings capped)."""
    pos = tm.vert_pos if vert_pos is None else vert_pos
    quads = skin_faces(tm)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    if not len(quads):
        raise ValueError("this tissue model has no fat, so no skin")
    nray = len(quads) // (len(tm.slice_z) - 1)  # fat cells come slice gap by slice gap
    bottom = quads[:nray, 0]
    top = quads[-nray:, 3]
    extra = np.array([pos[bottom].mean(0), pos[top].mean(0)])
    nv = len(pos)
    caps = _cap(bottom, nv, flip=False) + _cap(top, nv + 1, flip=True)
    verts = np.concatenate([pos, extra])
    mesh = trimesh.Trimesh(verts, np.concatenate([tris, np.array(caps)]), process=False)
    mesh.remove_unreferenced_vertices()
    return mesh


def muscle_mesh(tm: TissueModel, name: str, vert_pos: np.ndarray | None = None) -> trimesh.Trimesh:
    pos = tm.vert_pos if vert_pos is None else vert_pos
    faces, ends = muscle_faces(tm, name, len(pos))
    extra = np.array([pos[list(ends[0])].mean(0), pos[list(ends[1])].mean(0)])
    mesh = trimesh.Trimesh(np.concatenate([pos, extra]), faces, process=False)
    mesh.remove_unreferenced_vertices()
    return mesh
