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


class VolumeTerm:
    """The volume forces of one model's cells with ``cell_kvol > 0``."""

    def __init__(self, model: CellModel):
        cells = np.flatnonzero(model.cell_kvol > 0)
        self.cells = cells
        mask = np.isin(model.tri_cell, cells)
        self.tri = model.tri_vert[mask]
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
        a, b, c = (vert_pos[self.tri[:, i]] for i in range(3))
        bc = np.cross(b, c)
        vol = np.bincount(self.owner, weights=np.einsum("ij,ij->i", a, bc),
                          minlength=len(self.cells)) / 6.0
        dv = vol - self.v0
        coef = (-self.kappa * dv / 6.0)[self.owner][:, None]
        stacked = np.concatenate([coef * bc, coef * np.cross(c, a), coef * np.cross(a, b)])
        return self.scatter @ stacked, 0.5 * float(self.kappa @ dv**2)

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
