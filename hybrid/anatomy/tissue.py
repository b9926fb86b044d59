"""The tissue model: vertices, cells by tissue, vertex classes, bone meshes.

Produced by :func:`hybrid.anatomy.build.build_tissues` from a label volume;
consumed by the elastic layer (:meth:`TissueModel.to_cell_model`) and the
skeleton (``bone_meshes``). SI units.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..elastic import CellModel, CellModelBuilder
from ..elastic.geometry import boundary_triangles, signed_volumes
from .table import TissueTable

# vertex class bits (``vert_class``)
SKIN = 1  #: fat vertex on the body surface
FAT_SHARED_MUSCLE = 2  #: inner fat vertex merged with a muscle vertex
FAT_SHARED_BONE = 4  #: inner fat vertex merged with a bone vertex (rides on it)
FAT_FREE = 8  #: inner fat vertex shared with nothing
MUSCLE_END = 16  #: muscle vertex of its origin or insertion slice (rides on that bone)
MUSCLE_SHARED_MUSCLE = 32  #: muscle vertex merged with another muscle's
MUSCLE_SHARED_FAT = 64  #: muscle vertex merged with a fat vertex
MUSCLE_SHARED_BONE = 128  #: muscle vertex merged with a bone vertex (rides on it)

CLASS_NAMES = {SKIN: "skin", FAT_SHARED_MUSCLE: "fat_shared_muscle",
               FAT_SHARED_BONE: "fat_shared_bone", FAT_FREE: "fat_free_interior",
               MUSCLE_END: "muscle_end", MUSCLE_SHARED_MUSCLE: "muscle_shared_muscle",
               MUSCLE_SHARED_FAT: "muscle_shared_fat", MUSCLE_SHARED_BONE: "muscle_shared_bone"}

#: the paper's Table 1
PAPER_COUNTS = {"bones": 6, "muscles": 28, "muscle_cells": 292, "muscle_nodes": 2998,
                "fat_cells": 540, "fat_nodes": 4320, "shared_vertices": 873}


@dataclasses.dataclass(eq=False)
class TissueModel:
    """Cells built from slices.

    Attributes:
        table: the tissue table.
        vert_pos: ``(nvert, 3)`` rest positions, m.
        vert_bone: ``(nvert,)`` index into ``table.bones`` of the bone a vertex
            rides on, or -1 for a vertex the elastic layer integrates.
        vert_class: ``(nvert,)`` OR of the class bits above.
        vert_members: ``(nvert,)`` number of tissue polygon vertices merged
            into each vertex (1 = not shared).
        cell_verts: ``(ncell,)`` list of int arrays (prism order: bottom
            polygon counter-clockwise seen from +z, then top).
        cell_tissue: ``(ncell,)`` index into ``table.tissues``.
        cell_axis: ``(ncell, 3)`` unit long axis (muscle origin-insertion
            direction; +z for fat cells).
        slice_z: ``(nslice,)`` heights of the slices used, m.
        bone_meshes: bone name -> ``hybrid.anatomy.mesh.Mesh`` in world coordinates, m.
        shared_members: for each shared vertex (``vert_members > 1``), the
            names of the tissues merged into it.
        slice_index: ``(nslice,)`` index in the label volume of each slice used.
        slice_polygons: per slice used, tissue name -> ``(n, 2)`` polygon
            ``(x, y)`` before merging, m (for drawing the construction).
        fat_rings: per slice used, ``(inner (n, 2), outer (n, 2))`` or None.
    """

    table: TissueTable
    vert_pos: np.ndarray
    vert_bone: np.ndarray
    vert_class: np.ndarray
    vert_members: np.ndarray
    cell_verts: list
    cell_tissue: np.ndarray
    cell_axis: np.ndarray
    slice_z: np.ndarray
    bone_meshes: dict
    shared_members: dict
    slice_index: np.ndarray
    slice_polygons: list
    fat_rings: list

    @property
    def nvert(self) -> int:
        return len(self.vert_pos)

    @property
    def ncell(self) -> int:
        return len(self.cell_verts)

    def tissue_cells(self, name: str) -> np.ndarray:
        """Indices of the cells of one tissue."""
        idx = [i for i, t in enumerate(self.table.tissues) if t.name == name]
        if not idx:
            raise KeyError(f"no tissue named {name!r}")
        return np.flatnonzero(self.cell_tissue == idx[0])

    def kind_cells(self, kind: str) -> np.ndarray:
        kinds = np.array([t.kind for t in self.table.tissues])
        return np.flatnonzero(kinds[self.cell_tissue] == kind)

    def cell_volumes(self) -> np.ndarray:
        """``(ncell,)`` rest volumes, m^3."""
        tv, tc = boundary_triangles(self.cell_verts)
        return signed_volumes(self.vert_pos, tv, tc, self.ncell)

    def counts(self) -> dict:
        """Model size as the paper counts it (nodes = cell-vertex slots)."""
        muscle = self.kind_cells("muscle")
        fat = self.kind_cells("fat")
        present = {self.table.tissues[i].name for i in np.unique(self.cell_tissue)}
        return {
            "bones": len(self.bone_meshes),
            "muscles": sum(1 for m in self.table.muscles if m.name in present),
            "muscle_cells": int(len(muscle)),
            "muscle_nodes": int(sum(len(self.cell_verts[c]) for c in muscle)),
            "fat_cells": int(len(fat)),
            "fat_nodes": int(sum(len(self.cell_verts[c]) for c in fat)),
            "shared_vertices": int(np.count_nonzero(self.vert_members > 1)),
        }

    def counts_table(self) -> str:
        """The counts beside the paper's Table 1, as text."""
        c = self.counts()
        lines = [f"{'item':<16} {'this model':>10} {'paper':>7}"]
        for k, v in c.items():
            lines.append(f"{k:<16} {v:>10} {PAPER_COUNTS[k]:>7}")
        lines.append("(nodes are cell-vertex slots, as the paper counts them)")
        return "\n".join(lines)

    def to_cell_model(self, stiffness, density, gravity=(0.0, 0.0, -9.81),
                      cells=None, volume_stiffness=0.0) -> tuple[CellModel, np.ndarray, np.ndarray]:
        """Build the elastic layer's model.

        Args:
            stiffness: k per chosen cell, N/m (``(len(cells),)`` or a scalar).
            density: kg/m^3 per chosen cell (or a scalar); cell mass is
                density times rest volume.
            gravity: m/s^2.
            cells: optional subset of cell indices (e.g. no fat); vertices not
                used by any chosen cell are left out.
            volume_stiffness: kappa per chosen cell, N/m^5 (or a scalar).

        Returns:
            ``(model, vert_index, cell_index)``: the cell model, and for each of
            its vertices and cells the index in this tissue model.
        """
        cells = np.arange(self.ncell) if cells is None else np.asarray(cells, np.int64)
        k = np.broadcast_to(np.asarray(stiffness, float), (len(cells),))
        rho = np.broadcast_to(np.asarray(density, float), (len(cells),))
        kvol = np.broadcast_to(np.asarray(volume_stiffness, float), (len(cells),))
        vol = self.cell_volumes()[cells]
        used = np.unique(np.concatenate([self.cell_verts[c] for c in cells])) if len(cells) \
            else np.zeros(0, np.int64)
        remap = np.full(self.nvert, -1, np.int64)
        remap[used] = np.arange(len(used))
        b = CellModelBuilder(gravity=gravity)
        b.add_vertices(self.vert_pos[used], kinematic=self.vert_bone[used] >= 0)
        for c, kc, m, kv in zip(cells, k, rho * np.abs(vol), kvol):
            b.add_cell(remap[self.cell_verts[c]], kc, m, group=int(self.cell_tissue[c]),
                       volume_stiffness=kv)
        return b.finalize(), used, cells
