"""A volume stage and its contacts' sweeps in one call (compiled with numba;
:mod:`hybrid.elastic.kernels`)."""

from __future__ import annotations

import numpy as np

from .contacts import _project_contacts
from .fields import _project_fields
from .bundles import FieldGrids, FieldPairs
from .jit import jit
from .volume import _project_volumes


def _sweep_triangles(pos, inv_mass, args, impulse):
    """One :func:`_project_contacts` sweep of a tissue contact's ``args``
    (:meth:`hybrid.elastic.contact.TissueContact.kernel_args`), its ``stat``
    reset first as each of the contact's own sweeps has it."""
    pairs, law, count, scratch, stat = args
    stat[0] = 0.0
    stat[1] = -np.inf
    _project_contacts(pos, inv_mass, pairs, law, count, scratch, impulse, stat)


def _sweep_fields(pos, inv_mass, args, impulse):
    """One :func:`_project_fields` sweep of a bone contact's ``args``
    (:meth:`hybrid.elastic.contact.FieldContact.kernel_args`), ``stat`` reset."""
    pairs, grids, pose, compliance, lam, count, scratch, reaction, stat = args
    stat[0] = 0.0
    stat[1] = -np.inf
    _project_fields(pos, inv_mass, pairs, grids, pose, compliance, lam, count, scratch, impulse,
                    reaction, stat)


def _project_stage(pos, inv_mass, model, sweep, sweeps, impulse, triangles, fields,
                   triangles_first):
    """A volume stage's ``sweeps`` with the contacts swept after each, in one
    call (what :meth:`hybrid.elastic.volume.VolumeConstraint.project` does
    call by call otherwise, the same operations in the same order, so the same
    numbers): per sweep one :func:`_project_volumes` sweep of the cells
    (``model``, ``sweep``: its :class:`~.bundles.CellArrays` and
    :class:`~.bundles.VolumeCells`), then
    the tissue contact's (``triangles``) and the bone contact's (``fields``)
    sweep, in that order or, ``triangles_first`` false, the other (a contact
    with no pairs changes nothing)."""
    for _ in range(sweeps):
        _project_volumes(pos, inv_mass, model, sweep, 1, impulse)
        if triangles_first:
            _sweep_triangles(pos, inv_mass, triangles, impulse)
            _sweep_fields(pos, inv_mass, fields, impulse)
        else:
            _sweep_fields(pos, inv_mass, fields, impulse)
            _sweep_triangles(pos, inv_mass, triangles, impulse)


def idle_triangle_args():
    """:meth:`~hybrid.elastic.contact.TissueContact.kernel_args` of no pairs
    (for :func:`project_stage` where a stage has no tissue contact; made once:
    nothing reads or writes them but the kernel's reset of their counts)."""
    return _IDLE_TRIANGLES


def idle_field_args():
    """:meth:`~hybrid.elastic.contact.FieldContact.kernel_args` of no pairs (made once)."""
    return _IDLE_FIELDS


_IDLE_TRIANGLES = ((np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3), np.int64)),
                   (0.0, 0.0, 0.0, 0.0, 0.0), np.zeros(0, np.int64), np.zeros((0, 8)),
                   np.zeros(2))


_IDLE_FIELDS = (tuple(FieldPairs(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0),
                           np.zeros((0, 3)), np.zeros(0))),
                tuple(FieldGrids(np.zeros(0), np.zeros((0, 4)), np.zeros((0, 3), np.int64),
                           np.zeros(0, np.int64), np.zeros(0))),
                np.zeros((0, 4, 3)), 0.0, np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 4)),
                np.zeros((0, 3)), np.zeros(2))


# compiled (None without numba); a callee before its callers
_sweep_triangles = jit(_sweep_triangles)
_sweep_fields = jit(_sweep_fields)
project_stage = jit(_project_stage)
