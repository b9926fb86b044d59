"""The static cell model and its builder (the elastic layer's ``mjModel``).

``CellModelBuilder`` collects vertices and cells, then :meth:`finalize`
validates everything and returns a frozen :class:`CellModel`. The model never
changes during a simulation; positions and velocities live in
:class:`hybrid.elastic.state.State`, time-varying inputs (rest shapes,
kinematic vertex targets, external forces) in
:class:`hybrid.elastic.state.Control`.

Storage is slot-based: a *slot* is one (cell, vertex) membership, the paper's
"node". Slots of one cell are contiguous, ``cell_adr[c] .. cell_adr[c] +
cell_nvert[c]``, so per-cell sums are a single ``np.add.reduceat``.

Masses are lumped per vertex: every slot carries a share of its cell's mass
(cell mass / number of its vertices), and a vertex's mass is the sum of the
masses of its slots (plus any extra point mass given for it). This is the
paper's rule for shared vertices (PAPER_NOTES section 5): averaging the forces
over the n members of a shared vertex, each of mass m, is the same as summing
them on one vertex of mass n m.
"""

from __future__ import annotations

import dataclasses
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from .geometry import boundary_triangles, cell_kind, signed_volumes

#: A rest volume below ``FLAT_TOLERANCE * rms_radius**3`` counts as flat.
FLAT_TOLERANCE = 1e-6


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class CellModel:
    """Static description of a polyhedral elastic body. SI units throughout.

    Attributes:
        vert_rest: ``(nvert, 3)`` rest positions, m.
        vert_mass: ``(nvert,)`` lumped masses, kg (may be 0 on kinematic vertices).
        vert_kinematic: ``(nvert,)`` bool, True where the vertex is driven from
            outside (e.g. rides on a bone) rather than integrated.
        kin_vert: ``(nkin,)`` indices of kinematic vertices, ascending.
        free_vert: ``(nfree,)`` indices of integrated vertices, ascending.
        cell_adr: ``(ncell,)`` first slot of each cell.
        cell_nvert: ``(ncell,)`` vertex count of each cell.
        cell_k: ``(ncell,)`` stiffness, N/m.
        cell_kvol: ``(ncell,)`` volume stiffness kappa: each cell also stores
            ``kappa / 2 (V - V_rest)^2``, N/m^5 (0: no volume term).
        cell_group: ``(ncell,)`` int tag (e.g. tissue id); opaque to this layer.
        cell_volume: ``(ncell,)`` rest volume, m^3 (positive).
        cell_size: ``(ncell,)`` rms distance of the rest vertices from the
            centroid, m.
        slot_vert: ``(nslot,)`` vertex of each slot.
        slot_cell: ``(nslot,)`` cell of each slot.
        slot_rest: ``(nslot, 3)`` rest position relative to the cell centroid, m.
        slot_mass: ``(nslot,)`` mass share of each slot, kg.
        tri_vert: ``(ntri, 3)`` outward boundary triangles of all cells.
        tri_cell: ``(ntri,)`` cell of each boundary triangle.
        gravity: ``(3,)`` gravitational acceleration, m/s^2.
    """

    vert_rest: np.ndarray
    vert_mass: np.ndarray
    vert_kinematic: np.ndarray
    kin_vert: np.ndarray
    free_vert: np.ndarray
    cell_adr: np.ndarray
    cell_nvert: np.ndarray
    cell_k: np.ndarray
    cell_kvol: np.ndarray
    cell_group: np.ndarray
    cell_volume: np.ndarray
    cell_size: np.ndarray
    slot_vert: np.ndarray
    slot_cell: np.ndarray
    slot_rest: np.ndarray
    slot_mass: np.ndarray
    tri_vert: np.ndarray
    tri_cell: np.ndarray
    gravity: np.ndarray

    # ---- counts -----------------------------------------------------------
    @property
    def nvert(self) -> int:
        return self.vert_rest.shape[0]

    @property
    def ncell(self) -> int:
        return self.cell_adr.shape[0]

    @property
    def nslot(self) -> int:
        return self.slot_vert.shape[0]

    @property
    def nkin(self) -> int:
        return self.kin_vert.shape[0]

    # ---- derived operators (computed once, cached) ---------------------------
    @cached_property
    def slot_k(self) -> np.ndarray:
        """``(nslot,)`` stiffness of each slot's cell, N/m."""
        return _frozen(self.cell_k[self.slot_cell])

    @cached_property
    def scatter(self) -> sp.csr_matrix:
        """``(nvert, nslot)`` sparse 0/1 matrix: per-slot values -> per-vertex sums."""
        ones = np.ones(self.nslot)
        return sp.csr_matrix(
            (ones, (self.slot_vert, np.arange(self.nslot))), shape=(self.nvert, self.nslot)
        )

    @cached_property
    def centering(self) -> sp.csr_matrix:
        """``(nslot, nvert)`` sparse operator D with ``D @ x = x_slot - centroid``."""
        rows, cols, vals = [np.arange(self.nslot)], [self.slot_vert], [np.ones(self.nslot)]
        for n in np.unique(self.cell_nvert):
            cells = np.flatnonzero(self.cell_nvert == n)
            slots = self.cell_adr[cells][:, None] + np.arange(n)[None, :]  # (nc, n)
            verts = self.slot_vert[slots]
            rows.append(np.repeat(slots, n, axis=1).ravel())
            cols.append(np.tile(verts, (1, n)).ravel())
            vals.append(np.full(slots.size * n, -1.0 / n))
        return sp.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(self.nslot, self.nvert),
        )

    @cached_property
    def vert_size(self) -> np.ndarray:
        """``(nvert,)`` smallest ``cell_size`` among the cells using each vertex, m."""
        size = np.full(self.nvert, np.inf)
        np.minimum.at(size, self.slot_vert, self.cell_size[self.slot_cell])
        size[~np.isfinite(size)] = 1.0
        return _frozen(size)

    @cached_property
    def vert_inv_size2(self) -> np.ndarray:
        """``(nvert,)`` ``1 / vert_size**2`` on free vertices, 0 on kinematic ones, 1/m^2."""
        return _frozen(np.where(self.vert_kinematic, 0.0, 1.0 / self.vert_size**2))

    @cached_property
    def vert_inv_mass(self) -> np.ndarray:
        """``(nvert,)`` ``1 / m`` on free vertices, 0 on kinematic ones (they are
        moved by their bones, not by forces), 1/kg."""
        free = ~self.vert_kinematic
        return _frozen(np.where(free, 1.0 / np.where(free, self.vert_mass, 1.0), 0.0))

    @cached_property
    def vert_cell0(self) -> np.ndarray:
        """``(nvert,)`` the first cell using each vertex, -1 if none."""
        first = np.full(self.nvert, -1, np.int64)
        first[self.slot_vert[::-1]] = self.slot_cell[::-1]
        return _frozen(first)

    def cell_vertices(self, c: int) -> np.ndarray:
        """Vertex indices of cell ``c``."""
        a = self.cell_adr[c]
        return self.slot_vert[a : a + self.cell_nvert[c]]

    def volumes(self, vert_pos: np.ndarray) -> np.ndarray:
        """Signed volume of every cell at positions ``vert_pos (nvert, 3)``, m^3."""
        return signed_volumes(vert_pos, self.tri_vert, self.tri_cell, self.ncell)

    def total_mass(self) -> float:
        return float(self.vert_mass.sum())


class CellModelBuilder:
    """Collects vertices and cells; :meth:`finalize` returns a :class:`CellModel`.

    Example::

        b = CellModelBuilder(gravity=(0, 0, -9.81))
        v = b.add_vertices(points, kinematic=[True, True, True, False])
        b.add_cell(v, stiffness=1e3, mass=0.01)
        model = b.finalize()
    """

    def __init__(self, gravity=(0.0, 0.0, 0.0)):
        self._gravity = np.asarray(gravity, dtype=float)
        if self._gravity.shape != (3,) or not np.all(np.isfinite(self._gravity)):
            raise ValueError(f"gravity must be 3 finite numbers (m/s^2), got {gravity!r}")
        self._pos: list[np.ndarray] = []
        self._vmass: list[np.ndarray] = []
        self._kin: list[np.ndarray] = []
        self._cells: list[np.ndarray] = []
        self._k: list[float] = []
        self._cmass: list[float] = []
        self._kvol: list[float] = []
        self._group: list[int] = []
        self._nvert = 0

    @property
    def nvert(self) -> int:
        return self._nvert

    @property
    def ncell(self) -> int:
        return len(self._cells)

    def add_vertices(self, pos, mass=0.0, kinematic=False) -> np.ndarray:
        """Add vertices; returns their indices ``(n,)``.

        Args:
            pos: ``(n, 3)`` rest positions, m.
            mass: extra point mass per vertex, kg, scalar or ``(n,)`` (cell
                masses are added to it at finalize).
            kinematic: bool, scalar or ``(n,)``.
        """
        pos = np.atleast_2d(np.asarray(pos, dtype=float))
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"vertex positions must have shape (n, 3), got {pos.shape}")
        n = pos.shape[0]
        self._pos.append(pos)
        self._vmass.append(np.broadcast_to(np.asarray(mass, float), (n,)).copy())
        self._kin.append(np.broadcast_to(np.asarray(kinematic, bool), (n,)).copy())
        ids = np.arange(self._nvert, self._nvert + n)
        self._nvert += n
        return ids

    def add_vertex(self, pos, mass=0.0, kinematic=False) -> int:
        return int(self.add_vertices(np.reshape(pos, (1, 3)), mass, kinematic)[0])

    def add_cell(self, verts, stiffness: float, mass: float, group: int = 0,
                 volume_stiffness: float = 0.0) -> int:
        """Add one cell; returns its index.

        Args:
            verts: vertex indices (4: tetrahedron; 2n: prism, see
                :mod:`hybrid.elastic.geometry` for the order).
            stiffness: k of eq. (3), N/m.
            mass: the cell's mass, kg, shared equally by its vertices.
            group: an int tag kept in ``cell_group``.
            volume_stiffness: kappa of the cell's volume term, N/m^5.
        """
        self._cells.append(np.asarray(verts, dtype=np.int64).ravel())
        self._k.append(float(stiffness))
        self._cmass.append(float(mass))
        self._kvol.append(float(volume_stiffness))
        self._group.append(int(group))
        return len(self._cells) - 1

    def add_cells(self, verts, stiffness, mass, group=0, volume_stiffness=0.0) -> np.ndarray:
        """Add cells of one size: ``verts (n, nv)``; other arguments scalar or ``(n,)``."""
        verts = np.asarray(verts, dtype=np.int64)
        n = verts.shape[0]
        k = np.broadcast_to(np.asarray(stiffness, float), (n,))
        m = np.broadcast_to(np.asarray(mass, float), (n,))
        g = np.broadcast_to(np.asarray(group, int), (n,))
        first = len(self._cells)
        self._cells.extend(list(verts))
        self._k.extend(k.tolist())
        self._cmass.extend(m.tolist())
        self._group.extend(g.tolist())
        self._kvol.extend(np.broadcast_to(np.asarray(volume_stiffness, float), (n,)).tolist())
        return np.arange(first, first + n)

    # ------------------------------------------------------------------------
    def finalize(self) -> CellModel:
        """Validate and freeze. Raises ``ValueError`` naming the bad cell or vertex."""
        if self._nvert == 0:
            raise ValueError("the model has no vertices; add some with add_vertices()")
        pos = np.concatenate(self._pos)
        vmass = np.concatenate(self._vmass)
        kin = np.concatenate(self._kin)
        if not np.all(np.isfinite(pos)):
            bad = np.flatnonzero(~np.isfinite(pos).all(axis=1))[:5]
            raise ValueError(f"vertices {bad.tolist()} have non-finite positions")
        if np.any(vmass < 0) or not np.all(np.isfinite(vmass)):
            bad = np.flatnonzero(~(vmass >= 0))[:5]
            raise ValueError(f"vertices {bad.tolist()} have a negative or non-finite mass")
        ncell = len(self._cells)
        cell_k = np.asarray(self._k, float)
        cell_m = np.asarray(self._cmass, float)
        for c in range(ncell):
            self._check_cell_topology(c)
        bad = np.flatnonzero(~(cell_k > 0) | ~np.isfinite(cell_k))
        if bad.size:
            c = int(bad[0])
            raise ValueError(
                f"cell {c}: stiffness must be positive and finite (N/m), got {cell_k[c]!r}"
            )
        cell_kvol = np.asarray(self._kvol, float)
        bad = np.flatnonzero(~(cell_kvol >= 0) | ~np.isfinite(cell_kvol))
        if bad.size:
            c = int(bad[0])
            raise ValueError(f"cell {c}: volume stiffness must be >= 0 and finite (N/m^5), got "
                             f"{cell_kvol[c]!r}")
        bad = np.flatnonzero(~(cell_m >= 0) | ~np.isfinite(cell_m))
        if bad.size:
            c = int(bad[0])
            raise ValueError(f"cell {c}: mass must be >= 0 and finite (kg), got {cell_m[c]!r}")

        cell_nvert = np.array([len(v) for v in self._cells], dtype=np.int64)
        cell_adr = np.zeros(ncell, dtype=np.int64)
        if ncell:
            cell_adr[1:] = np.cumsum(cell_nvert)[:-1]
        slot_vert = np.concatenate(self._cells) if ncell else np.zeros(0, np.int64)
        slot_cell = np.repeat(np.arange(ncell), cell_nvert)
        xs = pos[slot_vert]
        centroid = np.add.reduceat(xs, cell_adr, axis=0) / cell_nvert[:, None] if ncell else xs
        slot_rest = xs - centroid[slot_cell] if ncell else xs
        cell_size = (
            np.sqrt(np.add.reduceat((slot_rest**2).sum(1), cell_adr) / cell_nvert)
            if ncell
            else np.zeros(0)
        )
        tri_vert, tri_cell = boundary_triangles(self._cells)
        volume = signed_volumes(pos, tri_vert, tri_cell, ncell)
        for c in range(ncell):
            self._check_cell_shape(c, volume[c], cell_size[c])

        slot_mass = (cell_m / cell_nvert)[slot_cell] if ncell else np.zeros(0)
        vert_mass = vmass + np.bincount(slot_vert, weights=slot_mass, minlength=self._nvert)
        free = np.flatnonzero(~kin)
        bad = free[~(vert_mass[free] > 0)]
        if bad.size:
            raise ValueError(
                f"free vertices {bad[:5].tolist()} have zero mass: give their cells a mass, "
                f"add a point mass, or mark them kinematic"
            )
        return CellModel(
            vert_rest=_frozen(pos),
            vert_mass=_frozen(vert_mass),
            vert_kinematic=_frozen(kin),
            kin_vert=_frozen(np.flatnonzero(kin)),
            free_vert=_frozen(free),
            cell_adr=_frozen(cell_adr),
            cell_nvert=_frozen(cell_nvert),
            cell_k=_frozen(cell_k),
            cell_kvol=_frozen(cell_kvol),
            cell_group=_frozen(np.asarray(self._group, np.int64)),
            cell_volume=_frozen(volume),
            cell_size=_frozen(cell_size),
            slot_vert=_frozen(slot_vert),
            slot_cell=_frozen(slot_cell),
            slot_rest=_frozen(slot_rest),
            slot_mass=_frozen(slot_mass),
            tri_vert=_frozen(tri_vert),
            tri_cell=_frozen(tri_cell),
            gravity=_frozen(self._gravity.copy()),
        )

    def _check_cell_topology(self, c: int) -> None:
        verts = self._cells[c]
        try:
            cell_kind(len(verts))
        except ValueError as e:
            raise ValueError(f"cell {c}: {e}") from None
        if np.any((verts < 0) | (verts >= self._nvert)):
            raise ValueError(
                f"cell {c}: vertex indices {verts.tolist()} out of range 0..{self._nvert - 1}"
            )
        if len(np.unique(verts)) != len(verts):
            raise ValueError(f"cell {c}: repeated vertices in {verts.tolist()}")

    def _check_cell_shape(self, c: int, volume: float, size: float) -> None:
        kind = cell_kind(len(self._cells[c]))
        verts = self._cells[c].tolist()
        if not size > 0:
            raise ValueError(f"cell {c} ({kind}, vertices {verts}): all vertices coincide")
        if volume < -FLAT_TOLERANCE * size**3:
            raise ValueError(
                f"cell {c} ({kind}, vertices {verts}): inverted (signed rest volume "
                f"{volume:.3g} m^3). List a prism's bottom polygon counter-clockwise seen "
                f"from its top face, or swap two vertices of a tetrahedron."
            )
        if abs(volume) <= FLAT_TOLERANCE * size**3:
            raise ValueError(
                f"cell {c} ({kind}, vertices {verts}): flat or zero volume ({volume:.3g} m^3 "
                f"for an rms radius of {size:.3g} m); its vertices must span 3-D space"
            )
