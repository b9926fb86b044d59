"""Splitting a cell model into stiff and soft parts (for multirate stepping).

A tissue model is rarely uniformly stiff: in the paper-model knee
(``knee_flexion_paper_model``: the drawn phantom, the paper's muscle model,
whose contracting cells carry the force) the four hamstrings (58 of 760
cells) have elastic modes of 4,800-12,100 rad/s (each cell's Gershgorin
bound, :func:`cell_frequencies`), everything else stays below 1,200 rad/s. An explicit step has to resolve the
fastest mode, so a uniform step pays for the few stiff cells on every cell.
:class:`~hybrid.elastic.integrators.MultirateSymplectic` instead subcycles
only the stiff cells; this module says which cells those are and cuts out the
sub-models each part is evaluated on.

* :func:`cell_frequencies` -- per cell, a Gershgorin bound on the frequency its
  own stiffness (shape and volume term) gives its lightest vertex (whose mass
  is the whole lumped mass, every cell sharing it included).
* :func:`stiff_cells` -- the cells whose bound exceeds ``threshold / dt``.
* :func:`submodel` -- the :class:`CellModel` of some cells over just their
  vertices (renumbered), each vertex keeping the mass and kinematic flag it
  has in the whole model, and the maps back.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .model import CellModel, _frozen


@dataclasses.dataclass(frozen=True, eq=False)
class SubModel:
    """Some cells of a model over their own vertices.

    Attributes:
        model: the sub-model (its vertex ``i`` is ``verts[i]`` of the whole).
        verts: ``(nvert_sub,)`` vertex ids in the whole model, ascending.
        cells: ``(ncell_sub,)`` cell ids in the whole model, ascending.
        slots: ``(nslot_sub,)`` slot ids in the whole model (its slot order).
        vert_map: ``(nvert,)`` sub-model id of every vertex of the whole, -1
            where it is not in the sub-model.
    """

    model: CellModel
    verts: np.ndarray
    cells: np.ndarray
    slots: np.ndarray
    vert_map: np.ndarray


def submodel(model: CellModel, cells: np.ndarray, extra_verts=()) -> SubModel:
    """The sub-model of ``cells`` (ids or an ``(ncell,)`` bool mask).

    ``extra_verts`` are whole-model vertex ids to include although no chosen
    cell uses them (e.g. an anchor's vertices).
    """
    cells = np.asarray(cells)
    if cells.dtype == bool:
        if cells.shape != (model.ncell,):
            raise ValueError(f"a cell mask must have shape ({model.ncell},), got {cells.shape}")
        cells = np.flatnonzero(cells)
    cells = np.unique(cells.astype(np.int64))
    if cells.size and (cells[0] < 0 or cells[-1] >= model.ncell):
        raise ValueError(f"cell ids must be in 0..{model.ncell - 1}")
    nv = model.cell_nvert[cells]
    slots = (np.repeat(model.cell_adr[cells], nv)
             + np.arange(nv.sum()) - np.repeat(np.cumsum(nv) - nv, nv))
    verts = np.union1d(model.slot_vert[slots], np.asarray(extra_verts, np.int64))
    vert_map = np.full(model.nvert, -1, np.int64)
    vert_map[verts] = np.arange(len(verts))
    cell_map = np.full(model.ncell, -1, np.int64)
    cell_map[cells] = np.arange(len(cells))
    tri = np.isin(model.tri_cell, cells)
    kin = model.vert_kinematic[verts]
    adr = np.zeros(len(cells), np.int64)
    if len(cells):
        adr[1:] = np.cumsum(nv)[:-1]
    sub = CellModel(
        vert_rest=_frozen(model.vert_rest[verts]),
        vert_mass=_frozen(model.vert_mass[verts]),
        vert_kinematic=_frozen(kin),
        kin_vert=_frozen(np.flatnonzero(kin)),
        free_vert=_frozen(np.flatnonzero(~kin)),
        cell_adr=_frozen(adr),
        cell_nvert=_frozen(nv),
        cell_k=_frozen(model.cell_k[cells]),
        cell_kvol=_frozen(model.cell_kvol[cells]),
        cell_group=_frozen(model.cell_group[cells]),
        cell_volume=_frozen(model.cell_volume[cells]),
        cell_size=_frozen(model.cell_size[cells]),
        slot_vert=_frozen(vert_map[model.slot_vert[slots]]),
        slot_cell=_frozen(cell_map[model.slot_cell[slots]]),
        slot_rest=_frozen(model.slot_rest[slots]),
        slot_mass=_frozen(model.slot_mass[slots]),
        tri_vert=_frozen(vert_map[model.tri_vert[tri]]),
        tri_cell=_frozen(cell_map[model.tri_cell[tri]]),
        gravity=model.gravity,
    )
    return SubModel(sub, _frozen(verts), _frozen(cells), _frozen(slots), _frozen(vert_map))


def cell_frequencies(model: CellModel) -> np.ndarray:
    """``(ncell,)`` per-cell frequency bound, rad/s.

    ``w_c^2 = max_i (2 k_c (1 - 1/n_c) + kappa_c |g_i|_1 sum_j |g_j|_1) / m_i``
    over the cell's free vertices ``i`` (``g`` its volume gradients at rest):
    cell c's own share of the Gershgorin row sums of
    :func:`~hybrid.elastic.diagnostics.max_frequency`. 0 for a cell with no
    free vertex.
    """
    row = 2.0 * model.slot_k * (1.0 - 1.0 / model.cell_nvert[model.slot_cell])
    if np.any(model.cell_kvol > 0):
        from .volume import VolumeTerm
        v, g, c = VolumeTerm(model).gradients(model.vert_rest)
        l1 = np.abs(g).sum(axis=1)
        per_cell = np.bincount(c, weights=l1, minlength=model.ncell)
        # (vertex, cell) pairs of the gradients are the model's slots, in cell order
        key = c * (model.nvert + 1) + v
        skey = model.slot_cell * (model.nvert + 1) + model.slot_vert
        order = np.argsort(key)
        pos = np.searchsorted(key[order], skey)
        hit = pos < len(key)
        hit[hit] = key[order][pos[hit]] == skey[hit]
        extra = np.zeros(model.nslot)
        idx = order[pos[hit]]
        extra[hit] = model.cell_kvol[c[idx]] * l1[idx] * per_cell[c[idx]]
        row = row + extra
    free = ~model.vert_kinematic[model.slot_vert]
    w2 = np.where(free, row / np.where(free, model.vert_mass[model.slot_vert], 1.0), 0.0)
    out = np.zeros(model.ncell)
    np.maximum.at(out, model.slot_cell, w2)
    return np.sqrt(out)


#: a cell is stiff when its own frequency bound times dt exceeds this
STIFF_THRESHOLD = 1.5


def stiff_cells(model: CellModel, dt: float, threshold: float = STIFF_THRESHOLD,
                layers: int = 1) -> np.ndarray:
    """``(ncell,)`` bool: cells with ``cell_frequencies * dt > threshold``, and
    ``layers`` rings of their neighbours (cells sharing a vertex).

    The ring is what keeps the multirate step stable: without it a soft cell
    sharing a vertex with a stiff one pushes that vertex with its whole step's
    force in one impulse, and an impulse method resonates with the stiff modes
    it kicks (the knee at rest, undamped, blew up after 4 s; with one ring it
    holds its energy like the uniformly substepped step; tests). The ring's
    cells are soft: they only move the interface to vertices the stiff modes
    barely reach.

    The symplectic step holds a mode while ``w dt < 2``. The per-cell bound is
    pessimistic at rest (about twice the exact mode on the phantom's cells),
    but a cell stiffens as it deforms: on the knee at dt = 2 ms a threshold of
    2 left an adductor cell at 1.97 in the soft part, and the run diverged at
    large flexion (0.47 s) although the exact check at rest passed; 1.5 keeps
    a 25 % margin and runs the whole scene. The exact highest modes of both
    parts are checked before a run (``hybrid.build.check_time_step``). On
    the paper-model knee at dt = 1 ms the threshold picks exactly the 58 cells of
    the four contracting hamstrings (bounds 4,800-12,100 rad/s; every other
    cell is below 1,200), the ring 96 more: 154 stiff cells.
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if int(layers) < 0:
        raise ValueError("layers must be >= 0")
    stiff = cell_frequencies(model) * dt > threshold
    for _ in range(int(layers)):
        if not stiff.any():
            break
        vert = np.zeros(model.nvert, bool)
        vert[model.slot_vert[stiff[model.slot_cell]]] = True
        touch = np.zeros(model.ncell, bool)
        np.logical_or.at(touch, model.slot_cell, vert[model.slot_vert])
        stiff = stiff | touch
    return stiff
