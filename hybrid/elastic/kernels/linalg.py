"""Linear algebra: the implicit integrator's factorised solve (compiled with
numba; :mod:`hybrid.elastic.kernels`)."""

from __future__ import annotations

from .jit import jit


def _lu_solve(l_ptr, l_idx, l_val, u_ptr, u_idx, u_diag, u_val, perm_r, perm_c, b, work, out):
    """``out = A^-1 b`` for ``b (n, 3)`` from SuperLU's factors ``Pr A Pc = L
    U`` (``L`` unit lower without its diagonal, ``U`` upper without its
    diagonal ``u_diag``, both CSC): ``work = Pr b``, a forward substitution
    through ``L``, a backward one through ``U``, ``out = Pc`` of it. What
    ``scipy.sparse.linalg.splu(...).solve`` does, without its per-call
    overhead (the implicit step solves once an iteration)."""
    n = b.shape[0]
    for i in range(n):
        r = perm_r[i]
        work[r, 0] = b[i, 0]
        work[r, 1] = b[i, 1]
        work[r, 2] = b[i, 2]
    for j in range(n):  # L z = y, column by column
        z0, z1, z2 = work[j, 0], work[j, 1], work[j, 2]
        for p in range(l_ptr[j], l_ptr[j + 1]):
            i, a = l_idx[p], l_val[p]
            work[i, 0] -= a * z0
            work[i, 1] -= a * z1
            work[i, 2] -= a * z2
    for j in range(n - 1, -1, -1):  # U w = z, from the last column
        inv = 1.0 / u_diag[j]
        w0, w1, w2 = work[j, 0] * inv, work[j, 1] * inv, work[j, 2] * inv
        work[j, 0], work[j, 1], work[j, 2] = w0, w1, w2
        for p in range(u_ptr[j], u_ptr[j + 1]):
            i, a = u_idx[p], u_val[p]
            work[i, 0] -= a * w0
            work[i, 1] -= a * w1
            work[i, 2] -= a * w2
    for i in range(n):
        c = perm_c[i]
        out[i, 0] = work[c, 0]
        out[i, 1] = work[c, 1]
        out[i, 2] = work[c, 2]


# compiled (None without numba); a callee before its callers
lu_solve = jit(_lu_solve)
