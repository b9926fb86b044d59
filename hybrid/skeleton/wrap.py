"""A bone as an obstacle: a wrapping cylinder the soft tissue cannot enter.

Without it, nothing stops the muscles crossing a joint from cutting straight
through the bones as the joint bends: the hamstrings' line of action then
passes through the knee axis at ~50 degrees of flexion and the knee cannot
flex further (measured on the phantom: moment arm 15 mm at 0 degrees, 0 at 48
degrees). Real hamstring tendons wrap round the femoral condyles; musculo-
skeletal models give them a wrapping surface (e.g. OpenSim's wrap cylinders).

Here: a cylinder on the proximal bone, along the hinge axis through the
femoral condyles. Every free soft-tissue vertex that starts outside it gets a
penalty force ``k_i (R - r)`` radially outward when it is inside (``r < R``)
within the cylinder's length, ``k_i = m_i w^2`` with a contact frequency
``w`` below the elastic layer's fastest mode (so the contact never sets the
explicit step). The reaction goes to the cylinder's body. Vectorized over the
candidate vertices.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class WrapCylinder:
    """Attributes (SI): ``point``/``axis`` the cylinder's axis at the reference
    pose, ``radius``, ``half_length`` along the axis, ``frequency`` rad/s."""

    point: np.ndarray
    axis: np.ndarray
    radius: float
    half_length: float
    frequency: float


class Wrapping:
    """Penalty contact of the free vertices with one cylinder fixed in the world.

    Args:
        cylinder: the obstacle (on a body that does not move in the scene).
        vert_rest: ``(nvert, 3)`` rest positions; candidates are free vertices
            outside the cylinder at rest.
        free: ``(nvert,)`` bool, integrated vertices.
    """

    def __init__(self, cylinder: WrapCylinder, vert_rest: np.ndarray, free: np.ndarray,
                 vert_mass: np.ndarray):
        self.cyl = cylinder
        a = np.asarray(cylinder.axis, float)
        self._axis = a / np.linalg.norm(a)
        self._point = np.asarray(cylinder.point, float)
        rel = vert_rest - self._point
        along = rel @ self._axis
        radial = np.linalg.norm(rel - np.outer(along, self._axis), axis=1)
        self.verts = np.flatnonzero(free & (radial >= cylinder.radius))
        self.k = vert_mass[self.verts] * cylinder.frequency**2

    def forces(self, vert_pos: np.ndarray) -> np.ndarray:
        """``(ncand, 3)`` penalty forces on the candidate vertices at ``vert_pos``, N."""
        rel = np.take(vert_pos, self.verts, axis=0) - self._point
        along = rel @ self._axis
        radial = rel - along[:, None] * self._axis
        r = np.sqrt(np.einsum("ij,ij->i", radial, radial))
        depth = self.cyl.radius - r
        inside = (depth > 0) & (np.abs(along) <= self.cyl.half_length) & (r > 0)
        scale = np.where(inside, self.k * depth / np.where(r > 0, r, 1.0), 0.0)
        f = scale[:, None] * radial
        return f
