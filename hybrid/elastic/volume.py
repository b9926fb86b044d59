"""Volume preservation: an optional per-cell volume term.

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
