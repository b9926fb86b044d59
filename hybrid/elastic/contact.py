"""Contact: penalty forces that keep vertices out of a rigid obstacle.

An integrator's ``contact`` (see :mod:`hybrid.elastic.integrators`) is an
object with ``verts`` (candidate vertex ids) and ``forces(vert_pos)``
(``(ncand, 3)`` N on them); the integrators add the forces where the step's
explicit forces act and report the reaction as ``state.contact_force``.

:class:`CylinderContact` is the one obstacle so far (the condyle wrapping
cylinder, :mod:`hybrid.skeleton.wrap`): a candidate inside a finite cylinder
(``r < R``, ``|along| <= half_length``) is pushed radially out by
``k_i (R - r)``. Vectorized over the candidates (numpy); the numba backend
evaluates the same formula in :func:`hybrid.elastic.kernels.cylinder_forces`.
"""

from __future__ import annotations

import numpy as np


class CylinderContact:
    """Penalty contact of candidate vertices with a cylinder fixed in the world.

    Args:
        point: ``(3,)`` a point on the axis, m. axis: ``(3,)`` its direction.
        radius: m. half_length: m, along the axis from ``point``.
        verts: ``(ncand,)`` candidate vertex ids.
        k: ``(ncand,)`` penalty stiffness per candidate, N/m.
        backend: ``"auto"``, ``"numpy"`` or ``"numba"`` (:mod:`hybrid.elastic.kernels`).
    """

    def __init__(self, point, axis, radius: float, half_length: float, verts, k,
                 backend: str = "auto"):
        from .kernels import resolve_backend
        self.backend = resolve_backend(backend)
        axis = np.asarray(axis, float)
        self.axis = axis / np.linalg.norm(axis)
        self.point = np.asarray(point, float)
        self.radius = float(radius)
        self.half_length = float(half_length)
        self.verts = np.ascontiguousarray(verts, np.int64)
        self.k = np.ascontiguousarray(k, float)
        if self.k.shape != self.verts.shape:
            raise ValueError("contact: one stiffness per candidate vertex is needed")

    def forces(self, vert_pos: np.ndarray) -> np.ndarray:
        """``(ncand, 3)`` penalty forces on the candidate vertices at ``vert_pos``, N."""
        if self.backend == "numba":
            from .kernels import cylinder_forces
            out = np.empty((len(self.verts), 3))
            cylinder_forces(np.ascontiguousarray(vert_pos, dtype=float), self.verts, self.k,
                            self.point, self.axis, self.radius, self.half_length, out)
            return out
        rel = np.take(vert_pos, self.verts, axis=0) - self.point
        along = rel @ self.axis
        radial = rel - along[:, None] * self.axis
        r = np.sqrt(np.einsum("ij,ij->i", radial, radial))
        depth = self.radius - r
        inside = (depth > 0) & (np.abs(along) <= self.half_length) & (r > 0)
        scale = np.where(inside, self.k * depth / np.where(r > 0, r, 1.0), 0.0)
        return scale[:, None] * radial

    def subset(self, keep: np.ndarray, vert_map: np.ndarray) -> "CylinderContact":
        """The candidates ``keep`` (``(ncand,)`` bool) on a sub-model whose vertex
        ``vert_map[v]`` is vertex ``v`` here."""
        verts = vert_map[self.verts[keep]]
        if np.any(verts < 0):
            raise ValueError("a contact candidate is not in the sub-model")
        return CylinderContact(self.point, self.axis, self.radius, self.half_length, verts,
                               self.k[keep], self.backend)
