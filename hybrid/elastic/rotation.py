"""Per-cell best-fit rotations (the Q of eq. 3), batched over all cells.

Eq. (3) of the paper asks for the rotation ``Q`` of each cell for which the
restoring forces have zero net moment, ``sum_i r_i x Q R0_i = 0``.  That is the
stationarity condition of ``max_Q tr(Q^T A)`` with ``A = sum_i r_i R0_i^T``, so
``Q`` is the rotation factor of the polar decomposition of ``A`` (Mueller et
al. 2005, shape matching).

Two routines live here:

* :func:`polar_rotation_svd` -- exact, through a batched SVD, reflection-safe
  (``U diag(1, 1, det(U V^T)) V^T``).  Used once to initialise a state and as
  the reference in tests; too slow for the time step (~1.7 ms for 832 cells).
* :func:`refine_rotations_t` -- rotation-increment iteration in the spirit of
  Mueller, Bender, Chentanez and Macklin 2016, "A robust method to extract the
  rotational part of deformations": each pass multiplies the estimate by an
  exact rotation ``exp([w])``, so it only ever produces proper rotations. The
  increment ``w`` is a Newton step on ``tr(Q^T A)`` where that is well posed
  and Mueller's always-ascending step ``sum_j Q_j x A_j / |tr(Q^T A)|``
  elsewhere. No special case is needed for a reflected (``det A < 0``) or flat
  (rank-2 ``A``) cell; for a collapsed cell (``A = 0``) the previous rotation
  is kept. Warm-started from the previous time step, one pass of closed-form
  3x3 arithmetic over ``(3, 3, ncell)`` arrays is enough. A cold start far
  from the answer (near a saddle of ``tr(Q^T A)``, e.g. a half turn away)
  converges slowly; states are therefore initialised with the SVD.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-300


def polar_rotation_svd(cov: np.ndarray) -> np.ndarray:
    """Exact closest proper rotation to each matrix.

    Args:
        cov: ``(n, 3, 3)`` matrices ``A = sum_i r_i R0_i^T``.

    Returns:
        ``(n, 3, 3)`` rotations ``Q`` maximising ``tr(Q^T A)`` with
        ``det Q = +1``. For ``det A > 0`` this is the polar rotation of ``A``.
    """
    u, _, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(u @ vt))
    d[d == 0] = 1.0
    u = u.copy()
    u[:, :, 2] *= d[:, None]
    return u @ vt


_I1 = [1, 2, 0]
_I2 = [2, 0, 1]


def _rodrigues_t(omega: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(3, 3, n)`` from rotation vectors ``(3, n)``."""
    theta = np.sqrt(np.einsum("in,in->n", omega, omega))
    axis = omega / np.where(theta > 0.0, theta, 1.0)
    c = np.cos(theta)
    s = np.sin(theta)
    rot = (1.0 - c) * (axis[:, None, :] * axis[None, :, :])
    sa = s * axis
    rot[0, 0] += c
    rot[1, 1] += c
    rot[2, 2] += c
    rot[0, 1] -= sa[2]
    rot[1, 0] += sa[2]
    rot[0, 2] += sa[1]
    rot[2, 0] -= sa[1]
    rot[1, 2] -= sa[0]
    rot[2, 1] += sa[0]
    return rot


def rodrigues(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(n, 3, 3)`` from rotation vectors ``(n, 3)`` (axis
    times angle, rad)."""
    return np.ascontiguousarray(np.moveaxis(_rodrigues_t(np.asarray(rotvec, float).T), 2, 0))


def moment_residual_t(rot_t: np.ndarray, cov_t: np.ndarray) -> np.ndarray:
    """``(3, n)`` vector ``sum_j Q_j x A_j`` (columns j); zero where eq. (3) holds."""
    return (rot_t[_I1] * cov_t[_I2] - rot_t[_I2] * cov_t[_I1]).sum(axis=1)


def _newton_step_t(rot_t: np.ndarray, cov_t: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Rotation vector ``(3, n)`` of one safeguarded Newton step on ``tr(Q^T A)``.

    With ``M = A Q^T`` and gradient ``g = sum_j Q_j x A_j``, the Hessian of
    ``-tr(exp([w]) Q)^T A)`` at ``w = 0`` is ``H = tr(M) I - sym(M)``; the step is
    ``H^-1 g`` (closed-form 3x3 cofactor solve). Where ``H`` is not positive
    definite (far from the optimum: a reflected or half-turned estimate) the
    step falls back to Mueller et al.'s ``g / |tr(M)|``, which always ascends.
    """
    g = moment_residual_t(rot_t, cov_t)
    m = np.einsum("ikn,jkn->ijn", cov_t, rot_t)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    a = tr - m[0, 0]
    b = tr - m[1, 1]
    c = tr - m[2, 2]
    d = -0.5 * (m[0, 1] + m[1, 0])
    e = -0.5 * (m[0, 2] + m[2, 0])
    f = -0.5 * (m[1, 2] + m[2, 1])
    c00 = b * c - f * f
    c01 = e * f - d * c
    c02 = d * f - b * e
    c11 = a * c - e * e
    c12 = d * e - a * f
    c22 = a * b - d * d
    det = a * c00 + d * c01 + e * c02
    pd = (a > scale) & (c22 > scale * scale) & (det > scale**3)
    inv = np.where(pd, 1.0 / np.where(pd, det, 1.0), 0.0)
    newton = np.stack([c00 * g[0] + c01 * g[1] + c02 * g[2],
                       c01 * g[0] + c11 * g[1] + c12 * g[2],
                       c02 * g[0] + c12 * g[1] + c22 * g[2]]) * inv
    fallback = g / (np.abs(tr) + scale)
    return np.where(pd, newton, fallback)


def refine_rotations_t(rot_t: np.ndarray, cov_t: np.ndarray, iterations: int) -> np.ndarray:
    """Improve rotation estimates toward the polar rotation of each covariance.

    Component-major layout, so that every operation is one long vector
    operation: ``rot_t[i, j, c]`` is entry ``(i, j)`` of cell ``c``'s rotation.
    Each pass is a safeguarded Newton step (:func:`_newton_step_t`) applied as
    an exact rotation (Rodrigues), so the result is always a proper rotation;
    convergence is quadratic near the answer, so one pass from the previous
    time step's rotation is usually enough.

    Args:
        rot_t: ``(3, 3, n)`` current proper rotations (the warm start).
        cov_t: ``(3, 3, n)`` covariance matrices ``A``.
        iterations: number of passes (0 returns ``rot_t`` unchanged).

    Returns:
        ``(3, 3, n)`` refined rotations (a new array unless ``iterations == 0``).
    """
    scale = 1e-12 * np.abs(cov_t).sum(axis=(0, 1)) + _EPS
    # a blown-up state overflows here quietly; the step's divergence check names it
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(iterations):
            omega = _newton_step_t(rot_t, cov_t, scale)
            rot_t = np.einsum("ijn,jkn->ikn", _rodrigues_t(omega), rot_t)
    return rot_t


def refine_rotations(rot: np.ndarray, cov: np.ndarray, iterations: int) -> np.ndarray:
    """:func:`refine_rotations_t` for ``(n, 3, 3)`` arrays (convenience, slower)."""
    out = refine_rotations_t(np.transpose(rot, (1, 2, 0)), np.transpose(cov, (1, 2, 0)),
                             iterations)
    return np.ascontiguousarray(np.transpose(out, (2, 0, 1)))


def rotation_residual(rot: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Stationarity residual of eq. (3) per cell, ``|sum_j Q_j x A_j|`` ``(n,)``.

    Takes ``(n, 3, 3)`` arrays. Zero at the exact solution; it has the units
    of ``A`` (m^2).
    """
    return np.linalg.norm(
        moment_residual_t(np.transpose(rot, (1, 2, 0)), np.transpose(cov, (1, 2, 0))), axis=0)
