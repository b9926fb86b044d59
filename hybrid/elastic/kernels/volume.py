"""The volume constraint's Gauss-Seidel sweeps (compiled with numba;
:mod:`hybrid.elastic.kernels`)."""

from __future__ import annotations

import numpy as np

from .cells import _gather_relative, _volume_gradient
from .jit import jit


def _project_volumes(pos, inv_mass, model, sweep, iterations, impulse):
    """Gauss-Seidel projection of the volume constraints ``V_c(x) = v0[j]`` of the
    cells ``cells[j]`` of ``sweep`` (:class:`~.bundles.VolumeCells`) over
    ``model`` (:class:`~.bundles.CellArrays`), in that order (:class:`hybrid.elastic.volume.VolumeConstraint`
    orders them by colour, so this is its numpy sweep to round-off). Each
    cell: ``dl = -(V - V0) / sum_i w_i |g_i|^2``, ``x_i += w_i g_i dl``
    (``g_i = dV/dx_i``, ``w_i = inv_mass[v]``, 0 on kinematic vertices);
    ``impulse[v] += g_i dl`` on every vertex (m times the displacement on free
    ones, the reaction on kinematic ones). A cell within ``tol`` of its volume
    (relative) is left as it is (and not looked at again until one of its
    vertices moves), and once a sweep leaves every cell so the rest are
    skipped (they would change nothing). ``omega``: the over-relaxation, ``dl`` times
    it (1: plain Gauss-Seidel), for cells within ``relax_below`` of their
    volume (relative; the others plain)."""
    slot_vert, cell_adr, cell_nvert, _, quad_local, quad_adr, _, _ = model
    cells, v0, tol, omega, relax_below = sweep
    nmax = 1
    for j in range(cells.shape[0]):
        nmax = max(nmax, cell_nvert[cells[j]])
    loc = np.empty((nmax, 3))  # the cell's vertices about its centroid
    grad = np.empty((nmax, 3))  # six times dV/dx_i
    w = np.empty(nmax)
    # with tol: when each vertex last moved and each cell was last found within
    # tol (a count of the updates): a cell none of whose vertices moved since
    # needs no second look
    clock = 0
    moved_at = np.zeros(pos.shape[0] if tol > 0.0 else 0, np.int64)  # (read only with tol)
    checked_at = np.full(cells.shape[0] if tol > 0.0 else 0, -1, np.int64)
    for _ in range(iterations):
        moved = False
        for j in range(cells.shape[0]):
            c = cells[j]
            s0 = cell_adr[c]
            n = cell_nvert[c]
            if tol > 0.0 and checked_at[j] >= 0:
                latest = 0
                for i in range(n):
                    latest = max(latest, moved_at[slot_vert[s0 + i]])
                if latest <= checked_at[j]:
                    continue
            _gather_relative(pos, slot_vert, s0, n, loc)
            if tol > 0.0:  # the volume alone first: a cell within tol needs no update
                six = 0.0
                for t in range(quad_adr[c], quad_adr[c + 1]):  # a . (c x (d - b)) a pair
                    a0, a2 = quad_local[t, 0], quad_local[t, 2]
                    a1, a3 = quad_local[t, 1], quad_local[t, 3]
                    ex = loc[a3, 0] - loc[a1, 0]
                    ey = loc[a3, 1] - loc[a1, 1]
                    ez = loc[a3, 2] - loc[a1, 2]
                    six += (loc[a0, 0] * (loc[a2, 1] * ez - loc[a2, 2] * ey)
                            + loc[a0, 1] * (loc[a2, 2] * ex - loc[a2, 0] * ez)
                            + loc[a0, 2] * (loc[a2, 0] * ey - loc[a2, 1] * ex))
                if abs(six / 6.0 - v0[j]) <= tol * v0[j]:
                    checked_at[j] = clock
                    continue
            for i in range(n):
                w[i] = inv_mass[slot_vert[s0 + i]]
            six = _volume_gradient(loc, n, quad_local, quad_adr[c], quad_adr[c + 1], grad)
            denom = 0.0
            for i in range(n):
                denom += w[i] * (grad[i, 0] * grad[i, 0] + grad[i, 1] * grad[i, 1]
                                 + grad[i, 2] * grad[i, 2])
            if not denom > 0.0:
                continue
            # g = grad / 6, so dl = -C / (sum w |grad|^2 / 36) and g dl = grad * 6 * (-C) / denom
            off = six / 6.0 - v0[j]
            w_c = omega if abs(off) < relax_below * v0[j] else 1.0
            dl6 = -6.0 * w_c * off / denom
            moved = True
            clock += 1
            for i in range(n):
                v = slot_vert[s0 + i]
                wi = w[i]
                if tol > 0.0 and wi != 0.0:
                    moved_at[v] = clock
                g0, g1, g2 = grad[i, 0] * dl6, grad[i, 1] * dl6, grad[i, 2] * dl6
                pos[v, 0] += wi * g0
                pos[v, 1] += wi * g1
                pos[v, 2] += wi * g2
                impulse[v, 0] += g0
                impulse[v, 1] += g1
                impulse[v, 2] += g2
        if not moved:  # every cell within tol: the sweeps left would change nothing
            break


def _apply_impulse(impulse, vel, inv_mass, dt, force, kin, force_out, kin_force, constraint):
    """The projection's velocity correction and forces (the step's end,
    :meth:`hybrid.elastic.integrators.Integrator._project`, the same
    arithmetic): ``vel += impulse * (inv_mass / dt)``; ``force_out = force +
    impulse / dt^2``, its kinematic rows ``kin`` into ``kin_force`` and the
    impulse's there, ``/ dt^2``, into ``constraint``."""
    c = 1.0 / dt**2
    for v in range(vel.shape[0]):
        s = inv_mass[v] / dt
        for j in range(3):
            vel[v, j] += impulse[v, j] * s
            force_out[v, j] = force[v, j] + impulse[v, j] * c
    for i in range(kin.shape[0]):
        v = kin[i]
        for j in range(3):
            kin_force[i, j] = force_out[v, j]
            constraint[i, j] = impulse[v, j] * c


# compiled (None without numba); a callee before its callers
_project_volumes = project_volumes = jit(_project_volumes)
apply_impulse = jit(_apply_impulse)
