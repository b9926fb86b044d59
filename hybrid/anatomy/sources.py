"""Where a scene's anatomy comes from: one registry, :data:`SOURCES`.

A source (``[anatomy] source`` in a scene) gives what the builders (:mod:`hybrid.build`) need of
an anatomy and nothing about any other: its tissue table and tissue model
(from slice images), its landmarks (joint centres) and joint axes, the
joints its skeleton has with their default ranges, and the skeleton itself
(bodies, which bone rides on which body, the segment each free vertex moves
with, the inertia split between bones and soft tissue). The builders ask
the source; it never branches on the source's name.

* ``phantom``: the drawn leg (:mod:`hybrid.anatomy.phantom`);
* ``myoleg``: MyoLeg's bones and paths in it (:mod:`hybrid.anatomy.myoleg`,
  the shipped scenes' default);
* ``single_muscle``: two rods and one muscle on one hinge
  (:mod:`hybrid.anatomy.synthetic`).

The leg's sources share :class:`LegSource` (hip, knee, ankle; thigh, shank
and foot segments, de Leva inertia); ``single_muscle`` is
:class:`SingleMuscleSource`. A new source is a subclass of
:class:`AnatomySource` added to :data:`SOURCES`.
"""

from __future__ import annotations

import abc
import dataclasses

import numpy as np

from .build import BuildSettings, build_tissues
from .table import TissueTable, load_table
from .tissue import TissueModel
from .volume import load_volume


@dataclasses.dataclass(frozen=True)
class Skeleton:
    """A source's skeleton for one scene: ``body_defs``
    (:class:`hybrid.skeleton.BodyDef`), ``body_of_bone`` (bone name -> body
    name), ``frame_body`` (``(nvert,)`` the body name each vertex's damping
    and segment follow) and ``info`` (masses for the record)."""

    body_defs: list
    body_of_bone: dict
    frame_body: np.ndarray
    info: dict


class AnatomySource(abc.ABC):
    """What a scene's anatomy gives the builders (module docstring)."""

    #: joint name -> default range, degrees (the joints the skeleton can move)
    joints: dict
    #: the joint a scene moves when it has no ``[joints]``, and the default of
    #: ``[body] wrap_joint`` and ``[materials] contact_capsule_joint``
    main_joint: str
    #: joint name -> its OpenSim coordinate (a motion file's column, :mod:`hybrid.motion`)
    coordinates: dict
    #: landmark name -> ``(x, y, z)`` m
    landmarks: dict
    #: joint name -> world axis, or None for the skeleton's own
    axes: dict | None = None
    #: the root's coordinates in a motion file: name -> ``(kind, axis)``, in
    #: the order they apply (:class:`hybrid.motion.RootMotion`); empty: the
    #: root stays where it is
    root_coordinates: dict = {}
    #: motion convention -> the root body's origin in the moving frame the
    #: root coordinates place (m)
    root_offset: dict = {}

    def paths(self) -> tuple:
        """The shipped files it reads (label volume, tissue table), or ``()``
        for an anatomy made in code."""
        return ()

    @abc.abstractmethod
    def table(self) -> TissueTable:
        """The tissue table (nothing built)."""

    @abc.abstractmethod
    def slices(self) -> tuple:
        """``(LabelVolume, TissueTable)``: the slice images and their table."""

    def tissues(self, settings: BuildSettings) -> TissueModel:
        """The tissue model built from the slices at ``settings``."""
        return build_tissues(*self.slices(), settings)

    def surfaces(self, settings) -> dict:
        """The smooth render surfaces of the slices at ``settings``
        (:func:`hybrid.anatomy.render_surfaces.extract`)."""
        from .render_surfaces import extract
        return extract(*self.slices(), settings)

    def joint_landmark(self, joint: str) -> tuple:
        """The centre ``(x, y, z)`` (m) of ``joint``."""
        return self.landmarks[joint]

    def render_bones(self) -> dict | None:
        """``{bone: (vertices (n, 3) m, faces (f, 3))}``: the bones as the
        anatomy's own meshes, for drawing (the physics keeps the ones sliced
        from the labels), or None: draw those."""
        return None

    @abc.abstractmethod
    def skeleton(self, tm: TissueModel, vert_rest: np.ndarray, free: np.ndarray,
                 vert_mass: np.ndarray, joints: list, body) -> Skeleton:
        """The skeleton for a scene: ``vert_rest``/``vert_mass`` the cell
        model's vertices, ``free`` the free ones (whose mass the bones give
        up), ``joints`` the scene's ``[(name, JointSettings)]``, ``body`` its
        ``[body]`` settings."""


class LegSource(AnatomySource):
    """A lower limb: hip, knee and ankle hinges; thigh, shank and foot."""

    def __init__(self, stem: str, landmarks: dict, axes: dict | None = None):
        from ..skeleton.leg import (JOINT_COORDINATES, JOINT_RANGES_DEG, MAIN_JOINT,
                                    ROOT_COORDINATES, ROOT_IN_PELVIS)
        self.stem = stem
        self.landmarks = landmarks
        self.axes = axes
        self.joints = dict(JOINT_RANGES_DEG)
        self.main_joint = MAIN_JOINT
        self.coordinates = dict(JOINT_COORDINATES)
        self.root_coordinates = dict(ROOT_COORDINATES)
        self.root_offset = dict(ROOT_IN_PELVIS)
        self._render_bones = None  # render_bones' meshes, read on first use

    def paths(self):
        """The shipped label volume and tissue table (:mod:`hybrid.data`)."""
        from .phantom import shipped_paths
        return shipped_paths(self.stem)

    def table(self) -> TissueTable:
        return load_table(self.paths()[1])

    def slices(self) -> tuple:
        vol, tab = self.paths()
        return load_volume(vol), load_table(tab)

    def render_bones(self) -> dict | None:
        """The shipped ``STEM_bones.h5`` where there is one (the MyoLeg-based
        phantom: MyoLeg's meshes, the whole foot;
        :func:`hybrid.anatomy.myoleg.save_bone_meshes`)."""
        from .. import data
        name = f"{self.stem}_bones.h5"
        if name not in data.FILES:
            return None
        if self._render_bones is None:  # read once a process
            from .myoleg import load_bone_meshes
            self._render_bones = load_bone_meshes(data.path(name))
        return self._render_bones

    def skeleton(self, tm, vert_rest, free, vert_mass, joints, body) -> Skeleton:
        from ..skeleton import BONE_BODY, SEGMENT_BODY, leg_bodies, segment_of
        from ..skeleton.leg import SEGMENTS
        seg = segment_of(vert_rest[free, 2], self.landmarks)
        frame_body = np.array(SEGMENT_BODY)[segment_of(vert_rest[:, 2], self.landmarks)]
        mass, pos = vert_mass[free], vert_rest[free]
        soft_mass = np.array([mass[seg == s].sum() for s in range(len(SEGMENTS))])
        soft_com = np.array([mass[seg == s] @ pos[seg == s] / max(soft_mass[s], 1e-12)
                             for s in range(len(SEGMENTS))])
        body_defs, seg_info = leg_bodies(tm.bone_meshes, body.mass_kg,
                                         {n: (j.range_deg, j.damping) for n, j in joints},
                                         soft_mass, soft_com, self.landmarks, self.axes)
        info = {"segments_kg": {k: v.mass for k, v in seg_info["segments"].items()},
                "bone_bodies_kg": {k: v.mass for k, v in seg_info["bones"].items()},
                "soft_tissue_kg": dict(zip(SEGMENTS, soft_mass.tolist()))}
        return Skeleton(body_defs, BONE_BODY, frame_body, info)


class SingleMuscleSource(AnatomySource):
    """Two rods on one hinge and one muscle across it (:mod:`.synthetic`)."""

    def __init__(self):
        from ..skeleton.leg import JOINT_COORDINATES, JOINT_RANGES_DEG, MAIN_JOINT
        from .synthetic import LANDMARKS
        self.landmarks = LANDMARKS
        # the one hinge, named as the leg's main joint, with its range
        self.main_joint = MAIN_JOINT
        self.joints = {MAIN_JOINT: JOINT_RANGES_DEG[MAIN_JOINT]}
        self.coordinates = {MAIN_JOINT: JOINT_COORDINATES[MAIN_JOINT]}

    def table(self) -> TissueTable:
        from .synthetic import single_muscle_volume
        return single_muscle_volume()[1]

    def slices(self) -> tuple:
        from .synthetic import single_muscle_volume
        return single_muscle_volume()

    def joint_landmark(self, joint: str) -> tuple:
        return self.landmarks["hinge"]

    def skeleton(self, tm, vert_rest, free, vert_mass, joints, body) -> Skeleton:
        from ..skeleton import BodyDef, JointDef, SegmentInertia
        from ..skeleton.inertia import split_mass
        from .synthetic import LOWER_LENGTH, LOWER_MASS
        hp = np.asarray(self.landmarks["hinge"], float)
        lower = free[vert_rest[free, 2] < hp[2]]
        frame_body = np.where(vert_rest[:, 2] < hp[2], "lower", "upper")
        seg = SegmentInertia(LOWER_MASS, hp - [0, 0, LOWER_LENGTH / 2],
                             np.diag([1, 1, 0.05]) * LOWER_MASS * LOWER_LENGTH**2 / 12)
        soft = vert_mass[lower].sum()
        com = vert_mass[lower] @ vert_rest[lower] / max(soft, 1e-12)
        (name, j), = joints  # the model has one hinge
        body_defs = [BodyDef("upper", None, tuple(hp), ("upper",), None),
                     BodyDef("lower", "upper", tuple(hp), ("lower",), split_mass(seg, soft, com),
                             JointDef(name, (-1.0, 0.0, 0.0), tuple(j.range_deg), j.damping))]
        return Skeleton(body_defs, {"upper": "upper", "lower": "lower"}, frame_body, {})


def _phantom() -> AnatomySource:
    from .phantom import LANDMARKS
    return LegSource("phantom", LANDMARKS)


def _myoleg() -> AnatomySource:
    from .myoleg import AXES, LANDMARKS
    return LegSource("myoleg", LANDMARKS, AXES)


#: the registry: source name (``[anatomy] source``) -> what makes it
SOURCES = {"phantom": _phantom, "myoleg": _myoleg, "single_muscle": SingleMuscleSource}
_MADE: dict = {}


def source(name: str) -> AnatomySource:
    """The registered source ``name`` (made once per process)."""
    if name not in SOURCES:
        raise ValueError(f"unknown anatomy source {name!r}; the sources: {', '.join(SOURCES)}")
    if name not in _MADE:
        _MADE[name] = SOURCES[name]()
    return _MADE[name]
