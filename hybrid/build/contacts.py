"""What keeps the tissue off itself and off the bones: the skin against the
skin (:class:`~hybrid.elastic.contact.TissueContact`), the fat against the
bones and the joint's capsule (:class:`~hybrid.elastic.contact.FieldContact`
over each obstacle's distance field), and the condyles' wrapping cylinder
(:mod:`hybrid.skeleton.wrap`). Each builder returns None where the scene
has no such contact."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..anatomy.surface import SKIN_QUAD
from ..elastic.contact import FieldContact, TissueContact
from ..elastic.distance import bone_field
from ..skeleton.wrap import WrapCylinder, capsule_mesh, joint_axis, wrapping


def tissue_contact(cm, cell_kind: np.ndarray, materials, h: float, backend: str):
    """The skin's vertices kept off the skin (swept with the volume
    constraint, after the fat's sweeps), or None (``[materials]
    tissue_contact`` off, or no fat).

    The skin only: with the muscles' sides as obstacles too, the calf's
    skin pressed onto the hamstrings' and gastrocnemius' bellies crushed
    between the bones behind the flexed knee, and the knee scene diverged
    at 0.41 s (125 degrees)."""
    fat = np.flatnonzero(cell_kind == "fat")
    if not materials.tissue_contact or not fat.size:
        return None
    quads = np.array([cm.cell_vertices(c)[SKIN_QUAD] for c in fat], np.int64)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return TissueContact(cm.vert_rest, np.unique(quads), tris, materials.contact_distance,
                         materials.contact_exclude, materials.contact_depth,
                         materials.contact_frequency, h, backend=backend, cells=fat)


def bone_meshes(body_defs: list, meshes: dict) -> list:
    """``[(body, mesh name), ...]``: the bones' meshes (``meshes``: the tissue
    model's, by name), body by body (the bone contact's fields, in order)."""
    return [(b, name) for b, d in enumerate(body_defs) for name in d.meshes if name in meshes]


def obstacles(body_defs: list, body_names: list, meshes: dict, materials,
              capsule_joint: str) -> list:
    """``[(body, mesh), ...]``: the bones' contact's rigid surfaces, each on
    its body: the bones' meshes (:func:`bone_meshes`) and, with ``[materials]
    contact_capsule_radius``, the capsule of ``capsule_joint`` (the scene's
    ``contact_capsule_joint``) on that joint's parent
    (:func:`hybrid.skeleton.wrap.capsule_mesh`)."""
    out = [(b, meshes[n]) for b, n in bone_meshes(body_defs, meshes)]
    at = joint_axis(body_defs, body_names, capsule_joint)
    if materials.contact_capsule_radius > 0 and at is not None:
        body, point, axis = at
        out.append((body, capsule_mesh(point, axis, materials.contact_capsule_radius,
                                       materials.contact_capsule_half_length)))
    return out


def bone_contact(cm, cell_kind: np.ndarray, materials, h: float, backend: str,
                 surfaces: list, body_origin: np.ndarray):
    """``(contact, field_body)``: the fat cells' free vertices (the skin's
    among them) kept off ``surfaces`` (:func:`obstacles`, or a zero-argument
    callable giving them, called only where the contact is made: the
    capsule's mesh needs trimesh, ~0.4 s to import), each field's body; or
    ``(None, None)`` (``tissue_contact`` or ``contact_bones`` off, or no
    fat)."""
    fat = np.flatnonzero(cell_kind == "fat")
    if not (materials.tissue_contact and materials.contact_bones) or not fat.size:
        return None, None
    if callable(surfaces):
        surfaces = surfaces()
    # the grids' reach: wide enough that no candidate outside one is listed
    reach = (materials.contact_bone_distance + FieldContact.SLACK + FieldContact.MARGIN
             + 2 * materials.contact_bone_spacing)
    fields = [bone_field(mesh, materials.contact_bone_spacing, reach) for _, mesh in surfaces]
    verts = np.unique(cm.slot_vert[np.isin(cm.slot_cell, fat)])
    verts = verts[cm.vert_inv_mass[verts] > 0]
    body = np.array([b for b, _ in surfaces], np.int64)
    # swept after the fat's volume sweeps, not after the muscles' alone (whose
    # cells share the fat's inner vertices: swept there too it cost 2 more
    # sweeps a step; docs/elastic.md)
    contact = FieldContact(fields, body_origin[body], cm.vert_rest, verts,
                           materials.contact_bone_distance, materials.contact_bone_exclude,
                           materials.contact_frequency, h, backend=backend, cells=fat)
    return contact, body


@dataclasses.dataclass(frozen=True, eq=False)
class WrapPlacement:
    """Where the wrapping cylinder sits: ``body`` (the wrap joint's parent),
    ``point`` and ``axis`` in that body's frame (m), and whether the body
    moves in the scene (a joint above it turns or the root moves: then the
    cylinder is placed with it every step)."""

    body: int
    point: np.ndarray
    axis: np.ndarray
    moves: bool


def wrap_cylinder(cm, body_defs: list, body_names: list, body_origin: np.ndarray,
                  hinges: list, body, joint: str, contact_cap: np.ndarray, backend: str,
                  root_moves: bool = False):
    """``(contact, placement)``: the free vertices kept out of the cylinder
    of ``body`` (the scene's ``[body]``) on the axis of ``joint`` (its
    ``wrap_joint``; its stiffness capped per vertex at ``contact_cap``,
    rad/s), fixed on that joint's parent; or ``(None, None)`` (no such
    joint, or ``wrap_radius = 0``); ``root_moves``: the skeleton's root
    follows a recorded motion (every body moves)."""
    at = joint_axis(body_defs, body_names, joint)
    if body.wrap_radius <= 0 or at is None:
        return None, None
    wrap_body, point, axis = at
    place = WrapPlacement(wrap_body, point - body_origin[wrap_body], axis,
                          root_moves or any(h.distal[wrap_body] for h in hinges))
    contact = wrapping(WrapCylinder(point, axis, body.wrap_radius, body.wrap_half_length,
                                    body.wrap_frequency),
                       cm.vert_rest, ~cm.vert_kinematic, cm.vert_mass, contact_cap, backend)
    return contact, place
