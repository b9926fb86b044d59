"""Per-step state and per-step inputs of the elastic layer (the ``mjData`` side).

:class:`State` is what an integrator changes; :class:`Control` is what the
outside world sets before each step (rest shapes of contracting muscles,
positions of vertices riding on bones, external forces). Neither holds
anything static: that is :class:`hybrid.elastic.model.CellModel`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .model import CellModel
from .rotation import polar_rotation_svd


@dataclasses.dataclass(eq=False)
class State:
    """Dynamic state. SI units.

    Attributes:
        time: simulated time, s.
        step: number of steps taken.
        vert_pos: ``(nvert, 3)`` positions, m.
        vert_vel: ``(nvert, 3)`` velocities, m/s.
        cell_rot: ``(3, 3, ncell)`` each cell's rotation Q of eq. (3) at the
            last force evaluation, component-major (``cell_rot[:, :, c]`` is
            cell c's matrix); the warm start of the next evaluation.
        vert_force: ``(nvert, 3)`` elastic (restoring) force on every vertex
            that acted during the last step, N (at its start for the explicit
            integrators, at its end for ``implicit``).
        kin_force: ``(nkin, 3)`` the same force on each kinematic vertex, N
            (``vert_force[model.kin_vert]``): the reaction a bone receives.
        anchor_force: ``(nanchor, 3)`` force of the tissue on each anchor's
            target over the last step, N (see :mod:`hybrid.elastic.anchors`).
        contact_force: ``(ncand, 3)`` force of the tissue on the integrator's
            contact obstacle over the last step, per candidate vertex, N.
        constraint_force: ``(nkin, 3)`` the part of ``kin_force`` that the
            projected constraints (volume, tissue contact) put on each
            kinematic vertex over the last step, N (None: no projection).
    """

    time: float
    step: int
    vert_pos: np.ndarray
    vert_vel: np.ndarray
    cell_rot: np.ndarray
    vert_force: np.ndarray
    kin_force: np.ndarray
    anchor_force: np.ndarray = None
    contact_force: np.ndarray = None
    constraint_force: np.ndarray = None

    def rotations(self) -> np.ndarray:
        """``(ncell, 3, 3)`` the cell rotations, one matrix per cell (a view)."""
        return np.transpose(self.cell_rot, (2, 0, 1))

    def copy(self) -> "State":
        return dataclasses.replace(
            self,
            vert_pos=self.vert_pos.copy(),
            vert_vel=self.vert_vel.copy(),
            cell_rot=self.cell_rot.copy(),
            vert_force=self.vert_force.copy(),
            kin_force=self.kin_force.copy(),
        )


@dataclasses.dataclass(eq=False)
class Control:
    """Inputs for the next step. SI units.

    Attributes:
        slot_rest: ``(nslot, 3)`` current rest shape of every cell, relative to
            its centroid, m (see :mod:`hybrid.elastic.restshape`).
        kin_pos: ``(nkin, 3)`` positions of the kinematic vertices at the end
            of the next step, m.
        kin_vel: ``(nkin, 3)`` their velocities, m/s.
        vert_force: ``(nvert, 3)`` external force on every vertex besides
            gravity, N (ignored on kinematic vertices).
        anchor_target: ``(nanchor, 3)`` anchor targets at the step's start, m.
        anchor_vel: ``(nanchor, 3)`` their velocity over the step, m/s (None:
            fixed targets). An integrator whose forces act at the step's end
            (or within it) moves the targets on with it.
        damping_vel: ``(nvert, 3)`` the velocity field the damping acts
            against, m/s: ``-alpha m (v - damping_vel)`` (None: 0, damping on
            the absolute velocity). The simulators set it to the rigid motion of
            each vertex's bone, so a limb moving rigidly loses no energy to it.
        after_step: ``callable(state)`` or None: run at the end of every step,
            after the kinematic vertices are set and before the volume
            projection (an implicit external force's velocity correction:
            :meth:`hybrid.muscles.MuscleSet.fibre_implicit`).
        rest_version: bump it (or call :meth:`rest_changed`) after changing
            ``slot_rest`` in place; the integrators reload rest shapes only
            when it changed. :class:`~hybrid.elastic.restshape.CellScaler`
            bumps it itself.
    """

    slot_rest: np.ndarray
    kin_pos: np.ndarray
    kin_vel: np.ndarray
    vert_force: np.ndarray
    anchor_target: np.ndarray = None
    anchor_vel: np.ndarray = None
    damping_vel: np.ndarray = None
    after_step: object = None
    rest_version: int = 0

    def rest_changed(self) -> None:
        """Declare that ``slot_rest`` was modified in place."""
        self.rest_version += 1


def make_state(model: CellModel, vert_pos: np.ndarray | None = None) -> State:
    """A state at rest, at ``vert_pos (nvert, 3)`` (default: the rest positions).

    Each cell's rotation is initialised exactly (SVD polar decomposition), so
    the warm-started iteration of the time step starts from the true answer.
    """
    pos = np.array(model.vert_rest if vert_pos is None else vert_pos, dtype=float)
    if pos.shape != (model.nvert, 3):
        raise ValueError(f"vert_pos must have shape ({model.nvert}, 3), got {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise ValueError("vert_pos contains non-finite values")
    xs = pos[model.slot_vert]
    cov = np.add.reduceat(xs[:, :, None] * model.slot_rest[:, None, :], model.cell_adr, axis=0)
    rot = polar_rotation_svd(cov) if model.ncell else np.zeros((0, 3, 3))
    rot = np.ascontiguousarray(np.transpose(rot, (1, 2, 0)))
    return State(
        time=0.0,
        step=0,
        vert_pos=pos,
        vert_vel=np.zeros_like(pos),
        cell_rot=rot,
        vert_force=np.zeros_like(pos),
        kin_force=np.zeros((model.nkin, 3)),
    )


def make_control(model: CellModel, state: State | None = None) -> Control:
    """Control holding the model's rest shapes, kinematic vertices where they are
    in ``state`` (or at rest) and at rest, and no external force."""
    src = model.vert_rest if state is None else state.vert_pos
    return Control(
        slot_rest=np.array(model.slot_rest),
        kin_pos=np.array(src[model.kin_vert]),
        kin_vel=np.zeros((model.nkin, 3)),
        vert_force=np.zeros((model.nvert, 3)),
    )
