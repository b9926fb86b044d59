"""The static side of a scene: :class:`SceneModel`."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..anatomy import TissueModel
from ..elastic import CellModel
from ..muscles import MuscleSet
from ..scene import Scene
from .contacts import WrapPlacement
from .joints import Hinge
from .points import BodyPoints


@dataclasses.dataclass(frozen=True, eq=False)
class SceneModel:
    """Everything about a scene that does not change during a run, built by
    :func:`hybrid.build.assemble`; the simulators build nothing of it.

    A model's components keep their own working memory between steps (the
    integrator's warm start, the contacts' multipliers and pair lists, the
    muscles' activation and fibre state): that is part of the simulator's
    :class:`~hybrid.simstate.SimState`, so one model serves one simulator
    (a second simulator built on it is refused; build another model).

    Attributes:
        scene: the scene settings.
        tissue: the tissue model it was built from.
        cell: the elastic layer's model.
        vert_index / cell_index: ``(nvert,)`` / ``(ncell,)`` tissue-model index of
            each cell-model vertex / cell.
        body_names: ``(nbody,)`` bodies in MJCF order (parents first).
        body_defs: the skeleton (see :mod:`hybrid.skeleton.mjcf`).
        body_origin: ``(nbody, 3)`` body frame origins at the reference pose, m.
        vert_body: ``(nvert,)`` body index of each riding (kinematic) vertex, -1 free.
        vert_local: ``(nvert, 3)`` riding vertices in their body's frame, m.
        vert_frame_body: ``(nvert,)`` the body whose rigid motion a vertex's
            tissue damping is relative to (riding: its body; free: its
            segment's, by height).
        hinges: the moving joints, parents first (``first_joint``: the first,
            the one that single-joint reports and a simulator's ``angle`` mean).
        muscles: the muscles (may be empty).
        pins: pinned muscle ends (:mod:`hybrid.muscles.pins`) or None.
        cell_kind: ``(ncell,)`` "muscle" or "fat".
        points: the points on bodies (:class:`~hybrid.build.points.BodyPoints`).
        vert_joint: ``(njoint, nvert)`` the vertices riding on each joint's bodies.
        tissue_contact: the skin kept off the skin, or None.
        bone_contact: the fat kept off the bones, or None; field_body:
            ``(nfield,)`` the body of each of its fields, or None.
        wrapping: the condyles' cylinder contact, or None; wrap: where it
            sits (:class:`~hybrid.build.contacts.WrapPlacement`), or None.
        integrator: the elastic integrator with its volume constraint,
            partition and the contacts it projects.
        fat_slot_forces: the fat's cell forces on the joints' bodies (the
            frames' fat torque).
        info: build figures for the record (moduli, masses, step limits).
        root: the root body's prescribed motion (:class:`hybrid.motion.RootMotion`:
            a recorded motion's pelvis), or None: the root is fixed.
    """

    scene: Scene
    tissue: TissueModel
    cell: CellModel
    vert_index: np.ndarray
    cell_index: np.ndarray
    body_names: list
    body_defs: list
    body_origin: np.ndarray
    vert_body: np.ndarray
    vert_local: np.ndarray
    vert_frame_body: np.ndarray
    hinges: list
    muscles: MuscleSet
    pins: object
    cell_kind: np.ndarray
    points: BodyPoints
    vert_joint: np.ndarray
    tissue_contact: object
    bone_contact: object
    field_body: np.ndarray | None
    wrapping: object
    wrap: WrapPlacement | None
    integrator: object
    fat_slot_forces: object
    info: dict
    root: object = None

    @property
    def first_joint(self) -> Hinge:
        """The scene's first moving joint."""
        return self.hinges[0]

    @property
    def joint_names(self) -> list:
        return [h.name for h in self.hinges]
