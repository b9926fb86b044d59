"""The scene's moving joints: prescribed angles, hinges with what they move,
the coupled motions on them, and the bodies the muscles attach to."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..skeleton import combine


class KinematicDrive:
    """A prescribed hinge angle: piecewise linear through ``(t s, angle deg)`` points."""

    def __init__(self, points_deg):
        pts = np.asarray(points_deg, float).reshape(-1, 2)
        self.t = pts[:, 0]
        self.q = np.radians(pts[:, 1])

    def angle(self, t: float) -> float:
        return float(np.interp(t, self.t, self.q))

    def velocity(self, t: float) -> float:
        if len(self.t) < 2 or t < self.t[0] or t >= self.t[-1]:
            return 0.0
        i = int(np.searchsorted(self.t, t, side="right")) - 1
        return float((self.q[i + 1] - self.q[i]) / (self.t[i + 1] - self.t[i]))


@dataclasses.dataclass(frozen=True, eq=False)
class Hinge:
    """One moving hinge of a scene. World frame at the reference pose (q = 0).

    Attributes:
        name: the joint's name. body: index of the body it moves (its child);
            parent: of that body's parent.
        point: ``(3,)`` a point on the axis, m. axis: ``(3,)`` unit axis.
        range_rad: ``(2,)`` limits. damping: N m s/rad.
        initial: rad, the angle at t = 0 (the drive's, when driven).
        drive: the prescribed angle (:class:`KinematicDrive`), or None (dynamic).
        torque: ``((t s, N m), ...)`` an external torque's points (empty: none).
        distal: ``(nbody,)`` bool, bodies the hinge moves (its body and below).
        opensim: the OpenSim coordinate's name (exports).
        mass: kg, com: ``(3,)`` m, inertia_axis: kg m^2 about the axis — of
            the distal bodies together, at the reference pose.
    """

    name: str
    body: int
    parent: int
    point: np.ndarray
    axis: np.ndarray
    range_rad: np.ndarray
    damping: float
    initial: float
    drive: KinematicDrive | None
    torque: tuple
    distal: np.ndarray
    opensim: str
    mass: float
    com: np.ndarray
    inertia_axis: float


def coupled_motions(table, body_defs: list, hinges: list, body_of_bone: dict, bidx: dict):
    """``(names, [(body, joint, angles (rad), affine), ...])``: the table's
    coupled motions for :class:`~hybrid.muscles.motions.MovingPoints`, each
    joint as its index among the moving ``hinges`` (-1: a skeleton joint the
    scene welds). ValueError for a joint the skeleton does not have."""
    joints = {d.joint.name for d in body_defs if d.joint is not None}
    moving = [h.name for h in hinges]
    names, out = [], []
    for name, m in table.coupled_motions.items():
        if m.joint not in joints:
            raise ValueError(f"tissue table: coupled_motions {name}: joint {m.joint!r} is not "
                             f"the skeleton's (joints: {', '.join(sorted(joints))})")
        names.append(name)
        out.append((bidx[body_of_bone[m.bone]], moving.index(m.joint) if m.joint in moving else -1,
                    np.radians(m.angles_deg), np.asarray(m.affine, float)))
    return names, out


def hinges(body_defs: list, settings: dict, drives: dict | None = None) -> list[Hinge]:
    """The moving joints (``settings``: name -> :class:`~hybrid.scene.JointSettings`),
    in the skeleton's order, each with the bodies below it; ``drives``: joint
    -> a drive that replaces the settings' (a recorded motion's,
    :class:`hybrid.motion.MotionDrive`)."""
    names = [d.name for d in body_defs]
    out = []
    for i, d in enumerate(body_defs):
        if d.joint is None or d.joint.name not in settings:
            continue
        distal = np.zeros(len(body_defs), bool)
        for k, e in enumerate(body_defs):
            distal[k] = k == i or (e.parent is not None and distal[names.index(e.parent)])
        whole = combine([e.inertia for e, dd in zip(body_defs, distal)
                         if dd and e.inertia is not None])
        j, js = d.joint, settings[d.joint.name]
        axis = np.asarray(j.axis, float) / np.linalg.norm(j.axis)
        point = np.asarray(d.origin, float)
        drive = ((drives or {}).get(j.name) or
                 (KinematicDrive(js.drive_deg) if js.drive == "kinematic" else None))
        out.append(Hinge(name=j.name, body=i, parent=names.index(d.parent), point=point,
                         axis=axis, range_rad=np.radians(j.range_deg), damping=j.damping,
                         initial=drive.angle(0.0) if drive else float(np.radians(js.initial_deg)),
                         drive=drive, torque=tuple(js.torque), distal=distal,
                         opensim=j.opensim or j.name,
                         mass=whole.mass, com=whole.com,
                         inertia_axis=whole.about_axis(point, axis)))
    return out


def muscle_bodies(table, chosen, body_of_bone: dict, bidx: dict) -> np.ndarray:
    """``(nmuscle, 2)`` body index of each muscle's origin and insertion bone
    (its tendons' last ones where it has tendons; -1 where the table names none)."""
    out = np.full((len(chosen), 2), -1, np.int64)
    for i, name in enumerate(chosen):
        t = table.get(name)
        for k, bone in enumerate((t.origin_attachment, t.attachment)):
            if bone and body_of_bone.get(bone) in bidx:
                out[i, k] = bidx[body_of_bone[bone]]
    return out


