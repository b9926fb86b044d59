"""Rest shapes that change in time (eq. 4 of the paper).

A contracting muscle cell gets a new rest shape: scaled by ``c`` along the
muscle's long axis ``a`` and by ``sqrt(1/c)`` across it, so its rest volume is
kept: ``R' = sqrt(1/c) R + (c - sqrt(1/c)) (R . a) a``. Scaling is always
applied to the model's original rest shape (``model.slot_rest``), with the
total contraction ``c``, never compounded on the previous step's shape, so the
result does not depend on the time step.
"""

from __future__ import annotations

import numpy as np

from .model import CellModel


def axial_scale(slot_rest: np.ndarray, slot_axis: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Eq. (4) for many slots.

    Args:
        slot_rest: ``(n, 3)`` rest offsets, m.
        slot_axis: ``(n, 3)`` unit long axis per slot.
        c: ``(n,)`` or scalar contraction factor, ``c > 0`` (``c < 1`` shortens).

    Returns:
        ``(n, 3)`` scaled offsets; volume-preserving (det = c * (1/c) = 1).
    """
    c = np.asarray(c, dtype=float)
    if np.any(~(c > 0)):
        raise ValueError("contraction factors must be positive")
    along = np.einsum("ij,ij->i", slot_rest, slot_axis)[:, None] * slot_axis
    return _scale(slot_rest, along, c[..., None] if c.ndim else c)


def _scale(rest: np.ndarray, along: np.ndarray, c) -> np.ndarray:
    """Eq. (4) given the along-axis part ``(R . a) a`` of every offset."""
    across = np.sqrt(1.0 / c)
    return across * rest + (c - across) * along


class CellScaler:
    """Applies eq. (4) to a fixed set of cells, fast enough for every time step.

    Args:
        model: the cell model.
        cells: ``(m,)`` cell indices to scale.
        cell_axis: ``(m, 3)`` long axis of each of those cells (normalised here).
    """

    def __init__(self, model: CellModel, cells, cell_axis):
        cells = np.asarray(cells, dtype=np.int64)
        axis = np.asarray(cell_axis, dtype=float).reshape(len(cells), 3)
        norm = np.linalg.norm(axis, axis=1)
        if np.any(~(norm > 0)):
            raise ValueError("every scaled cell needs a non-zero long axis")
        axis = axis / norm[:, None]
        nv = model.cell_nvert[cells]
        self.slots = np.concatenate(
            [np.arange(a, a + n) for a, n in zip(model.cell_adr[cells], nv)]
        ) if len(cells) else np.zeros(0, np.int64)
        #: ``(len(slots),)`` index into ``cells`` of each slot.
        self.slot_owner = np.repeat(np.arange(len(cells)), nv)
        self.slot_axis = axis[self.slot_owner]
        self.rest0 = np.array(model.slot_rest[self.slots])
        self.ncells = len(cells)
        self._along = np.einsum("ij,ij->i", self.rest0, self.slot_axis)[:, None] * self.slot_axis
        #: (control, its rest_version after the last write, factors, the scalar given)
        self._last = None

    def apply(self, control, cell_c) -> None:
        """Write scaled rest shapes into ``control.slot_rest`` and bump its version.

        Nothing is written (and the version stays) when the factors are those
        this scaler last wrote into the same, since unchanged, control: a
        muscle held at its floor costs nothing per step.

        Args:
            control: a :class:`~hybrid.elastic.state.Control`.
            cell_c: scalar or ``(m,)`` total contraction factor of each cell.
        """
        last = self._last
        unchanged = last is not None and last[0] is control and last[1] == control.rest_version
        if unchanged and isinstance(cell_c, float) and cell_c == last[3]:
            return  # the common case, a scalar factor held: no array work at all
        c = np.broadcast_to(np.asarray(cell_c, dtype=float), (self.ncells,))
        if np.any(~(c > 0)):
            raise ValueError("contraction factors must be positive")
        if unchanged and np.array_equal(last[2], c):
            return
        control.slot_rest[self.slots] = _scale(self.rest0, self._along,
                                               c[self.slot_owner][:, None])
        control.rest_changed()
        self._last = (control, control.rest_version, c.copy(),
                      cell_c if isinstance(cell_c, float) else None)
