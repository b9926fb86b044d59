"""Surfaces of the tissue model: muscle hulls, the skin, per-cell skin faces.

Faces index the tissue model's vertices, so the same topology draws the rest
shape and every simulated frame (``vert_pos`` of a frame in place of the rest
positions). Triangles are oriented outward.
"""

from __future__ import annotations

import numpy as np

from .tissue import TissueModel

#: slots of a fat cell's skin face (outer vertices), counter-clockwise seen
#: from outside: bottom s, bottom s+1, top s+1, top s
SKIN_QUAD = np.array([1, 2, 6, 5])


def _cap(ring: np.ndarray, centre: int, flip: bool) -> list:
    n = len(ring)
    tris = [(centre, ring[(j + 1) % n], ring[j]) for j in range(n)]
    return [(a, c, b) for a, b, c in tris] if flip else tris


def prism_rings(cell_verts: list) -> list:
    """The polygons of a stack of prisms (cells in order along the stack): each
    cell's bottom polygon, then the last cell's top."""
    n = len(cell_verts[0]) // 2
    return [np.asarray(c[:n]) for c in cell_verts] + [np.asarray(cell_verts[-1][n:])]


def tube_faces(rings: list, cap_vertex_base: int) -> np.ndarray:
    """``(nf, 3)`` outward triangles of a closed tube through ``rings`` (vertex
    ids, bottom to top), capped by two fans around extra vertices numbered
    ``cap_vertex_base`` (bottom centre) and ``cap_vertex_base + 1`` (top)."""
    n = len(rings[0])
    faces = []
    for lo, hi in zip(rings[:-1], rings[1:]):
        for j in range(n):
            q = (j + 1) % n
            faces += [(lo[j], lo[q], hi[q]), (lo[j], hi[q], hi[j])]
    faces += _cap(rings[0], cap_vertex_base, flip=False)
    faces += _cap(rings[-1], cap_vertex_base + 1, flip=True)
    return np.array(faces, np.int64)


def skin_faces(tm: TissueModel) -> np.ndarray:
    """``(nfat, 4)`` the skin quad of every fat cell (vertex ids), in fat-cell order."""
    fat = tm.kind_cells("fat")
    return np.array([tm.cell_verts[c][SKIN_QUAD] for c in fat], np.int64).reshape(-1, 4)


def skin_mesh(tm: TissueModel, vert_pos: np.ndarray | None = None):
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
    import trimesh  # analysis and export only: not on the simulation path
    mesh = trimesh.Trimesh(verts, np.concatenate([tris, np.array(caps)]), process=False)
    mesh.remove_unreferenced_vertices()
    return mesh


def muscle_mesh(tm: TissueModel, name: str, vert_pos: np.ndarray | None = None):
    """Closed surface of one muscle (its prisms' side faces, capped)."""
    pos = tm.vert_pos if vert_pos is None else vert_pos
    rings = prism_rings([tm.cell_verts[c] for c in tm.tissue_cells(name)])
    faces = tube_faces(rings, len(pos))
    extra = np.array([pos[rings[0]].mean(0), pos[rings[-1]].mean(0)])
    import trimesh
    mesh = trimesh.Trimesh(np.concatenate([pos, extra]), faces, process=False)
    mesh.remove_unreferenced_vertices()
    return mesh
