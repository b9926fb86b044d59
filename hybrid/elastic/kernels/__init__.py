"""The time step's hot loops compiled (numba), one module a topic:

=================  ==========================================================
:mod:`.cells`      eq. (3) over cells: forces, slot forces, the step check
:mod:`.bodies`     points on rigid bodies, per-body resultants, anchors, the
                   wrapping cylinder's penalty
:mod:`.linalg`     the implicit integrator's factorised solve
:mod:`.multirate`  the whole multirate symplectic step
:mod:`.volume`     the volume constraint's sweeps
:mod:`.contacts`   tissue against tissue: broad phase, pair lists, sweeps
:mod:`.fields`     the bones as obstacles: distance fields, pair lists, sweeps
:mod:`.stage`      a volume stage and its contacts' sweeps in one call
:mod:`.jit`        the one place numba is set up (also for the muscles' kernels)
=================  ==========================================================

Every compiled name is here too (``kernels.project_stage``); it is None
where numba is not installed (the numpy backend runs instead).

:class:`~hybrid.elastic.forces.ForceEvaluator` has two backends that compute
the same thing:

* ``numpy`` -- the reference: two fixed sparse products and the rotation
  refinement as long vector operations over ``(3, 3, ncell)`` arrays
  (:mod:`hybrid.elastic.forces`, :mod:`hybrid.elastic.rotation`). Its cost
  has a floor of some hundred numpy calls per evaluation, whatever the
  model's size: ~0.1 ms for the knee's 154 stiff cells, which a multirate
  step evaluates six times per millisecond.
* ``numba`` -- this module: per cell, the centroid, ``A = sum_i r_i R0_i^T``,
  the same safeguarded Newton iteration for ``Q`` (scalar 3x3 arithmetic,
  the same formulas as :func:`hybrid.elastic.rotation._newton_step_t`), the
  forces ``k (Q R0_i - r_i)`` and the volume term, in one pass
  (:func:`cell_forces`); :func:`cylinder_forces` is
  :class:`~hybrid.elastic.contact.CylinderContact`'s penalty, and
  :func:`multirate_step` the whole step of
  :class:`~hybrid.elastic.integrators.MultirateSymplectic`. Results agree
  with the numpy backend to round-off (summation order differs;
  tests/test_multirate.py compares forces, contact, trajectories and
  reactions); each is deterministic (no fastmath, no threads).

numba is a dependency because this is what lets an explicit step of the knee
run at about real time on one core; it compiles on first use
(a few seconds) and caches the machine code beside these files. Where numba is
missing, ``backend = "auto"`` falls back to numpy.
"""

from __future__ import annotations

from .bodies import (add_rows, axial_moments, body_motion, body_resultants, body_resultants_rows,
                     com_torques, cylinder_forces, rigid_points, rigid_velocities, set_rows)
from .cells import (cell_forces, local_quads, local_triangles, signed_volumes, slot_forces,
                    worst_step_ratio2)
from .contacts import (moved_beyond, near_among, near_contacts, penetration, project_contacts,
                       slab_allowance)
from .fields import (field_cut, field_gaps, field_list_holds, pose_ahead, project_fields,
                     surface_distances, winding_numbers)
from .jit import available
from .linalg import lu_solve
from .multirate import multirate_step
from .stage import idle_field_args, idle_triangle_args, project_stage
from .volume import apply_impulse, project_volumes

BACKENDS = ("auto", "numpy", "numba")


def resolve_backend(name: str) -> str:
    """``"numpy"`` or ``"numba"`` for a backend setting (``auto``: numba if installed)."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    if name == "auto":
        return "numba" if available() else "numpy"
    if name == "numba" and not available():
        raise ValueError("backend 'numba' needs the numba package: pip install numba, or use "
                         "backend = 'numpy'")
    return name


__all__ = ["BACKENDS", "add_rows", "apply_impulse", "available", "axial_moments", "body_motion",
           "body_resultants", "body_resultants_rows", "cell_forces", "com_torques",
           "cylinder_forces", "field_cut", "field_gaps", "field_list_holds", "idle_field_args",
           "idle_triangle_args", "local_quads", "local_triangles", "lu_solve", "moved_beyond",
           "multirate_step", "near_among", "near_contacts", "penetration", "pose_ahead",
           "project_contacts", "project_fields", "project_stage", "project_volumes",
           "resolve_backend", "rigid_points", "rigid_velocities", "set_rows", "signed_volumes",
           "slab_allowance", "slot_forces", "surface_distances", "winding_numbers",
           "worst_step_ratio2"]
