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

Each coordinate is splined through its samples (:class:`MotionDrive`: a
C2 cubic, not-a-knot ends), so its velocity and acceleration are smooth
where the samples are; the spline interpolates them (it does not smooth a
noisy file: filter it first, as OpenSim's IK tool does at 6 Hz). Time 0 of
the run is the file's first sample; past the last one the angle is held.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np


@dataclasses.dataclass(frozen=True, eq=False)
class Motion:
    """A recorded motion: ``time`` ``(n,)`` s from the file's first sample
    (``start`` s in the file), ``angles`` coordinate -> ``(n,)`` rad in this
    project's convention."""

    path: str
    time: np.ndarray
    start: float
    angles: dict

    @property
    def duration(self) -> float:
        return float(self.time[-1])


class MotionDrive:
    """A joint's prescribed angle from a recorded coordinate: a C2 cubic
    spline through its samples (the :class:`hybrid.build.KinematicDrive`
    protocol: ``angle(t)``, ``velocity(t)``; the end value held past the end)."""

    def __init__(self, time: np.ndarray, angle_rad: np.ndarray):
        from scipy.interpolate import CubicSpline, interp1d
        self.t = np.asarray(time, float)
        self.q = np.asarray(angle_rad, float)
        if len(self.t) >= 4:
            self._spline = CubicSpline(self.t, self.q)
        else:  # too few samples for a cubic: straight between them
            self._spline = interp1d(self.t, self.q) if len(self.t) > 1 else None

    def angle(self, t: float) -> float:
        if self._spline is None or t >= self.t[-1]:
            return float(self.q[-1])
        return float(self._spline(max(t, self.t[0])))

    def velocity(self, t: float) -> float:
        if self._spline is None or t < self.t[0] or t >= self.t[-1]:
            return 0.0
        if len(self.t) < 4:
            i = int(np.searchsorted(self.t, t, side="right")) - 1
            return float((self.q[i + 1] - self.q[i]) / (self.t[i + 1] - self.t[i]))
        return float(self._spline(t, 1))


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
    angles = {name: (np.radians(v) if degrees else np.asarray(v, float)) * sign.get(name, 1.0)
              for name, v in cols.items()}
    return Motion(str(path), time - time[0], float(time[0]), angles)


def joint_motions(motion: Motion, coordinates: dict, ranges: dict, where: str) -> dict:
    """``{joint: (n,) rad}``: the motion's coordinates of the joints
    ``coordinates`` (joint -> OpenSim coordinate), each inside its joint's
    ``ranges`` (joint -> (lo, hi) deg). ValueError naming the file where it
    names none of them, or where a coordinate leaves its range (the
    coordinate, the first time and the limit)."""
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
    if not out:
        raise ValueError(f"{where} {motion.path}: no column names a coordinate of this "
                         f"anatomy's joints ({', '.join(coordinates.values())}); its columns: "
                         f"{', '.join(motion.angles) or 'none'}")
    return out
