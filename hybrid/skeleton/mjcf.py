"""The bones as an MJCF model, built with ``mujoco.MjSpec``.

A skeleton is a tree of :class:`BodyDef` (bone meshes, explicit inertia, and
the joint to the parent; no joint = welded). :func:`build_spec` turns it into
an ``MjSpec``: meshes are display-only geoms (``contype = conaffinity = 0``),
every body carries an explicit ``<inertial>`` (``inertiafromgeom`` is off), a
hinge is limited with its range in degrees in the file (``model.jnt_range`` is
radians). :func:`reduced` removes the joints a scene does not need, which welds
their bodies to their parents (MuJoCo then composes the inertia).

Body frames: every body's origin is its joint centre (world coordinates of
the phantom at the reference pose, ``qpos = 0``); meshes are given in world
coordinates and shifted into the body frame by the geom position.

Limit law: MuJoCo's soft constraint with ``solref = (timeconst, 1)`` and a
constant impedance ``solimp = (d, d, 0.001, 0.5, 2)``; the pure elastic
reference re-implements exactly this law (:mod:`hybrid.pure`).
"""

from __future__ import annotations

import dataclasses
import pathlib

import mujoco
import numpy as np

from .inertia import SegmentInertia

#: knee limit: time constant 5 ms (stiff: ~0.6 mrad past the limit under a
#: steady 50 N m, MUJOCO_NOTES), critically damped
LIMIT_TIMECONST = 0.005
LIMIT_DAMPRATIO = 1.0
#: constant constraint impedance of the limits
LIMIT_IMPEDANCE = 0.95


@dataclasses.dataclass(frozen=True)
class JointDef:
    """A limited hinge.

    Attributes:
        name: joint name.
        axis: ``(3,)`` world axis (positive rotation = positive angle).
        range_deg: ``(lo, hi)`` limits, degrees.
        damping: viscous joint damping, N m s/rad.
        opensim: the coordinate's name in OpenSim's models (Rajagopal 2016),
            for exported files; None: ``name``.
    """

    name: str
    axis: tuple
    range_deg: tuple
    damping: float = 0.0
    opensim: str | None = None


@dataclasses.dataclass(frozen=True)
class BodyDef:
    """One bone body. ``parent`` None means the world. ``joint`` None means welded."""

    name: str
    parent: str | None
    origin: tuple
    meshes: tuple
    inertia: SegmentInertia | None
    joint: JointDef | None = None
    rgba: tuple = (0.92, 0.88, 0.78, 1.0)


def build_spec(bodies: list[BodyDef], bone_meshes: dict, mesh_dir: str | None = None,
               model_name: str = "leg", gravity=(0.0, 0.0, -9.81), timestep: float = 1e-3,
               moving_root: bool = False) -> mujoco.MjSpec:
    """An ``MjSpec`` of the skeleton.

    Args:
        bodies: body definitions, parents before children.
        bone_meshes: bone name -> ``hybrid.anatomy.mesh.Mesh`` (world coordinates, m).
        mesh_dir: if given, meshes are referenced as ``<mesh_dir>/<bone>.stl``
            files (for a model file on disk); otherwise vertex data is inlined.
        moving_root: the bodies on the world are mocap bodies (placed by
            ``data.mocap_pos``/``mocap_quat``: a recorded pelvis, kinematic)
            rather than fixed.
    """
    spec = mujoco.MjSpec()
    spec.modelname = model_name
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.compiler.degree = True
    spec.option.gravity = np.asarray(gravity, float)
    spec.option.timestep = float(timestep)
    spec.visual.global_.offwidth = 1920
    spec.visual.global_.offheight = 1080
    if mesh_dir is not None:
        spec.meshdir = mesh_dir
    for name in sorted({m for b in bodies for m in b.meshes}):
        mesh = bone_meshes[name]
        if mesh_dir is None:
            spec.add_mesh(name=name, uservert=np.asarray(mesh.vertices, float).ravel(),
                          userface=np.asarray(mesh.faces, np.int32).ravel())
        else:
            spec.add_mesh(name=name, file=f"{name}.stl")
    made = {None: spec.worldbody}
    origins = {None: np.zeros(3)}
    for b in bodies:
        if b.parent not in made:
            raise ValueError(f"body {b.name!r}: parent {b.parent!r} must come before it")
        origin = np.asarray(b.origin, float)
        body = made[b.parent].add_body(name=b.name, pos=origin - origins[b.parent],
                                       mocap=moving_root and b.parent is None)
        if b.inertia is not None:
            body.mass = b.inertia.mass
            body.ipos = b.inertia.com - origin
            body.fullinertia = b.inertia.inertia[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
            body.explicitinertial = True
        else:
            # a welded, massless body (e.g. the fixed hip bone): a token inertia
            body.mass = 1e-6
            body.inertia = [1e-9, 1e-9, 1e-9]
            body.explicitinertial = True
        if b.joint is not None:
            j = b.joint
            body.add_joint(name=j.name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(j.axis),
                           pos=[0, 0, 0], range=list(j.range_deg),
                           limited=mujoco.mjtLimited.mjLIMITED_TRUE, damping=j.damping,
                           solref_limit=[LIMIT_TIMECONST, LIMIT_DAMPRATIO],
                           solimp_limit=[LIMIT_IMPEDANCE, LIMIT_IMPEDANCE, 0.001, 0.5, 2.0])
        for m in b.meshes:
            body.add_geom(name=f"{b.name}_{m}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=m,
                          pos=-origin, contype=0, conaffinity=0, rgba=list(b.rgba),
                          group=1)
        made[b.name] = body
        origins[b.name] = origin
    return spec


def reduced(spec: mujoco.MjSpec, keep_joints) -> mujoco.MjSpec:
    """A copy of ``spec`` without the joints not in ``keep_joints`` (their bodies
    become welded to their parents)."""
    out = spec.copy()
    keep = set(keep_joints)
    unknown = keep - {j.name for j in out.joints}
    if unknown:
        raise ValueError(f"unknown joints {sorted(unknown)}; the model has "
                         f"{sorted(j.name for j in out.joints)}")
    for j in list(out.joints):
        if j.name not in keep:
            out.delete(j)
    return out


def write_model(spec: mujoco.MjSpec, path) -> pathlib.Path:
    """Write the MJCF file (meshes inline, so the file stands alone)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(spec.to_xml())
    return path
