"""What rendering needs to know about a run, from a results file or live.

:class:`Topology` is static (cells, which are fat, which belong to which
muscle, rest shapes, bone meshes); a frame is ``vert_pos (nvert, 3)`` plus the
bodies' poses. Both come from an HDF5 results file (:func:`from_results`) or
from a running simulator (:func:`from_scene_model`), so stills, videos and
mesh sequences are drawn by the same code either way.

A topology may hold smooth render surfaces (:attr:`Topology.surfaces`, from
:mod:`hybrid.anatomy.render_surfaces`): each is bound to its tissue's cell
vertices once (:meth:`Topology.binding`, :mod:`hybrid.render.binding`) and
held on their side of each bent hinge (:attr:`Topology.folds`,
:mod:`hybrid.render.fold`): :meth:`Topology.carried` gives a surface at a
frame, :meth:`Topology.fold_frames` the planes of the frame's body poses.
"""

from __future__ import annotations

import dataclasses
import functools
import json

import numpy as np
import scipy.sparse as sp

from ..anatomy.render_surfaces import SKIN, RenderSurface
from ..anatomy.surface import SKIN_QUAD, prism_rings, tube_faces
from . import fold
from .binding import Binding, bind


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
    #: name (``skin`` or a muscle) -> its smooth render surface at rest (none:
    #: only the cells can be drawn)
    surfaces: dict = dataclasses.field(default_factory=dict)
    #: the moving hinges' fold planes (:mod:`hybrid.render.fold`; none: the
    #: surfaces are drawn as the cells carry them)
    folds: list = dataclasses.field(default_factory=list)

    def surface_cells(self, name: str) -> np.ndarray:
        """The cells that carry render surface ``name``: the fat cells for the
        skin, a muscle's own cells for it."""
        return self.fat_cells if name == SKIN else self.muscle_cells[name]

    _bindings: dict = dataclasses.field(default_factory=dict, repr=False)

    def binding(self, name: str) -> Binding:
        """Render surface ``name`` bound to its cells' vertices (made once)."""
        if name not in self._bindings:
            cells = self.surface_cells(name)
            verts = np.unique(np.concatenate([self.cell_vertices(c) for c in cells]))
            self._bindings[name] = bind(self.surfaces[name].vertices, self.vert_rest, verts)
        return self._bindings[name]

    _fold_bindings: dict = dataclasses.field(default_factory=dict, repr=False)

    def fold_frames(self, body_pos: np.ndarray, body_rot: np.ndarray) -> np.ndarray:
        """The fold planes at a frame's body poses (:func:`hybrid.render.fold.frames`)."""
        return fold.frames(self.folds, self.body_names, self.body_origin, body_pos, body_rot)

    def carried(self, name: str, vert_pos: np.ndarray, folds: np.ndarray,
                out: np.ndarray | None = None) -> np.ndarray:
        """``(n, 3)`` render surface ``name`` at the frame ``vert_pos``: carried
        by its cells (:meth:`binding`) and held by the frame's fold planes
        ``folds`` (:meth:`fold_frames`)."""
        y = self.binding(name).deform(vert_pos, out)
        if self.folds:
            if name not in self._fold_bindings:
                self._fold_bindings[name] = fold.bind(self.surfaces[name].vertices, self.folds)
            fold.apply(y, self._fold_bindings[name], folds)
        return y

    @functools.cached_property
    def fat_vertex_mean(self) -> sp.csr_matrix:
        """``(nvert, nfat)``: a fat-cell value -> the mean over each vertex's fat cells."""
        rows = np.concatenate([self.cell_vertices(c) for c in self.fat_cells])
        cols = np.repeat(np.arange(len(self.fat_cells)), self.cell_nvert[self.fat_cells])
        m = sp.csr_matrix((np.ones(len(rows)), (rows, cols)),
                          shape=(len(self.vert_rest), len(self.fat_cells)))
        n = np.asarray(m.sum(axis=1)).ravel()
        return sp.diags(1.0 / np.maximum(n, 1.0)) @ m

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
                        "gravity_direction", (0.0, 0.0, -1.0)), float),
                    surfaces={name: RenderSurface(name, g["vertices"][()], g["faces"][()])
                              for name, g in f.get("surfaces", {}).items()},
                    folds=_file_folds(f))


def _file_folds(f) -> list:
    """The fold planes of a results file's joints (files before the joints'
    ``parent`` and ``segment_end`` attributes have none)."""
    return fold.planes([(g.attrs["parent"], g.attrs["body"], g.attrs["point"], g.attrs["axis"],
                         g.attrs["segment_end"]) for g in f["joints"].values()
                        if "parent" in g.attrs and "segment_end" in g.attrs])


def fold_joints(sm) -> dict:
    """``{joint: (parent body, child body, point, axis, segment end)}``: what
    the fold planes of a simulator's moving hinges are made from
    (:func:`hybrid.render.fold.planes`; a results file stores it per joint),
    the hinges on the world left out."""
    return {h.name: (sm.body_names[h.parent], sm.body_names[h.body], h.point, h.axis,
                     fold.segment_end(h.point, sm.body_origin[h.distal]))
            for h in sm.hinges if h.parent >= 0}


def scene_folds(sm) -> list:
    """The fold planes of a simulator's moving hinges (:func:`fold_joints`)."""
    return fold.planes(list(fold_joints(sm).values()))


def scene_surfaces(scene, muscles, fat: bool) -> dict:
    """The render surfaces of ``scene``'s anatomy (cached with the model,
    :func:`hybrid.anatomy.cache.surfaces`) that its ``muscles`` and, with
    ``fat``, its skin need."""
    from ..anatomy import cache
    from ..anatomy.render_surfaces import SurfaceSettings
    from ..anatomy.sources import source
    a = scene.anatomy
    every = cache.surfaces(source(a.source), SurfaceSettings(
        a.skin_triangles, a.muscle_triangles, a.surface_smoothing))
    keep = set(muscles) | ({SKIN} if fat else set())
    return {n: s for n, s in every.items() if n in keep}


def scene_bones(sm) -> dict:
    """``{bone: (vertices, faces, body name)}``: the bones a simulator's
    scene draws (:class:`~hybrid.build.SceneModel`): its anatomy's own
    meshes where it has them (MyoLeg's, the whole foot:
    :meth:`hybrid.anatomy.sources.AnatomySource.render_bones`), else the
    ones sliced from its labels, which the physics uses either way; only
    the bones the scene has."""
    from ..anatomy.sources import source
    from ..skeleton.leg import BONE_BODY
    own = source(sm.scene.anatomy.source).render_bones() or {}
    out = {}
    for name, mesh in sm.tissue.bone_meshes.items():
        verts, faces = own.get(name, (mesh.vertices, mesh.faces))
        out[name] = (np.asarray(verts, float), np.asarray(faces), BONE_BODY.get(name, name))
    return out


def from_scene_model(sm, surfaces: bool = True) -> Topology:
    """Topology of a simulator's :class:`~hybrid.build.SceneModel` (with its
    render surfaces unless ``surfaces`` is false)."""
    cm = sm.cell
    names = sm.muscles.names
    cells = {n: np.flatnonzero(sm.muscles.cell_muscle == i) for i, n in enumerate(names)}
    bones = scene_bones(sm)
    return Topology(vert_rest=cm.vert_rest, cell_adr=cm.cell_adr, cell_nvert=cm.cell_nvert,
                    slot_vert=cm.slot_vert, slot_rest=cm.slot_rest,
                    fat_cells=np.flatnonzero(sm.cell_kind == "fat"), muscle_names=names,
                    active={names[i] for i in sm.muscles.active}, muscle_cells=cells,
                    bones=bones, body_names=list(sm.body_names), body_origin=sm.body_origin,
                    first_joint_point=sm.first_joint.point,
                    joint_body={h.name: sm.body_names[h.body] for h in sm.hinges},
                    down=np.asarray(sm.scene.body.gravity_direction, float),
                    surfaces=scene_surfaces(sm.scene, names, bool(np.any(sm.cell_kind == "fat")))
                    if surfaces else {}, folds=scene_folds(sm))
