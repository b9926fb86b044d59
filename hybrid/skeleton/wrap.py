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
explicit step). The reaction goes to the cylinder's body. The contact itself
is the elastic layer's :class:`hybrid.elastic.contact.CylinderContact`; this
module places it.

A joint's capsule (:func:`capsule_mesh`) is the other cylinder on a joint's
axis: a closed surface on the parent bone that the bones' contact
(:class:`hybrid.elastic.contact.FieldContact`, through its distance field)
keeps the fat off as it keeps it off the bones. It stands for what bridges
the bones' concavities at the joint, which the anatomy's bones alone leave
open: behind a flexed knee the femur's intercondylar notch and the wedge
between the femur's condyles and the tibia's plateau hold the posterior
capsule, the cruciate ligaments, the menisci's posterior horns and the
popliteus. Its radius lies inside the condyles (MyoLeg's femur within 3 cm of
the knee axis' level: a median 2.4 cm from the axis), so it reaches past the
bones only there.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..elastic.contact import CylinderContact


@dataclasses.dataclass(frozen=True)
class WrapCylinder:
    """Attributes (SI): ``point``/``axis`` the cylinder's axis at the reference
    pose, ``radius``, ``half_length`` along the axis, ``frequency`` rad/s."""

    point: np.ndarray
    axis: np.ndarray
    radius: float
    half_length: float
    frequency: float


def joint_axis(body_defs, body_names, joint: str):
    """``(parent, point, axis)``: the body index of ``joint``'s parent, a point
    on its axis and the unit axis (world, reference pose); None when no body
    of the skeleton (``body_defs``, :mod:`hybrid.skeleton.mjcf`) turns on it."""
    d = next((d for d in body_defs if d.joint is not None and d.joint.name == joint), None)
    if d is None:
        return None
    axis = np.asarray(d.joint.axis, float)
    return body_names.index(d.parent), np.asarray(d.origin, float), axis / np.linalg.norm(axis)


def capsule_mesh(point, axis, radius: float, half_length: float, sections: int = 48):
    """The joint capsule's closed, outward cylinder (a ``trimesh.Trimesh``, m):
    ``radius`` round the axis through ``point`` along ``axis``, ``half_length``
    each way; ``sections`` facets round (at 48 the facets lie within
    ``radius (1 - cos(pi / 48))``, 0.2 % of it, of the round surface)."""
    import trimesh
    if not (radius > 0 and half_length > 0):
        raise ValueError(f"a joint capsule needs radius and half_length > 0; got {radius!r}, "
                         f"{half_length!r}")
    mesh = trimesh.creation.cylinder(radius=float(radius), height=2.0 * float(half_length),
                                     sections=int(sections))
    mesh.apply_transform(trimesh.geometry.align_vectors([0.0, 0.0, 1.0], np.asarray(axis, float)))
    mesh.apply_translation(np.asarray(point, float))
    return mesh


def wrapping(cylinder: WrapCylinder, vert_rest: np.ndarray, free: np.ndarray,
             vert_mass: np.ndarray, max_frequency=np.inf,
             backend: str = "auto") -> CylinderContact:
    """The contact of the free vertices with ``cylinder`` (fixed in the world).

    Args:
        cylinder: the obstacle (on a body that does not move in the scene).
        vert_rest: ``(nvert, 3)`` rest positions; candidates are free vertices
            outside the cylinder at rest.
        free: ``(nvert,)`` bool, integrated vertices.
        vert_mass: ``(nvert,)`` kg.
        max_frequency: rad/s, scalar or ``(nvert,)``: a cap on the contact
            frequency per vertex (what the explicit step that moves the vertex
            holds), applied below ``cylinder.frequency``.
        backend: of the contact's force evaluation (:mod:`hybrid.elastic.kernels`).
    """
    axis = np.asarray(cylinder.axis, float)
    axis = axis / np.linalg.norm(axis)
    rel = vert_rest - np.asarray(cylinder.point, float)
    along = rel @ axis
    radial = np.linalg.norm(rel - np.outer(along, axis), axis=1)
    verts = np.flatnonzero(free & (radial >= cylinder.radius))
    cap = np.broadcast_to(np.asarray(max_frequency, float), (len(vert_rest),))[verts]
    k = vert_mass[verts] * np.minimum(cylinder.frequency, cap)**2
    return CylinderContact(cylinder.point, axis, cylinder.radius, cylinder.half_length, verts, k,
                           backend)
