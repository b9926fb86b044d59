"""Volume preservation: a per-cell constraint, or a per-cell volume term.

Two ways to keep a cell's volume ``V`` (the divergence-theorem volume over
its boundary triangles) at its rest volume ``V0``:

* :class:`VolumeConstraint` (the default of the physical scenes): after every
  step, the positions are projected onto ``V_c(x) = V0_c`` for each
  constrained cell (position-based dynamics: Mueller et al. 2007, Macklin et
  al. 2016 with zero compliance), mass-weighted so that momentum is kept,
  with the velocity correction ``v += dx / h``. Kinematic (bone-riding)
  vertices do not move; the constraint's reaction on them is a force the
  bone receives. Costs no step size: it is a projection, not a stiffness.
* :class:`VolumeTerm` (the older option): a soft penalty, below.

The penalty, :class:`VolumeTerm`:

Shape matching alone (eq. 3) does not keep volume: a contracting muscle held
at both ends gets the wider rest shape of eq. (4) without getting shorter, and
swells. Muscle is nearly incompressible, so cells may also store
``kappa / 2 (V - V_rest)^2``; its force on vertex i is
``-kappa (V - V_rest) dV/dx_i``, with ``V`` the divergence-theorem volume over
the cell's boundary triangles, so ``dV/da = (b x c) / 6`` for a triangle
``(a, b, c)`` and cyclically. Eq. (4) keeps rest volumes, so ``V_rest`` is the
model's ``cell_volume``. Vectorized over the triangles of the cells that have
the term.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from . import kernels
from .geometry import cross_rows, sum_rows
from .kernels.bundles import VolumeCells, cell_arrays
from .model import CellModel


def _cross_t(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Cross products of component-major ``(3, n)`` vectors."""
    return np.stack([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2],
                     u[0] * v[1] - u[1] * v[0]])


class VolumeTerm:
    """The volume forces of one model's cells with ``cell_kvol > 0``."""

    def __init__(self, model: CellModel):
        cells = np.flatnonzero(model.cell_kvol > 0)
        self.cells = cells
        mask = np.isin(model.tri_cell, cells)
        self.tri = model.tri_vert[mask]
        self._t0, self._t1, self._t2 = (np.ascontiguousarray(self.tri[:, i]) for i in range(3))
        self.owner = np.searchsorted(cells, model.tri_cell[mask])
        self.kappa = model.cell_kvol[cells]
        self.v0 = model.cell_volume[cells]
        nt = len(self.tri)
        self.scatter = sp.csr_matrix(
            (np.ones(3 * nt), (self.tri.T.ravel(), np.arange(3 * nt))), shape=(model.nvert, 3 * nt))

    @property
    def active(self) -> bool:
        return len(self.cells) > 0

    def volumes(self, vert_pos: np.ndarray) -> np.ndarray:
        a, b, c = (vert_pos[self.tri[:, i]] for i in range(3))
        six = np.einsum("ij,ij->i", a, np.cross(b, c))
        return np.bincount(self.owner, weights=six, minlength=len(self.cells)) / 6.0

    def forces(self, vert_pos: np.ndarray) -> tuple[np.ndarray, float]:
        """``((nvert, 3) forces N, energy J)`` at ``vert_pos``.

        A blown-up state gives inf/NaN quietly here; the divergence check of
        the step that produced it names it.
        """
        with np.errstate(over="ignore", invalid="ignore"):
            return self._forces(vert_pos)

    def _forces(self, vert_pos):
        # component-major (3, ntri) arrays: every product is one long vector op
        xt = np.ascontiguousarray(vert_pos.T)
        # np.take: several times faster than fancy indexing here
        a, b, c = (np.take(xt, t, axis=1) for t in (self._t0, self._t1, self._t2))
        bc = _cross_t(b, c)
        vol = np.bincount(self.owner, weights=np.einsum("it,it->t", a, bc),
                          minlength=len(self.cells)) / 6.0
        dv = vol - self.v0
        coef = (-self.kappa * dv / 6.0)[self.owner]
        stacked = np.concatenate([bc, _cross_t(c, a), _cross_t(a, b)], axis=1)
        stacked *= np.tile(coef, 3)
        force = np.empty((vert_pos.shape[0], 3))
        for i in range(3):  # the three components, one sparse product each
            force[:, i] = self.scatter @ stacked[i]
        return force, 0.5 * float(self.kappa @ dv**2)

    def gradients(self, vert_pos: np.ndarray):
        """Per cell ``dV/dx`` as ``(vertex ids (m,), gradients (m, 3), model cell (m,))``."""
        a, b, c = (vert_pos[self.tri[:, i]] for i in range(3))
        g = np.concatenate([np.cross(b, c), np.cross(c, a), np.cross(a, b)]) / 6.0
        verts = self.tri.T.ravel()
        owner = np.tile(self.owner, 3)
        key = owner * (vert_pos.shape[0] + 1) + verts
        uniq, inv = np.unique(key, return_inverse=True)
        grad = np.zeros((len(uniq), 3))
        np.add.at(grad, inv, g)
        return uniq % (vert_pos.shape[0] + 1), grad, self.cells[uniq // (vert_pos.shape[0] + 1)]


#: cells farther than this from their volume (relative) are projected
#: without the over-relaxation: it speeds up the small residuals that the
#: sweeps leave step after step, and overshoots on the large corrections of
#: an impact or a large step (the knee's end stop at 4 ms, implicit, diverged
#: with it on every cell; bounded here it runs, and at 1 to 1.5 ms the worst
#: cells are those of the unbounded relaxation; a bound of 10 % also ran but
#: left a muscle cell 6.9 % off at 1.25 ms against 3.1 %)
RELAX_BELOW = 0.3


def colour_cells(model: CellModel, cells: np.ndarray) -> np.ndarray:
    """``(len(cells),)`` colour of each cell such that no two cells of a colour
    share a free vertex (greedy, in cell order: deterministic). Cells of one
    colour can be projected at the same time and give what a sequential sweep
    gives."""
    colour = np.zeros(len(cells), np.int64)
    used = [set() for _ in range(model.nvert)]  # colours taken at each free vertex
    free = ~model.vert_kinematic
    for j, c in enumerate(cells):  # once, when the constraint is built
        verts = model.slot_vert[model.cell_adr[c]:model.cell_adr[c] + model.cell_nvert[c]]
        verts = verts[free[verts]]
        taken = set().union(*(used[v] for v in verts)) if len(verts) else set()
        k = 0
        while k in taken:
            k += 1
        colour[j] = k
        for v in verts:
            used[v].add(k)
    return colour


class VolumeConstraint:
    """Hard volume constraints on some cells, projected after each step.

    One sweep visits the cells colour by colour (:func:`colour_cells`; the
    cells of a colour share no free vertex), and for each cell moves its free
    vertices by ``w_i g_i dl``, ``dl = -(V - V0) / sum_i w_i |g_i|^2``, ``g_i =
    dV/dx_i``, ``w_i = 1 / m_i`` (Gauss-Seidel; ``iterations`` sweeps per
    step). A cell's moves sum to zero momentum and zero angular momentum with
    the reaction on its kinematic vertices (``sum_i g_i = 0`` and ``sum_i x_i
    x g_i = 0``: volume is invariant under translation and rotation).

    Args:
        model: the cell model.
        cells: the constrained cells (ids).
        tol: a cell within this relative error of its rest volume is left as it
            is (its volume computed, its gradient not). 0 by default: 1e-4
            saves ~10 % of the knee's step with the same worst errors, but the
            skip is a yes/no decision, so two runs that differ by round-off
            (the coupled and the pure solver) then differ by up to ~tol.
        iterations: sweeps per projection (>= 1), one number or one per cell
            (in ``cells`` order): sweep ``k`` visits the cells whose count
            exceeds ``k`` (so the first sweeps take them all, the last only
            those that need more). On the knee scene (1.5 s, every step,
            every cell swept alike) 2 keep every muscle within 0.42 %, every
            muscle cell within 17 % and every fat cell within 5.3 %; 4: 0.11 /
            3.8 / 1.0 %; 5: 0.04 / 2.1 / 0.5 %; the scenes' default, 5 for
            muscle and 3 for fat cells: 0.04 / 1.9 / 2.0 % at ~10 % less a
            step (tests/test_fibres.py).
        backend: ``"auto"``, ``"numpy"`` (colours as vector operations) or
            ``"numba"`` (one compiled sweep in the same order).
        contact: a :class:`~hybrid.elastic.contact.ProjectionStage` (a
            :class:`~hybrid.elastic.contact.TissueContact` or
            :class:`~hybrid.elastic.contact.FieldContact`), or a list of them, whose sweeps alternate
            with the cells' (or a sequence of them, swept in order, or None):
            after each sweep of a stage that visits the contact's ``cells``
            (where it names them, as the simulators' do: the fat cells whose
            vertices it keeps), or else of one whose cells hold a vertex of it.
        relaxation: successive over-relaxation, in (0, 2): each cell's ``dl``
            times it (1, the default: Gauss-Seidel), on cells within
            :data:`RELAX_BELOW` of their volume. On soft tissue stepped in
            time it keeps the cells nearer their volumes with the same sweeps
            (the knee: 1.25 with 5 and 3 sweeps as plain 7 and 4); a single
            projection from far off converges faster without it.
    """

    def __init__(self, model: CellModel, cells, iterations=2, backend: str = "auto",
                 tol: float = 0.0, contact=None, relaxation: float = 1.0):
        #: the contacts swept with the cells (a tuple, maybe empty)
        self.contacts = (() if contact is None else tuple(contact)
                         if isinstance(contact, (list, tuple)) else (contact,))
        cells = np.asarray(cells, np.int64)
        counts = np.asarray(iterations)
        scalar = counts.ndim == 0
        if scalar:
            counts = np.full(cells.shape, counts)
        if (counts.shape != cells.shape or counts.dtype.kind not in "iu"
                or (counts.size and counts.min() < 1) or (scalar and int(iterations) < 1)):
            raise ValueError(f"volume iterations must be integers >= 1, one or one per cell; "
                             f"got {iterations!r}")
        if cells.size and (cells.min() < 0 or cells.max() >= model.ncell):
            raise ValueError(f"constrained cell ids must be in [0, {model.ncell})")
        self.model = model
        #: sweeps per projection (the most any cell takes; with no cells, the
        #: contact's alone)
        self.iterations = int(counts.max()) if counts.size else (int(iterations) if scalar else 1)
        if not 0 <= tol < 1:
            raise ValueError(f"volume tolerance must be in [0, 1), got {tol!r}")
        #: a cell within this relative error of its volume is not updated
        self.tol = float(tol)
        if not 0 < relaxation < 2:
            raise ValueError(f"volume relaxation must be in (0, 2), got {relaxation!r}")
        #: the over-relaxation of each cell's correction (1: Gauss-Seidel)
        self.omega = float(relaxation)
        self.backend = kernels.resolve_backend(backend)
        colour = colour_cells(model, cells)
        order = np.lexsort((cells, colour))
        self.cells = cells[order]
        self.colour = colour[order]
        #: sweeps each cell takes (in :attr:`cells` order)
        self.counts = counts[order]
        self.v0 = np.ascontiguousarray(model.cell_volume[self.cells])
        self.inv_mass = model.vert_inv_mass
        # the cells' boundary triangles (the numpy sweep's), and paired (the compiled one's)
        self._tri_local, self._tri_adr = kernels.local_triangles(model)
        self._cell_arrays = tuple(cell_arrays(model, kernels.local_quads(model)))
        # stages: runs of sweeps over the same cells (those with count > k), each
        # with its cells and rest volumes (numba) and its colours' gathers (numpy)
        self._stages = []
        for k in range(self.iterations if cells.size else 0):
            rows = np.flatnonzero(self.counts > k)
            if self._stages and np.array_equal(self._stages[-1]["rows"], rows):
                self._stages[-1]["sweeps"] += 1
                continue
            col = self.colour[rows]
            self._stages.append(dict(
                rows=rows, sweeps=1, cells=np.ascontiguousarray(self.cells[rows]),
                v0=np.ascontiguousarray(self.v0[rows]),
                sweep=tuple(VolumeCells(np.ascontiguousarray(self.cells[rows]),
                                  np.ascontiguousarray(self.v0[rows]), self.tol, self.omega,
                                  RELAX_BELOW)),
                colours=[self._colour_arrays(self.cells[rows[col == c]], rows[col == c])
                         for c in np.unique(col)]))

    @property
    def ncolour(self) -> int:
        return int(self.colour.max()) + 1 if self.cells.size else 0

    def _colour_arrays(self, cells, rows):
        """The static gathers of one colour's cells for the numpy sweep."""
        m = self.model
        nv = m.cell_nvert[cells]
        slots = np.concatenate([np.arange(m.cell_adr[c], m.cell_adr[c] + n)
                                for c, n in zip(cells, nv)])
        owner = np.repeat(np.arange(len(cells)), nv)
        tri = np.concatenate([m.cell_adr[c] + self._tri_local[self._tri_adr[c]:self._tri_adr[c + 1]]
                              for c in cells])
        tri_owner = np.concatenate([np.full(self._tri_adr[c + 1] - self._tri_adr[c], j)
                                    for j, c in enumerate(cells)])
        # corner -> slot, as a slot-position index into ``slots``
        pos_of = np.full(m.slot_vert.shape[0], -1)
        pos_of[slots] = np.arange(len(slots))
        corner = pos_of[tri]
        gather = sp.csr_matrix((np.ones(corner.size), (corner.T.ravel(), np.arange(corner.size))),
                               shape=(len(slots), corner.size))
        verts = m.slot_vert[slots]
        w = self.inv_mass[verts]
        return dict(verts=verts, owner=owner, n=nv.astype(float), corner=corner,
                    tri_owner=tri_owner, gather=gather, w=w[:, None], v0=self.v0[rows],
                    moved=np.flatnonzero(w > 0))

    def project(self, vert_pos: np.ndarray) -> np.ndarray:
        """Project ``vert_pos (nvert, 3)`` in place; returns ``(nvert, 3)`` the sum of
        ``g_i dl`` per vertex, kg m (``m dx`` on free vertices; on kinematic ones
        the reaction: divided by ``h^2`` it is the force the bone receives).
        With :attr:`contacts`, each sweep over cells that hold a contact's
        vertices is followed by one over that contact's pairs."""
        impulse = np.zeros_like(vert_pos)
        contacts = self.contacts
        if not len(self.cells) and not contacts:
            return impulse
        for contact in contacts:
            contact.begin(vert_pos)
        if not len(self.cells):  # the contacts' sweeps alone
            for _ in range(self.iterations):
                for contact in contacts:
                    contact.sweep(vert_pos, self.inv_mass, impulse)
            return impulse
        for st in self._stages:
            # a contact is swept with the cells its vertices belong to
            touch = [c for c in contacts if self._touches(st, c)]
            if self.backend == "numba" and not touch:  # the stage's sweeps in one call
                self._sweep_numba(vert_pos, impulse, st, st["sweeps"])
                continue
            if self.backend == "numba" and self._stage_call(vert_pos, impulse, st, touch):
                continue  # the sweeps and the contacts' in one call
            for _ in range(st["sweeps"]):
                if self.backend == "numba":
                    self._sweep_numba(vert_pos, impulse, st, 1)
                else:
                    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                        for arrays in st["colours"]:
                            self._sweep_colour(vert_pos, impulse, self.tol, self.omega,
                                               **arrays)
                for contact in touch:
                    contact.sweep(vert_pos, self.inv_mass, impulse)
        return impulse

    def _touches(self, stage: dict, contact) -> bool:
        """Whether ``contact`` is swept after the stage's sweeps (cached): where
        it names its ``cells`` (the cells it was made for), when the stage
        sweeps some of them; otherwise when some of the stage's cells hold a
        vertex of it."""
        touches = stage.setdefault("touches", {})
        if id(contact) not in touches:
            m = self.model
            own = contact.cells
            if own is not None:
                touches[id(contact)] = bool(np.isin(stage["cells"], own).any())
            else:
                slots = np.isin(m.slot_cell, stage["cells"])
                touches[id(contact)] = bool(np.isin(m.slot_vert[slots], contact.verts).any())
        return touches[id(contact)]

    def _stage_call(self, vert_pos, impulse, stage: dict, touch) -> bool:
        """The stage's sweeps, each followed by the contacts' ``touch`` (at most
        one of each kind, all numba), in one call of
        :func:`hybrid.elastic.kernels.project_stage` (the same numbers as the
        calls one by one, without their ~10 us each); False where it cannot."""
        slots = stage.get("slots")
        if slots is None:  # which slot each contact takes, once
            slots = stage["slots"] = [c.stage_slot for c in touch]
            if (any(c.backend != "numba" for c in touch)
                    or sorted(slots) not in (["triangles"], ["fields"], ["fields", "triangles"])):
                stage["slots"] = slots = ()
        if not slots:
            return False
        args = {slot: c.kernel_args() for slot, c in zip(slots, touch)}
        kernels.project_stage(vert_pos, self.inv_mass, self._cell_arrays, stage["sweep"],
                              stage["sweeps"], impulse,
                              args.get("triangles") or kernels.idle_triangle_args(),
                              args.get("fields") or kernels.idle_field_args(),
                              slots[0] == "triangles")
        for c in touch:
            c.took_sweeps()
        return True

    def _sweep_numba(self, vert_pos, impulse, stage: dict, sweeps: int) -> None:
        kernels.project_volumes(vert_pos, self.inv_mass, self._cell_arrays, stage["sweep"],
                                sweeps, impulse)

    @staticmethod
    def _sweep_colour(pos, impulse, tol, omega, verts, owner, n, corner, tri_owner, gather, w, v0,
                      moved):
        x = pos[verts]
        ncell = len(v0)
        centre = sum_rows(owner, x, ncell) / n[:, None]
        loc = x - centre[owner]
        a, b, c = (loc[corner[:, i]] for i in range(3))
        bc = cross_rows(b, c)
        six = np.bincount(tri_owner, np.einsum("ij,ij->i", a, bc), ncell)
        grad = gather @ np.concatenate([bc, cross_rows(c, a), cross_rows(a, b)])
        denom = np.bincount(owner, w[:, 0] * np.einsum("ij,ij->i", grad, grad), ncell)
        err = six / 6.0 - v0
        off = np.abs(err) > tol * v0
        w_c = np.where(np.abs(err) < RELAX_BELOW * v0, omega, 1.0)
        dl6 = np.where((denom > 0) & off,
                       -6.0 * w_c * err / np.where(denom > 0, denom, 1.0), 0.0)
        gd = grad * dl6[owner][:, None]
        pos[verts[moved]] += (w * gd)[moved]  # free vertices: one cell each in a colour
        for d in range(3):
            impulse[:, d] += np.bincount(verts, gd[:, d], len(pos))

    def volumes(self, vert_pos: np.ndarray) -> np.ndarray:
        """``(len(cells),)`` the constrained cells' volumes at ``vert_pos``, m^3 (in
        :attr:`cells` order)."""
        return self.model.volumes(vert_pos)[self.cells]
