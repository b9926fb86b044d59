"""Tendon points that move on their bones as a joint turns.

A hinged skeleton cannot follow a knee whose tibia also rolls, slides and
turns about its long axis as it flexes, nor a patella that glides over the
femur: MyoLeg (after Rajagopal et al. 2016) drives those with the knee angle
through coupled coordinates, OpenSim through moving path points. Here the
bones stay hinged and the muscles' paths follow the coupled motion: a tendon
point (or a wrapped cylinder's four points) on such a motion sits, in its
bone's frame, at ``A(q) p + b(q)``, ``p`` its place at the reference pose and
``q`` the driving joint's angle, ``A`` and ``b`` tabulated over ``q``
(:class:`hybrid.anatomy.table.CoupledMotion`) and cubic between the samples
(not-a-knot splines of the twelve numbers; beyond the samples the end pose is
held). ``A`` stays a rotation to the samples' accuracy, so a cylinder's four
points stay a cylinder.

Such a point's velocity has a part of its own, ``R (A'(q) p + b'(q)) qdot``
(``R`` its bone's rotation), and a force ``f`` on it does work through the
joint as well as through its bone: the bone takes ``f`` at the point as any
attached point's load, and the joint takes the generalized force ``f . R
(A' p + b')`` besides (the virtual work of the point's own motion), which
both simulators add to what the tissue gives the joint; the excursion moment
arms and each muscle's torque count it the same way.
"""

from __future__ import annotations

import bisect

import numpy as np

from ..elastic.kernels.jit import jit


class MovingPoints:
    """The tendon points on coupled motions.

    Args:
        motions: ``[(body, joint, angles (k,) rad, affine (k, 12)), ...]``:
            per motion its bone's body index, the index of its joint among the
            scene's moving joints (-1: not moved by the scene: the points stay
            at their reference places), and its samples.
        point_motion: ``(npoint,)`` motion of each tendon point (-1: fixed).
        point_rest: ``(npoint, 3)`` the points at the reference pose (world).
        body_origin: ``(npoint, 3)`` their bodies' origins at the reference pose.
        backend: ``numba`` (:meth:`local` compiled, the same arithmetic),
            ``numpy`` or ``auto``.
    """

    def __init__(self, motions, point_motion, point_rest, body_origin, backend: str = "auto"):
        from scipy.interpolate import CubicSpline
        from ..elastic.kernels import resolve_backend
        self.backend = resolve_backend(backend)
        point_motion = np.asarray(point_motion, np.int64)
        self.index = np.flatnonzero(point_motion >= 0)  # the moving points
        self._motion = point_motion[self.index]
        self._rest = np.asarray(point_rest, float)[self.index]
        self._origin = np.asarray(body_origin, float)[self.index]
        self._joint = np.array([m[1] for m in motions], np.int64)
        # each motion's not-a-knot cubic as its pieces' coefficients, stacked
        # (``(nmotion, npiece, 4, 12)``, highest power first; a shorter one's
        # padded with its last piece) and evaluated by Horner's rule
        splines = [CubicSpline(np.asarray(angles, float), np.asarray(affine, float), axis=0)
                   for _, _, angles, affine in motions]
        most = max((len(s.x) - 1 for s in splines), default=1)
        self._knots = [s.x.tolist() for s in splines]
        self._coef = np.zeros((len(splines), most, 4, 12))
        for k, s in enumerate(splines):
            c = np.moveaxis(s.c, 0, 1)  # (npiece, 4, 12)
            self._coef[k] = np.concatenate([c, np.repeat(c[-1:], most - len(c), axis=0)])
        #: ``(nmoving,)`` the scene's joint each moving point follows (-1: none)
        self.joint = self._joint[self._motion]
        # the knots packed for the kernel: motion k's are knot_val[knot_adr[k]:knot_adr[k+1]]
        self._knot_adr = np.cumsum([0] + [len(x) for x in self._knots]).astype(np.int64)
        self._knot_val = np.array([v for x in self._knots for v in x], float)

    def __len__(self) -> int:
        return len(self.index)

    def local(self, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(local (nmoving, 3), rate (nmoving, 3))``: the moving points'
        places relative to their bodies' origins in the bodies' frames, and
        their rates per radian of their joints, at the joints' ``angles``
        (rad)."""
        if self.backend == "numba":
            local, rate = np.empty((len(self.index), 3)), np.empty((len(self.index), 3))
            moving_local(self._knot_adr, self._knot_val, self._joint,
                         np.ascontiguousarray(angles, float), self._coef, self._motion,
                         self._rest, self._origin, local, rate)
            return local, rate
        n = len(self._knots)
        piece, d, moving = np.zeros(n, np.int64), np.zeros(n), np.zeros(n)
        for k, x in enumerate(self._knots):  # a handful of motions: floats and bisect
            j = self._joint[k]
            q = 0.0 if j < 0 else float(angles[j])
            qc = min(max(q, x[0]), x[-1])  # beyond the samples the end pose is held
            piece[k] = min(max(bisect.bisect_right(x, qc) - 1, 0), len(x) - 2)
            d[k] = qc - x[piece[k]]
            moving[k] = float(j >= 0 and x[0] <= q <= x[-1])
        c = self._coef[np.arange(n), piece]  # (n, 4, 12)
        dd = d[:, None]
        v = ((c[:, 0] * dd + c[:, 1]) * dd + c[:, 2]) * dd + c[:, 3]
        dv = ((3.0 * c[:, 0] * dd + 2.0 * c[:, 1]) * dd + c[:, 2]) * moving[:, None]
        a, b = v[:, :9].reshape(n, 3, 3), v[:, 9:]
        da, db = dv[:, :9].reshape(n, 3, 3), dv[:, 9:]
        m = self._motion
        local = np.einsum("nij,nj->ni", a[m], self._rest) + b[m] - self._origin
        rate = np.einsum("nij,nj->ni", da[m], self._rest) + db[m]
        return local, rate

    def turned(self, rot: np.ndarray, body: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """``(nmoving, 3)`` the rates ``rate`` turned by their bodies'
        rotations ``rot[body]`` (world rates per radian)."""
        if self.backend == "numba":
            out = np.empty_like(rate)
            turn_rows(rot, body, rate, out)
            return out
        return np.einsum("nij,nj->ni", rot[body], rate)

    def add_velocity(self, vel: np.ndarray, rows: np.ndarray, along: np.ndarray,
                     qvel: np.ndarray) -> None:
        """Add the moving points' own velocity (``along`` times their joints'
        rates ``qvel (njoint,)``) to ``vel[rows]`` in place."""
        if self.backend == "numba":
            add_own_velocity(vel, rows, self.joint, along, np.ascontiguousarray(qvel, float))
            return
        on = self.joint >= 0
        vel[rows[on]] += along[on] * qvel[self.joint[on]][:, None]

    def joint_torques(self, load: np.ndarray, along: np.ndarray, njoint: int,
                      rows=None) -> np.ndarray:
        """``(njoint,)`` the generalized force of the ``load`` ``(nmoving, 3)`` (or
        its ``rows``) on the moving points through their own motion
        (``along``: their world rates per radian, :meth:`local`'s turned with
        their bodies, :meth:`turned`), N m."""
        if self.backend == "numba":
            out = np.zeros(njoint)
            own_torques(load, np.arange(len(along)) if rows is None else rows, self.joint,
                        along, out)
            return out
        if rows is not None:
            load = load[rows]
        on = self.joint >= 0
        return np.bincount(self.joint[on], np.einsum("ij,ij->i", load[on], along[on]), njoint)


def _moving_local(knot_adr, knot_val, joint, angles, coef, motion, rest, origin, local, rate):
    """:meth:`MovingPoints.local` compiled (numba): the same piece, Horner's
    rule and affine map, motion by motion, into ``local`` and ``rate``."""
    nmotion = joint.shape[0]
    v = np.empty((nmotion, 12))
    dv = np.empty((nmotion, 12))
    for k in range(nmotion):
        x = knot_val[knot_adr[k]:knot_adr[k + 1]]
        j = joint[k]
        q = 0.0 if j < 0 else angles[j]
        qc = min(max(q, x[0]), x[-1])  # beyond the samples the end pose is held
        piece = min(max(np.searchsorted(x, qc, side="right") - 1, 0), x.shape[0] - 2)
        d = qc - x[piece]
        moving = 1.0 if (j >= 0 and x[0] <= q <= x[-1]) else 0.0
        for e in range(12):
            c0, c1, c2, c3 = (coef[k, piece, 0, e], coef[k, piece, 1, e], coef[k, piece, 2, e],
                              coef[k, piece, 3, e])
            v[k, e] = ((c0 * d + c1) * d + c2) * d + c3
            dv[k, e] = ((3.0 * c0 * d + 2.0 * c1) * d + c2) * moving
    for i in range(motion.shape[0]):
        m = motion[i]
        for r in range(3):
            local[i, r] = (v[m, 3 * r] * rest[i, 0] + v[m, 3 * r + 1] * rest[i, 1]
                           + v[m, 3 * r + 2] * rest[i, 2] + v[m, 9 + r] - origin[i, r])
            rate[i, r] = (dv[m, 3 * r] * rest[i, 0] + dv[m, 3 * r + 1] * rest[i, 1]
                          + dv[m, 3 * r + 2] * rest[i, 2] + dv[m, 9 + r])


def _turn_rows(rot, body, rate, out):
    """``out[i] = rot[body[i]] @ rate[i]`` (:meth:`MovingPoints.turned`),
    summed in the order numpy's einsum sums three terms (first and last, then
    the middle: the same bits as the numpy backend's)."""
    for i in range(body.shape[0]):
        b = body[i]
        for r in range(3):
            out[i, r] = ((rot[b, r, 0] * rate[i, 0] + rot[b, r, 2] * rate[i, 2])
                         + rot[b, r, 1] * rate[i, 1])


def _add_own_velocity(vel, rows, joint, along, qvel):
    """:meth:`MovingPoints.add_velocity` compiled (the same arithmetic)."""
    for i in range(rows.shape[0]):
        j = joint[i]
        if j >= 0:
            v = rows[i]
            for r in range(3):
                vel[v, r] += along[i, r] * qvel[j]


def _own_torques(load, rows, joint, along, out):
    """:meth:`MovingPoints.joint_torques` compiled, into the zeroed ``out``
    (each dot product in numpy's einsum order, as :func:`_turn_rows`)."""
    for i in range(rows.shape[0]):
        j = joint[i]
        if j >= 0:
            v = rows[i]
            out[j] += ((load[v, 0] * along[i, 0] + load[v, 2] * along[i, 2])
                       + load[v, 1] * along[i, 1])


#: compiled (None without numba: :mod:`hybrid.elastic.kernels.jit`)
moving_local = jit(_moving_local)
turn_rows = jit(_turn_rows)
add_own_velocity = jit(_add_own_velocity)
own_torques = jit(_own_torques)
