"""The bundles of arrays the compiled kernels take, so that no kernel takes a
long row of positional arrays. Each is named here (a ``typing.NamedTuple``:
its fields, their order and meaning); a kernel unpacks it by position
(``pos, vel, rot, cov, force = st``), and callers pass it as a plain tuple
(``tuple(StepState(...))``): numba dispatches a plain tuple in half the time
of a named one (about 2 against 4 us a call, measured here), which over the
~30 kernel calls of a step is 5 % of it. A bundle of a model's static
arrays is built once; one of a step's inputs, each call."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class CellArrays(NamedTuple):
    """A cell model's layout and materials (:class:`hybrid.elastic.CellModel`):
    each cell's slots ``cell_adr[c]:cell_adr[c] + cell_nvert[c]`` of
    ``slot_vert``, its stiffness, its paired boundary triangles
    (``quad_local`` rows ``quad_adr[c]:quad_adr[c+1]``, slot-local vertex
    numbers), its volume stiffness and rest volume."""

    slot_vert: np.ndarray
    cell_adr: np.ndarray
    cell_nvert: np.ndarray
    cell_k: np.ndarray
    quad_local: np.ndarray
    quad_adr: np.ndarray
    cell_kvol: np.ndarray
    cell_v0: np.ndarray


def cell_arrays(model, quads) -> CellArrays:
    """The :class:`CellArrays` of ``model`` (``quads``: its ``(quad_local,
    quad_adr)``, :func:`hybrid.elastic.kernels.cells.local_quads`)."""
    return CellArrays(model.slot_vert, model.cell_adr, model.cell_nvert, model.cell_k,
                      quads[0], quads[1], model.cell_kvol, model.cell_volume)


class StepState(NamedTuple):
    """What a step changes in place: ``pos``/``vel (nvert, 3)``, ``rot``/``cov
    (3, 3, ncell)``, and ``force (nvert, 3)`` the step's force per vertex."""

    pos: np.ndarray
    vel: np.ndarray
    rot: np.ndarray
    cov: np.ndarray
    force: np.ndarray


class StepInputs(NamedTuple):
    """A step's inputs: ``inv_mass (nvert,)``, ``gravity (nvert, 3)`` m/s^2,
    ``ext_force (nvert, 3)`` N, ``damping`` 1/s against ``damping_vel (nvert,
    3)``, the step ``h`` s, the rotation ``iterations``, the rest shapes
    ``slot_rest (nslot, 3)``, the kinematic vertices' end positions and
    velocities ``kin_end``/``kin_vel (nkin, 3)`` and the anchors' targets and
    their velocities ``target``/``tvel (nanchor, 3)``."""

    inv_mass: np.ndarray
    gravity: np.ndarray
    ext_force: np.ndarray
    damping: float
    damping_vel: np.ndarray
    h: float
    iterations: int
    slot_rest: np.ndarray
    kin_end: np.ndarray
    kin_vel: np.ndarray
    target: np.ndarray
    tvel: np.ndarray


class MultirateParts(NamedTuple):
    """The multirate step's partition: ``substeps`` stiff substeps a step, the
    soft and stiff cells' ids, the stiff part's vertices, the vertices that
    only drift, the stiff part's kinematic vertices ``kin`` and their rows
    ``kin_row`` in the step's ``kin_end``/``kin_vel``."""

    substeps: int
    soft_cells: np.ndarray
    stiff_cells: np.ndarray
    stiff_verts: np.ndarray
    drift_verts: np.ndarray
    kin: np.ndarray
    kin_row: np.ndarray


class AnchorSplit(NamedTuple):
    """The anchors, soft (``s*``) and stiff (``f*``): each part's anchor ids
    (rows of the targets), its groups in CSR (``adr``/``vert``) and their
    stiffness ``k`` N/m."""

    s_ids: np.ndarray
    s_adr: np.ndarray
    s_vert: np.ndarray
    s_k: np.ndarray
    f_ids: np.ndarray
    f_adr: np.ndarray
    f_vert: np.ndarray
    f_k: np.ndarray


class CylinderSplit(NamedTuple):
    """The wrapping cylinder's candidates, soft (``s*``) and stiff (``f*``):
    their rows in the reaction, vertices and stiffness; the cylinder's
    ``point``, unit ``axis``, ``radius`` and ``half`` length, m."""

    s_ids: np.ndarray
    s_verts: np.ndarray
    s_k: np.ndarray
    f_ids: np.ndarray
    f_verts: np.ndarray
    f_k: np.ndarray
    point: np.ndarray
    axis: np.ndarray
    radius: float
    half: float


class VolumeCells(NamedTuple):
    """The cells a volume sweep projects, in order, with their rest volumes
    ``v0`` m^3, the relative ``tol`` within which a cell is left as it is,
    the over-relaxation ``omega`` and the relative error ``relax_below``
    under which it applies."""

    cells: np.ndarray
    v0: np.ndarray
    tol: float
    omega: float
    relax_below: float


class TrianglePairs(NamedTuple):
    """The tissue contact's pairs (:class:`hybrid.elastic.contact.TissueContact`):
    each pair's vertex ``v`` and triangle ``t`` (a row of ``tris (ntri, 3)``)."""

    v: np.ndarray
    t: np.ndarray
    tris: np.ndarray


class ContactLaw(NamedTuple):
    """How the tissue contact keeps a vertex off a triangle: ``distance`` and
    ``depth`` m (the band it acts in), the face's tolerance on the barycentric
    weights ``face_tol``, the most a step opens ``max_push`` m and the XPBD
    ``compliance`` (``1 / (k h^2)`` per unit inverse mass)."""

    distance: float
    depth: float
    face_tol: float
    max_push: float
    compliance: float


class FieldGrids(NamedTuple):
    """Distance fields on grids, one after another (:class:`hybrid.elastic.contact.FieldContact`):
    ``values`` all fields' samples flat (field ``f`` from ``offset[f]``, its
    ``shape[f]``), ``grid (nfield, 4)`` each one's origin and spacing, m,
    ``slope (nfield,)`` the bound on each one's gradient."""

    values: np.ndarray
    grid: np.ndarray
    shape: np.ndarray
    offset: np.ndarray
    slope: np.ndarray


class FieldPairs(NamedTuple):
    """Vertex-field pairs: each one's vertex, field and keeping distance (m),
    and its last reading of the field (``ref_y (npair, 3)`` where, in the
    field's frame; ``ref_phi`` what, NaN: none)."""

    v: np.ndarray
    f: np.ndarray
    d: np.ndarray
    ref_y: np.ndarray
    ref_phi: np.ndarray


class FieldCandidates(NamedTuple):
    """The bone contact's candidates and how a list is made of them: ``verts
    (ncand,)``, ``free``/``keep (ncand, nfield)`` whether each pair counts and
    its keeping distance, each field's ``clearance`` outside its grid, the
    projection's ``slack`` and the list's ``margin``, m."""

    verts: np.ndarray
    free: np.ndarray
    keep: np.ndarray
    clearance: np.ndarray
    slack: float
    margin: float
