"""Restoring forces of eq. (3), vectorized over all cells.

For every cell: ``A = sum_i r_i R0_i^T`` (``r_i`` the vertex offsets from the
centroid, ``R0_i`` the rest offsets), the rotation ``Q`` of eq. (3) (refined
from a warm start, :mod:`hybrid.elastic.rotation`), and vertex forces
``k (Q R0_i - r_i)``. Each cell's forces sum to zero (``sum_i R0_i = 0`` and
``sum_i r_i = 0``) and, once ``Q`` solves eq. (3), have zero moment about the
centroid.

Everything is a fixed sparse product, so a force evaluation is a handful of
long vector operations and no Python loop over cells or vertices:

* ``A = C x``: ``C`` is ``(3 ncell, nvert)`` with ``C[(j, c), v] = R0_s[j]``
  for the slot ``s`` of vertex ``v`` in cell ``c`` (valid because the rest
  offsets of a cell sum to zero, so ``sum_i x_i R0_i^T = sum_i r_i R0_i^T``).
* ``sum_slots k Q R0 = C^T (k Q)``: the same matrix, transposed.
* ``sum_slots k r = L x`` with ``L = diag(k_v) - P^T diag(k_c / n_c) P``, ``P`` the
  ``(ncell, nvert)`` cell-vertex incidence: the linear stiffness.

``[C; P]`` is stored as one matrix and ``[C^T, P^T]`` as another, so a force
evaluation is two sparse products plus the rotation refinement.

Rest shapes change in time (contracting muscles), so the values of ``C`` are
refreshed from ``slot_rest`` on every evaluation; its pattern never changes.

That is the ``numpy`` backend, the reference. The ``numba`` backend
(:mod:`hybrid.elastic.kernels`) computes the same in one compiled loop over
cells; ``backend="auto"`` (the default) takes it where numba is installed.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp

from . import kernels
from .kernels.bundles import cell_arrays
from .model import CellModel
from .rotation import refine_rotations_t


@dataclasses.dataclass(eq=False)
class CellForces:
    """Result of one force evaluation.

    Attributes:
        vert_force: ``(nvert, 3)`` elastic force on every vertex, N.
        cell_rot: ``(3, 3, ncell)`` rotations used (component-major).
        cell_cov: ``(3, 3, ncell)`` ``A = sum_i r_i R0_i^T``, m^2 (component-major).
    """

    vert_force: np.ndarray
    cell_rot: np.ndarray
    cell_cov: np.ndarray


class ForceEvaluator:
    """Sparse operators of one model and the evaluation of eq. (3).

    Owned by one integrator (it keeps a work copy of the rest-shape operator).

    Args:
        model: the cell model.
        backend: ``"auto"``, ``"numpy"`` or ``"numba"`` (see the module docstring).
        rest_index: ``(nslot,)`` where ``model`` is part of a larger one
            (:mod:`hybrid.elastic.partition`): the larger model's slot of each
            of its slots. ``evaluate`` then takes the larger model's rest
            shapes (and picks its own without a copy on the numba backend).
    """

    def __init__(self, model: CellModel, backend: str = "auto", rest_index=None):
        self.model = model
        self.rest_index = (np.arange(model.nslot) if rest_index is None
                           else np.ascontiguousarray(rest_index, np.int64))
        self._own_rest = rest_index is None
        self._picked = (None, None)
        self.backend = kernels.resolve_backend(backend)
        if self.backend == "numba":
            self._init_numba(model)
            return
        n, ns, nv = model.ncell, model.nslot, model.nvert
        # one stacked operator [C; P]: rows (j, c) for A = C x, then rows c for P x
        rows = np.concatenate([(np.arange(3)[:, None] * n + model.slot_cell[None, :]).ravel(),
                               3 * n + model.slot_cell])
        cols = np.concatenate([np.tile(model.slot_vert, 3), model.slot_vert])
        tag = np.arange(1, 4 * ns + 1, dtype=float)  # source index + 1
        self._fwd, self._perm = self._tagged(tag, rows, cols, (4 * n, nv))
        self._bwd, self._perm_t = self._tagged(tag, cols, rows, (nv, 4 * n))
        self._values = np.empty(4 * ns)
        self._values[3 * ns:] = 1.0
        self._kv = np.bincount(model.slot_vert, weights=model.slot_k, minlength=nv)[:, None]
        self._kc_n = (model.cell_k / model.cell_nvert)[:, None]
        self._k = model.cell_k
        self._rhs = np.empty((4 * n, 3))
        self._rest_key = None
        from .volume import VolumeTerm
        vt = VolumeTerm(model)
        self.volume = vt if vt.active else None

    def _init_numba(self, model: CellModel) -> None:
        #: every cell's boundary triangles paired, for the compiled volume term
        #: (:func:`~hybrid.elastic.kernels.local_quads`)
        self.local_quads = kernels.local_quads(model)
        #: the model's arrays as the kernels take them
        self.cell_arrays = tuple(cell_arrays(model, self.local_quads))
        self._cells = np.arange(model.ncell)
        self.volume = None

    def _evaluate_numba(self, vert_pos, slot_rest, cell_rot, rotation_iterations, goal_only):
        m = self.model
        if not self._own_rest:
            slot_rest = slot_rest[self.rest_index]
        force = np.zeros((m.nvert, 3))
        rot = np.empty((3, 3, m.ncell))
        cov = np.empty((3, 3, m.ncell))
        # a blown-up state overflows quietly; the step's divergence check names it
        kernels.cell_forces(np.ascontiguousarray(vert_pos, dtype=float), self._cells,
                            self.cell_arrays, np.ascontiguousarray(slot_rest, dtype=float),
                            np.ascontiguousarray(cell_rot, dtype=float), int(rotation_iterations),
                            bool(goal_only), force, rot, cov)
        return CellForces(force, rot, cov)

    @staticmethod
    def _tagged(tag, rows, cols, shape):
        """CSR matrix whose entry order is known: ``perm[e]`` = source index of entry e."""
        m = sp.csr_matrix((tag, (rows, cols)), shape=shape)
        m.sort_indices()
        return m, (m.data - 1).astype(np.int64)

    def set_rest(self, slot_rest: np.ndarray, version=None) -> None:
        """Load rest shapes ``(nslot, 3)`` into the operators.

        Skipped when ``version`` is given and equals the last one loaded for
        the same array (see :attr:`Control.rest_version`).
        """
        key = (id(slot_rest), version)
        if version is not None and key == self._rest_key:
            return
        ns = self.model.nslot
        self._values[: 3 * ns] = slot_rest.T.ravel()
        self._fwd.data[:] = self._values[self._perm]
        self._bwd.data[:] = self._values[self._perm_t]
        self._rest_key = key

    def evaluate(self, vert_pos: np.ndarray, slot_rest: np.ndarray, cell_rot: np.ndarray,
                 rotation_iterations: int, rest_version=None, goal_only: bool = False
                 ) -> CellForces:
        """Forces at ``vert_pos (nvert, 3)`` for rest shapes ``slot_rest (nslot, 3)``
        (centred per cell), warm-starting from ``cell_rot (3, 3, ncell)``.

        With ``goal_only`` the returned ``vert_force`` is ``sum_slots k Q R0``
        (what the implicit integrator's local step needs) plus the volume
        term's force, which the implicit integrator treats explicitly within
        each iteration.
        """
        if self.backend == "numba":
            return self._evaluate_numba(vert_pos, slot_rest, cell_rot, rotation_iterations,
                                        goal_only)
        if not self._own_rest:  # pick this part's rest shapes, again only when they changed
            key = (id(slot_rest), rest_version)
            if rest_version is None or key != self._picked[0]:
                self._picked = (key, slot_rest[self.rest_index])
            slot_rest = self._picked[1]
        n = self.model.ncell
        self.set_rest(slot_rest, rest_version)
        prod = self._fwd @ vert_pos  # (4n, 3): A rows (j, c) x i, then P x rows
        # A[(j, c), i] -> cov_t[i, j, c]
        cov_t = np.ascontiguousarray(np.transpose(prod[: 3 * n].reshape(3, n, 3), (2, 0, 1)))
        rot_t = refine_rotations_t(cell_rot, cov_t, rotation_iterations)
        rhs = self._rhs
        rhs[: 3 * n] = np.transpose(self._k * rot_t, (1, 2, 0)).reshape(3 * n, 3)
        if goal_only:
            rhs[3 * n:] = 0.0
            out = self._bwd @ rhs
            if self.volume is not None:
                out += self.volume.forces(vert_pos)[0]
            return CellForces(out, rot_t, cov_t)
        np.multiply(prod[3 * n:], self._kc_n, out=rhs[3 * n:])
        # C^T (k Q) + P^T (k/n) P x - diag(k_v) x  =  sum_slots k (Q R0 - r)
        force = self._bwd @ rhs
        force -= self._kv * vert_pos
        if self.volume is not None:
            force += self.volume.forces(vert_pos)[0]
        return CellForces(force, rot_t, cov_t)

def restoring_forces(model: CellModel, vert_pos: np.ndarray, slot_rest: np.ndarray,
                     cell_rot: np.ndarray, rotation_iterations: int = 2,
                     backend: str = "auto") -> CellForces:
    """One-off evaluation of eq. (3) (builds the operators; use
    :class:`ForceEvaluator` in a loop). ``cell_rot`` is ``(3, 3, ncell)``."""
    return ForceEvaluator(model, backend).evaluate(vert_pos, slot_rest, cell_rot,
                                                   rotation_iterations)


def elastic_energy(model: CellModel, vert_pos: np.ndarray, slot_rest: np.ndarray,
                   cell_rot: np.ndarray) -> float:
    """``sum_cells k/2 sum_i |Q R0_i - r_i|^2`` plus the volume terms, J, for
    rotations ``(3, 3, ncell)``."""
    d = slot_deviation(model, vert_pos, slot_rest, cell_rot)
    e = 0.5 * float(np.einsum("s,sj,sj->", model.slot_k, d, d))
    if np.any(model.cell_kvol > 0):
        from .volume import VolumeTerm
        e += VolumeTerm(model).forces(vert_pos)[1]
    return e


def slot_deviation(model: CellModel, vert_pos: np.ndarray, slot_rest: np.ndarray,
                   cell_rot: np.ndarray) -> np.ndarray:
    """``(nslot, 3)`` ``Q R0_i - r_i`` per slot, m (eq. 5 of the paper uses its norm)."""
    xs = vert_pos[model.slot_vert]
    cen = np.add.reduceat(xs, model.cell_adr, axis=0) / model.cell_nvert[:, None]
    rel = xs - cen[model.slot_cell]
    q = np.transpose(cell_rot, (2, 0, 1))[model.slot_cell]
    return np.einsum("sij,sj->si", q, slot_rest) - rel


class SlotForces:
    """Eq. (3)'s force on the vertices of some slots, ``k (Q R0_i - r_i)`` (no
    volume term), for measurements: only those slots' cells are visited, their
    centroids from padded vertex lists built once.

    Args:
        model: the cell model. slots: the slot ids (any order; the output's).
        backend: ``numpy``, ``numba`` (:func:`hybrid.elastic.kernels.slot_forces`,
            the same formula) or ``auto``.
    """

    def __init__(self, model: CellModel, slots, backend: str = "auto"):
        self.model = model
        self.slots = np.asarray(slots, np.int64)
        self._kernels = kernels if kernels.resolve_backend(backend) == "numba" else None
        cells = np.unique(model.slot_cell[self.slots])
        nmax = int(model.cell_nvert[cells].max()) if len(cells) else 1
        self._pad = np.zeros((len(cells), nmax), np.int64)
        self._w = np.zeros((len(cells), nmax))
        for i, c in enumerate(cells):  # build time only
            v = model.cell_vertices(c)
            self._pad[i, :len(v)] = v
            self._w[i, :len(v)] = 1.0 / len(v)
        self._cellpos = np.searchsorted(cells, model.slot_cell[self.slots])

    def __call__(self, vert_pos: np.ndarray, cell_rot: np.ndarray,
                 slot_rest: np.ndarray) -> np.ndarray:
        """``(len(slots), 3)`` N at ``vert_pos`` with the rotations ``(3, 3, ncell)``."""
        m, s = self.model, self.slots
        if self._kernels is not None:
            out = np.empty((len(s), 3))
            self._kernels.slot_forces(np.ascontiguousarray(vert_pos, float), s, m.slot_vert,
                                      m.slot_cell, m.cell_adr, m.cell_nvert, m.slot_k,
                                      np.ascontiguousarray(slot_rest, float),
                                      np.ascontiguousarray(cell_rot, float), out)
            return out
        cen = np.einsum("cv,cvj->cj", self._w, np.take(vert_pos, self._pad, axis=0))
        rel = np.take(vert_pos, m.slot_vert[s], axis=0) - cen[self._cellpos]
        q = cell_rot[:, :, m.slot_cell[s]]  # (3, 3, n)
        goal = np.einsum("ijn,nj->ni", q, slot_rest[s])
        return m.slot_k[s, None] * (goal - rel)
