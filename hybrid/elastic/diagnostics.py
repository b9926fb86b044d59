"""Energies, momenta, the explicit step limit, and the typed divergence error.

Step limits (linear analysis about the rest state, rotation terms neglected):
the stiffness matrix of the elastic layer is ``L = D^T K D`` (``D`` the
per-cell centering operator, ``K`` the slot stiffnesses); its largest mode on
the free vertices has ``w_max^2 = lambda_max(M^-1 L)``.

* ``symplectic`` (semi-implicit Euler) is stable for ``dt < 2 / w_max``.
* ``paper`` (forward Euler, eqs. 1-2) multiplies the energy of an undamped
  mode by ``1 + (w dt)^2`` every step: unstable at every ``dt``. With
  mass-proportional damping ``alpha`` a mode decays only if
  ``dt < alpha / w^2``; that is the limit reported.
* ``implicit`` has no step limit.

``w_max`` comes from Gershgorin's bound on ``M^-1 L`` (cheap, an upper bound,
so the reported step is safe) or from a sparse eigen-solve (``exact=True``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import kernels
from .geometry import signed_volumes
from .model import CellModel
from .state import State


class DivergenceError(RuntimeError):
    """The simulation left the range where it can be trusted.

    Attributes:
        reason: ``"non-finite"``, ``"runaway"`` or ``"inverted"``.
        step: the step at which it was detected.
        time: simulated time at that step, s.
        cells: indices of the worst cells (largest offence first).
        verts: indices of the worst vertices, if the check is per vertex.
    """

    def __init__(self, reason: str, step: int, time: float, detail: str,
                 cells=(), verts=(), hint: str = ""):
        self.reason = reason
        self.step = int(step)
        self.time = float(time)
        self.cells = [int(c) for c in cells]
        self.verts = [int(v) for v in verts]
        where = []
        if self.cells:
            where.append(f"cells {self.cells}")
        if self.verts:
            where.append(f"vertices {self.verts}")
        msg = f"simulation diverged ({reason}) at step {self.step}, t = {self.time:.6g} s"
        if where:
            msg += " in " + ", ".join(where)
        msg += f": {detail}"
        if hint:
            msg += f". {hint}"
        self._args = (reason, self.step, self.time, detail, self.cells, self.verts, hint)
        super().__init__(msg)

    def __reduce__(self):
        # its own arguments, so a run in a worker process reports it whole
        return type(self), self._args


@dataclasses.dataclass(frozen=True)
class DivergenceCheck:
    """Settings of the per-step divergence check.

    Attributes:
        max_step_ratio: a free vertex that moves, relative to its cell's
            centroid, farther than this multiple of its smallest cell's size
            (rms radius) in one step counts as a runaway (energy blow-up).
        allow_inverted: if False, a cell turned inside out raises: its best
            linear fit to its rest shape is a reflection (``det A <= 0``)
            and its signed volume is not positive (a sheared cell whose fit
            flips while it keeps its volume is not inside out: shape
            matching still pulls it to the nearest rotation).
        every: run the runaway and inversion checks every this many steps;
            non-finite values are looked for after every step.
    """

    max_step_ratio: float = 1.0
    allow_inverted: bool = False
    every: int = 4


def kinetic_energy(model: CellModel, state: State) -> float:
    """``0.5 sum m |v|^2`` over free vertices, J."""
    v = state.vert_vel[model.free_vert]
    return 0.5 * float(np.einsum("i,ij,ij->", model.vert_mass[model.free_vert], v, v))


def gravity_energy(model: CellModel, state: State) -> float:
    """Potential energy of gravity of the free vertices, ``-sum m g . x``, J."""
    f = model.free_vert
    return -float(model.vert_mass[f] @ (state.vert_pos[f] @ model.gravity))


def linear_momentum(model: CellModel, state: State) -> np.ndarray:
    """``(3,)`` ``sum m v`` over all vertices, kg m/s."""
    return model.vert_mass @ state.vert_vel


def angular_momentum(model: CellModel, state: State, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """``(3,)`` ``sum m (x - origin) x v``, kg m^2/s."""
    r = state.vert_pos - np.asarray(origin, float)
    return model.vert_mass @ np.cross(r, state.vert_vel)


def stiffness_matrix(model: CellModel) -> sp.csr_matrix:
    """``(nvert, nvert)`` linear stiffness ``L = D^T K D`` about any rotation, N/m."""
    d = model.centering
    return (d.T @ sp.diags(model.slot_k) @ d).tocsr()


def max_frequency(model: CellModel, exact: bool = False, anchors=None) -> float:
    """Largest angular frequency ``w_max`` (rad/s) of the free vertices' linear modes.

    With ``anchors`` (:class:`~hybrid.elastic.anchors.Anchors`), raised for
    their springs: an anchored vertex gets ``k / n`` more stiffness, so ``w^2``
    grows by at most ``max k / (n m)`` (a safe, slightly pessimistic bound).
    """
    w = _cell_frequency(model, exact)
    if anchors is None or anchors.n == 0:
        return w
    return float(np.sqrt(w * w + anchors.max_vertex_stiffness(model.vert_mass)))


def _cell_frequency(model: CellModel, exact: bool) -> float:
    free = model.free_vert
    if free.size == 0 or model.ncell == 0:
        return 0.0
    m = model.vert_mass[free]
    vol = None
    if np.any(model.cell_kvol > 0):
        from .volume import VolumeTerm
        vol = VolumeTerm(model).gradients(model.vert_rest)  # (vert, grad, cell)
    if not exact:
        # Gershgorin on M^-1 K: row i of L sums, in absolute value, to at most
        # 2 k_c (1 - 1/n_c) per cell c containing vertex i; the volume term's
        # Gauss-Newton Hessian kappa g g^T adds kappa |g_i|_1 sum_j |g_j|_1.
        per_slot = 2.0 * model.slot_k * (1.0 - 1.0 / model.cell_nvert[model.slot_cell])
        row = np.bincount(model.slot_vert, weights=per_slot, minlength=model.nvert)
        if vol is not None:
            v, g, c = vol
            l1 = np.abs(g).sum(axis=1)
            per_cell = np.bincount(c, weights=l1, minlength=model.ncell)
            row = row + np.bincount(v, weights=model.cell_kvol[c] * l1 * per_cell[c],
                                    minlength=model.nvert)
        return float(np.sqrt(np.max(row[free] / m)))
    lap = sp.kron(stiffness_matrix(model), sp.eye(3)).tocsr()
    if vol is not None:
        v, g, c = vol
        rows, cols, vals = [], [], []
        for cell in np.unique(c):  # build-time analysis, not a time step
            sel = c == cell
            idx = (3 * v[sel][:, None] + np.arange(3)).ravel()
            gg = g[sel].ravel()
            rows.append(np.repeat(idx, len(idx)))
            cols.append(np.tile(idx, len(idx)))
            vals.append(model.cell_kvol[cell] * np.outer(gg, gg).ravel())
        lap = lap + sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                          np.concatenate(cols))), shape=lap.shape)
    f3 = (3 * free[:, None] + np.arange(3)).ravel()
    lff = lap[f3][:, f3]
    s = sp.diags(1.0 / np.sqrt(np.repeat(m, 3)))
    op = (s @ lff @ s).tocsc()
    if op.shape[0] < 50:
        lam = np.linalg.eigvalsh(op.toarray())[-1]
    else:
        lam = spla.eigsh(op, k=1, which="LA", return_eigenvectors=False, tol=1e-6)[0]
    return float(np.sqrt(max(lam, 0.0)))


def stable_dt(model: CellModel, integrator: str, damping: float = 0.0,
              exact: bool = False) -> float:
    """Largest stable time step (s) predicted for an integrator by name.

    Returns ``inf`` for ``implicit`` and ``0.0`` for an undamped ``paper``
    integrator (forward Euler is unstable at every step size).
    """
    w = max_frequency(model, exact=exact)
    if integrator == "implicit" or w == 0.0:
        return float("inf")
    if integrator == "symplectic":
        return 2.0 / w
    if integrator == "paper":
        return damping / w**2
    raise ValueError(f"unknown integrator {integrator!r}; choose paper, symplectic or implicit")


def _det3_t(a: np.ndarray) -> np.ndarray:
    """Determinants of ``(3, 3, n)`` component-major matrices, ``(n,)``."""
    return (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
            - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
            + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))


def _hint(model: CellModel, integrator: str, dt: float) -> str:
    if integrator == "implicit":
        return ("Reduce dt, or check the rest shapes, kinematic targets and forces "
                "that drive the model")
    return (f"dt = {dt:.3g} s; the predicted limit of the {integrator} integrator is "
            f"{stable_dt(model, integrator):.3g} s. Reduce dt, add damping, or use the "
            f"implicit integrator")


def check_step(model: CellModel, settings: DivergenceCheck, state: State,
               old_pos: np.ndarray, cell_cov: np.ndarray | None, integrator: str,
               dt: float, hint=None, backend: str = "numpy") -> None:
    """Raise :class:`DivergenceError` if the step just taken is not trustworthy.

    ``cell_cov`` is the ``(3, 3, ncell)`` covariance of the last force
    evaluation (its determinant tells an inverted cell), or None. ``hint``: a
    callable giving the remedy to name (called only on an error); by default
    the integrator's predicted step limit. ``backend = "numba"`` measures the
    worst step in one compiled loop (the report, if there is one, in numpy).
    """
    def remedy() -> str:
        return hint() if hint is not None else _hint(model, integrator, dt)

    if backend == "numba" and model.ncell:
        worst2 = kernels.worst_step_ratio2(state.vert_pos, old_pos, model.slot_vert,
                                           model.cell_adr, model.cell_nvert, model.vert_cell0,
                                           model.vert_inv_size2)
        if worst2 <= settings.max_step_ratio**2:
            _check_inverted(model, settings, state, cell_cov, remedy)
            return
    free = model.free_vert
    disp = state.vert_pos - old_pos
    if model.ncell:
        # motion relative to the vertex's cell: a whole cell carried along
        # (a bone moving it, a fast but rigid swing) is no runaway
        mean = np.add.reduceat(np.take(disp, model.slot_vert, axis=0), model.cell_adr, axis=0)
        mean /= model.cell_nvert[:, None]
        c0 = model.vert_cell0
        disp = disp - np.where(c0[:, None] >= 0, np.take(mean, np.maximum(c0, 0), axis=0), 0.0)
    ratio2 = np.einsum("ij,ij->i", disp, disp) * model.vert_inv_size2
    worst2 = float(np.max(ratio2)) if ratio2.size else 0.0
    if not worst2 <= settings.max_step_ratio**2:  # also catches NaN
        ratio = np.sqrt(ratio2[free])
        worst = float(np.nanmax(ratio)) if np.any(np.isfinite(ratio)) else float("nan")
        finite = np.isfinite(ratio)
        order = np.argsort(np.where(finite, -ratio, -np.inf))[:5]
        verts = free[order]
        cells = np.unique(model.slot_cell[np.isin(model.slot_vert, verts)])[:5]
        if not np.all(finite) or not np.all(np.isfinite(state.vert_vel[free])):
            raise DivergenceError("non-finite", state.step, state.time,
                                  "positions or velocities became NaN or infinite",
                                  cells, verts, remedy())
        raise DivergenceError(
            "runaway", state.step, state.time,
            f"a vertex moved {worst:.3g} times its cell size against its cell in one step "
            f"(limit {settings.max_step_ratio:g}): the energy is blowing up", cells, verts, remedy())
    _check_inverted(model, settings, state, cell_cov, remedy)


def _volumes_of(model: CellModel, vert_pos: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """``(len(cells),)`` the signed volumes of ``cells`` (sorted ids), m^3."""
    on = np.isin(model.tri_cell, cells)
    return signed_volumes(vert_pos, model.tri_vert[on],
                          np.searchsorted(cells, model.tri_cell[on]), len(cells))


def _check_inverted(model, settings, state, cell_cov, remedy) -> None:
    if cell_cov is not None and not settings.allow_inverted and model.ncell:
        det = _det3_t(cell_cov)
        bad = np.flatnonzero(det <= 0.0)
        if bad.size:  # of those whose fit flipped, the ones whose volume did too
            bad = bad[_volumes_of(model, state.vert_pos, bad) <= 0.0]
        if bad.size:
            order = bad[np.argsort(det[bad])][:5]
            raise DivergenceError(
                "inverted", state.step, state.time,
                f"{bad.size} cell(s) turned inside out relative to their rest shape",
                order, (), remedy())
