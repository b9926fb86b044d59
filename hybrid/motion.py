"""Recorded motion as the drive: an OpenSim Storage file's coordinates.

:func:`read_motion` reads a ``.mot``/``.sto`` (inverse kinematics' output:
a ``time`` column and one per coordinate, in degrees where its header says
``inDegrees=yes``, else radians, as OpenSim reads it) or a ``.csv`` (degrees,
this project's unit at the user's side). Its coordinates drive the joints
whose OpenSim names they are (:attr:`hybrid.anatomy.sources.AnatomySource.coordinates`:
``hip_flexion_r``, ``knee_angle_r``, ``ankle_angle_r`` on the leg);
columns that name no joint of the anatomy (the pelvis, the other leg,
the lumbar joint) are left out.

A file's sign convention is named (:data:`hybrid.skeleton.leg.MOTION_CONVENTIONS`):
``rajagopal`` (the default; MyoLeg's and this project's: knee flexion
positive) or ``gait2392`` (gait2392, gait2354, Gait10dof18musc, Hamner's
model: knee flexion negative, flipped on reading).

The pelvis' coordinates (``pelvis_tilt``, ``pelvis_list``,
``pelvis_rotation``, ``pelvis_tx``, ``pelvis_ty``, ``pelvis_tz``, whichever
the file has: the anatomy's :attr:`~hybrid.anatomy.sources.AnatomySource.root_coordinates`)
move the skeleton's root kinematically (:class:`RootMotion`): the whole
leg is carried through the gait, so the tissue feels its accelerations
(gravity stays in the world frame). Translations are the coordinates named
``*_tx``, ``*_ty``, ``*_tz`` (OpenSim's names for them in its gait models),
in metres whatever the header says of angles. The root's translation is
taken from the first sample on (the leg starts where it stands), its
rotation as the file has it (at t = 0 the leg is turned about its hip by
the pelvis' first angles, reached while settling). A moving root needs
every moving joint driven kinematically (free joints under an
accelerating root are not modelled) and the ``hybrid`` solver (the pure
reference keeps its root fixed).

Each coordinate is splined through its samples (:class:`MotionDrive`: a
C2 cubic, not-a-knot ends), so its velocity and acceleration are smooth
where the samples are; the spline interpolates them (it does not smooth a
noisy file: filter it first, as OpenSim's IK tool does at 6 Hz). Time 0 of
the run is the file's first sample; past the last one the angle is held.
"""

from __future__ import annotations

import bisect

import dataclasses
import pathlib

import numpy as np

from .elastic.geometry import cross_rows, rotation_about


@dataclasses.dataclass(frozen=True, eq=False)
class Motion:
    """A recorded motion: ``time`` ``(n,)`` s from the file's first sample
    (``start`` s in the file), ``angles`` coordinate -> ``(n,)`` rad in this
    project's convention (m for the translations, :func:`is_translation`)."""

    path: str
    time: np.ndarray
    start: float
    angles: dict
    #: the file's convention (:data:`hybrid.skeleton.leg.MOTION_CONVENTIONS`)
    convention: str = "rajagopal"

    @property
    def duration(self) -> float:
        return float(self.time[-1])


class MotionDrive:
    """A joint's prescribed angle from a recorded coordinate: a C2 cubic
    spline through its samples (the :class:`hybrid.build.KinematicDrive`
    protocol: ``angle(t)``, ``velocity(t)``; the end value held past the end)."""

    def __init__(self, time: np.ndarray, angle_rad: np.ndarray):
        from scipy.interpolate import CubicSpline
        self.t = np.asarray(time, float)
        self.q = np.asarray(angle_rad, float)
        # the pieces as Python floats, evaluated by Horner's rule (a joint's
        # angle and rate are read several times a step: scipy's call costs
        # ~5 us, this ~1)
        self._x = self.t.tolist()
        if len(self.t) >= 4:
            self._c = CubicSpline(self.t, self.q).c.T.tolist()  # per piece, highest power first
        elif len(self.t) > 1:  # too few samples for a cubic: straight between them
            slope = np.diff(self.q) / np.diff(self.t)
            self._c = [[0.0, 0.0, float(k), float(q)] for k, q in zip(slope, self.q[:-1])]
        else:
            self._c = None

    def _piece(self, t: float):
        i = min(max(bisect.bisect_right(self._x, t) - 1, 0), len(self._x) - 2)
        return self._c[i], t - self._x[i]

    def angle(self, t: float) -> float:
        if self._c is None or t >= self._x[-1]:
            return float(self.q[-1])
        (c0, c1, c2, c3), s = self._piece(max(t, self._x[0]))
        return ((c0 * s + c1) * s + c2) * s + c3

    def velocity(self, t: float) -> float:
        if self._c is None or t < self._x[0] or t >= self._x[-1]:
            return 0.0
        (c0, c1, c2, _), s = self._piece(t)
        return (3.0 * c0 * s + 2.0 * c1) * s + c2


def is_translation(coordinate: str) -> bool:
    """Whether ``coordinate`` is a translation (m): OpenSim's ``*_tx``,
    ``*_ty``, ``*_tz``."""
    return coordinate.endswith(("_tx", "_ty", "_tz"))


class RootMotion:
    """The skeleton's root following a motion's root coordinates (module
    docstring): ``coordinates`` name -> ``(kind, axis)`` in the order they
    apply (``"rotation"``: body-fixed, each about its axis turned by the
    rotations before it; ``"translation"``: of the moving frame's origin,
    in the world), ``offset`` the root body's origin in that moving frame
    (m), ``origin`` the root body's origin at rest (m). A coordinate the
    file lacks stays 0."""

    def __init__(self, motion: Motion, coordinates: dict, offset, origin):
        self.names = [n for n in coordinates if n in motion.angles]
        self.kinds = [coordinates[n][0] for n in self.names]
        self.axes = np.array([coordinates[n][1] for n in self.names], float).reshape(-1, 3)
        self.axes /= np.linalg.norm(self.axes, axis=1, keepdims=True)
        self.drives = [MotionDrive(motion.time, motion.angles[n]) for n in self.names]
        self.offset = np.asarray(offset, float)
        self.origin = np.asarray(origin, float)
        q0, _ = self.coordinates(0.0)
        self.start = q0
        rot, p = self._place(q0)
        self._anchor = p + rot @ self.offset  # where the root body's origin was at t = 0

    @property
    def turned_at_start(self) -> bool:
        """Whether the root is turned at t = 0 (settling brings it there)."""
        return any(k == "rotation" and v != 0.0 for k, v in zip(self.kinds, self.start))

    def settling(self, blend: float, rate: float) -> tuple[np.ndarray, np.ndarray]:
        """``(values, rates)`` on the way to t = 0 from the rest pose: the
        rotations ``blend`` (0 to 1, changing at ``rate`` per s) of their
        first values, the translations at theirs."""
        rot = np.array([k == "rotation" for k in self.kinds])
        return (np.where(rot, self.start * blend, self.start),
                np.where(rot, self.start * rate, 0.0))

    def coordinates(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(values, rates)`` of :attr:`names` at ``t`` (rad or m; per s)."""
        return (np.array([d.angle(t) for d in self.drives]),
                np.array([d.velocity(t) for d in self.drives]))

    def _place(self, q):
        rot, p = np.eye(3), np.zeros(3)
        for kind, axis, v in zip(self.kinds, self.axes, q):
            if kind == "rotation":
                rot = rot @ rotation_about(axis, v)
            else:
                p = p + v * axis
        return rot, p

    def pose(self, q: np.ndarray, qd: np.ndarray) -> tuple:
        """``(rot (3, 3), origin (3,), omega (3,), vel (3,))``: the root body's
        pose and its angular and linear velocity (at its origin, world) for
        coordinates ``q`` moving at ``qd``."""
        rot, p = np.eye(3), np.zeros(3)
        omega, pd = np.zeros(3), np.zeros(3)
        for kind, axis, v, vd in zip(self.kinds, self.axes, q, qd):
            if kind == "rotation":
                omega = omega + vd * (rot @ axis)
                rot = rot @ rotation_about(axis, v)
            else:
                p = p + v * axis
                pd = pd + vd * axis
        arm = rot @ self.offset
        return (rot, self.origin + p + arm - self._anchor, omega, pd + cross_rows(omega, arm))

    def state(self, t: float) -> tuple:
        """:meth:`pose` at ``t``."""
        return self.pose(*self.coordinates(t))


def read_motion(path, convention: str = "rajagopal", where: str = "motion") -> Motion:
    """The motion in ``path`` (module docstring); ValueError, naming the file,
    for a table that is not one (times not increasing, no coordinate column)."""
    from .formats.storage import in_degrees, read_table
    from .skeleton.leg import MOTION_CONVENTIONS
    if convention not in MOTION_CONVENTIONS:
        raise ValueError(f"{where}: convention {convention!r}: choose one of "
                         f"{', '.join(MOTION_CONVENTIONS)}")
    try:
        time, cols, header = read_table(path)
    except ValueError as e:
        raise ValueError(f"{where} {path}: {e}") from None
    if len(time) > 1 and not (np.diff(time) > 0).all():
        i = int(np.flatnonzero(np.diff(time) <= 0)[0])
        raise ValueError(f"{where} {path}: times must increase; row {i + 2} ({time[i + 1]:g} s) "
                         f"does not follow row {i + 1} ({time[i]:g} s)")
    degrees = in_degrees(header) if pathlib.Path(path).suffix.lower() != ".csv" else True
    sign = MOTION_CONVENTIONS[convention]
    angles = {name: (np.radians(v) if degrees and not is_translation(name)
                     else np.asarray(v, float)) * sign.get(name, 1.0)
              for name, v in cols.items()}
    return Motion(str(path), time - time[0], float(time[0]), angles, convention)


def joint_motions(motion: Motion, coordinates: dict, ranges: dict, where: str,
                  root: dict | tuple = ()) -> dict:
    """``{joint: (n,) rad}``: the motion's coordinates of the joints
    ``coordinates`` (joint -> OpenSim coordinate), each inside its joint's
    ``ranges`` (joint -> (lo, hi) deg). ValueError naming the file where it
    names none of them nor of the ``root`` coordinates, or where a
    coordinate leaves its range (the coordinate, the first time and the
    limit)."""
    out = {}
    for joint, coord in coordinates.items():
        if coord not in motion.angles:
            continue
        q = np.degrees(motion.angles[coord])
        lo, hi = ranges[joint]
        out_of = np.flatnonzero((q < lo - 1e-9) | (q > hi + 1e-9))
        if out_of.size:
            k = int(out_of[0])
            limit = lo if q[k] < lo else hi
            raise ValueError(
                f"{where} {motion.path}: {coord} = {q[k]:.3f} deg at {motion.start + motion.time[k]:g}"
                f" s is outside the {joint}'s range [{lo:g}, {hi:g}] deg (limit {limit:g}); "
                f"widen [joints.{joint}] range_deg or check the file's convention "
                f"(--motion-convention)")
        out[joint] = motion.angles[coord]
    if not out and not any(n in motion.angles for n in root):
        raise ValueError(f"{where} {motion.path}: no column names a coordinate of this "
                         f"anatomy's joints ({', '.join([*coordinates.values(), *root])}); "
                         f"its columns: {', '.join(motion.angles) or 'none'}")
    return out
