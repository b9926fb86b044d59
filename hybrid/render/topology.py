"""What rendering needs to know about a run, from a results file or live.

:class:`Topology` is static (cells, which are fat, which belong to which
muscle, rest shapes, bone meshes); a frame is ``vert_pos (nvert, 3)`` plus the
bodies' poses. Both come from an HDF5 results file (:func:`from_results`) or
from a running simulator (:func:`from_scene_model`), so stills, videos and
mesh sequences are drawn by the same code either way.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from ..anatomy.surface import SKIN_QUAD, prism_rings, tube_faces


@dataclasses.dataclass(eq=False)
class Topology:
    """Static data of a run (shapes: ``nvert``, ``ncell``, ``nslot`` of the cell model)."""

    vert_rest: np.ndarray  # (nvert, 3)
    cell_adr: np.ndarray  # (ncell,)
    cell_nvert: np.ndarray  # (ncell,)
    slot_vert: np.ndarray  # (nslot,)
    slot_rest: np.ndarray  # (nslot, 3)
    fat_cells: np.ndarray  # (nfat,)
    muscle_names: list
    active: set
    muscle_cells: dict  # name -> (m,) cell indices in stack order
    bones: dict  # name -> (vertices (n, 3), faces (f, 3), body name)
    body_names: list
    body_origin: np.ndarray  # (nbody, 3) body frame origins at the reference pose
    first_joint_point: np.ndarray  # (3,) the first moving joint's centre, m
    #: moving joint -> the body it moves (its origin is the joint's centre)
    joint_body: dict = dataclasses.field(default_factory=dict)
    #: (3,) the direction of gravity in the leg's frame (the scene's
    #: ``[body] gravity_direction``): renders turn it to point down
    down: np.ndarray = dataclasses.field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))

    def cell_vertices(self, c: int) -> np.ndarray:
        a = self.cell_adr[c]
        return self.slot_vert[a:a + self.cell_nvert[c]]

    def skin_quads(self) -> np.ndarray:
        """``(nfat, 4)`` vertex ids of every fat cell's skin face."""
        return np.array([self.cell_vertices(c)[SKIN_QUAD] for c in self.fat_cells],
                        np.int64).reshape(-1, 4)

    def muscle_surface(self, name: str) -> tuple[np.ndarray, list]:
        """``(faces (nf, 3), rings)``; faces index ``vert_pos`` extended by two cap
        centres (``nvert``, ``nvert + 1``) that the caller appends."""
        rings = prism_rings([self.cell_vertices(c) for c in self.muscle_cells[name]])
        return tube_faces(rings, len(self.vert_rest)), rings


def from_results(f) -> Topology:
    """Topology of an open results file (:func:`hybrid.results.open_file`)."""
    t = f["tissue"]
    names = json.loads(t.attrs["muscle_names"])
    tissue_names = [n.decode() for n in t["tissue_names"][()]]
    cell_tissue = t["cell_tissue"][()]
    cells = {n: np.flatnonzero(cell_tissue == tissue_names.index(n)) for n in names}
    bones = {name: (g["vertices"][()], g["faces"][()], g.attrs["body"])
             for name, g in f["bones"].items()}
    return Topology(vert_rest=t["vert_rest"][()], cell_adr=t["cell_adr"][()],
                    cell_nvert=t["cell_nvert"][()], slot_vert=t["slot_vert"][()],
                    slot_rest=t["slot_rest"][()], fat_cells=t["fat_cells"][()],
                    muscle_names=names, active=set(json.loads(t.attrs["active_muscles"])),
                    muscle_cells=cells, bones=bones,
                    body_names=[n.decode() for n in f["bodies/names"][()]],
                    body_origin=f["bodies/origin"][()],
                    first_joint_point=np.asarray(f["bodies"].attrs["hinge_point"]),
                    joint_body={j: str(g.attrs["body"]) for j, g in f["joints"].items()
                                if "body" in g.attrs},
                    down=np.asarray(json.loads(f.attrs["scene_json"])["body"].get(
                        "gravity_direction", (0.0, 0.0, -1.0)), float))


def from_scene_model(sm) -> Topology:
    """Topology of a simulator's :class:`~hybrid.build.SceneModel`."""
    from ..skeleton.leg import BONE_BODY
    cm = sm.cell
    names = sm.muscles.names
    cells = {n: np.flatnonzero(sm.muscles.cell_muscle == i) for i, n in enumerate(names)}
    bones = {n: (np.asarray(m.vertices), np.asarray(m.faces), BONE_BODY.get(n, n))
             for n, m in sm.tissue.bone_meshes.items()}
    return Topology(vert_rest=cm.vert_rest, cell_adr=cm.cell_adr, cell_nvert=cm.cell_nvert,
                    slot_vert=cm.slot_vert, slot_rest=cm.slot_rest,
                    fat_cells=np.flatnonzero(sm.cell_kind == "fat"), muscle_names=names,
                    active={names[i] for i in sm.muscles.active}, muscle_cells=cells,
                    bones=bones, body_names=list(sm.body_names), body_origin=sm.body_origin,
                    first_joint_point=sm.first_joint.point,
                    joint_body={h.name: sm.body_names[h.body] for h in sm.hinges},
                    down=np.asarray(sm.scene.body.gravity_direction, float))
