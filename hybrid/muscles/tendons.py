"""Tendons: a muscle's path past its belly, through points fixed on bones.

A belly (:mod:`hybrid.muscles.fibres`) ends at the centroid of its insertion
polygon, which rides on a bone. Where the tissue table gives a muscle a
``tendon``, its path goes on from that end node through points fixed on
bones (via points) to its attachment, the last one: the quadriceps' line
from the patella to the tibia, which the belly itself cannot reach. The
tendon is rigid and frictionless at its via points (OpenSim's path points,
MuJoCo's spatial tendon sites), so:

* the muscle-tendon length is the belly's path plus the tendon's polyline
  ``L_t = sum_i |x_{i+1} - x_i|``; the fibre length of the Hill-type model
  follows it (a rigid tendon: ``l = L_belly + L_t - L_t(rest)``), and its
  rate ``sum_i u_i . (v_{i+1} - v_i)`` (``u_i`` the unit segment directions);
* every point carries the tension's pull toward its neighbours,
  ``T (u_i - u_{i-1})``: the end node ``T u_0`` (to its bone through its
  riding vertices, with the belly's own force), the attachment ``-T u_last``,
  a via point the resultant of both sides (to their bones directly);
* the path's moment arm about a joint (``-dL/dtheta``) is the moment of those
  unit pulls on the points the joint moves.

Nothing here is per vertex: a tendon has a handful of points, and all
tendons are handled as flat arrays (one ``bincount`` per quantity).
"""

from __future__ import annotations

import numpy as np

from ..elastic.geometry import cross_rows


class Tendons:
    """The scene's tendon paths.

    Args:
        muscle: ``(ntendon,)`` muscle index of each tendon (one per muscle).
        end_node: ``(ntendon,)`` its belly's insertion node (a path node of
            :class:`~hybrid.muscles.fibres.FibrePaths`).
        point_adr: ``(ntendon + 1,)`` where each tendon's points start in the
            flat arrays below.
        point_body: ``(npoint,)`` body index of every point.
        point_rest: ``(npoint, 3)`` the points in the world at the reference
            pose, m.
        rest_node: ``(ntendon, 3)`` the end nodes at rest, m.
        nmuscle: the scene's muscle count.
    """

    def __init__(self, muscle, end_node, point_adr, point_body, point_rest, rest_node,
                 nmuscle: int):
        self.muscle = np.asarray(muscle, np.int64)
        self.end_node = np.asarray(end_node, np.int64)
        self.point_adr = np.asarray(point_adr, np.int64)
        self.point_body = np.asarray(point_body, np.int64)
        self.point_rest = np.asarray(point_rest, float).reshape(-1, 3)
        self.nmuscle = nmuscle
        n = len(self.muscle)
        counts = np.diff(self.point_adr)
        if n and (counts < 1).any():
            raise ValueError("a tendon needs at least one point past its belly")
        #: ``(npoint,)`` tendon of every point, and of every segment (one per
        #: point: the segment that ends at it)
        self.point_tendon = np.repeat(np.arange(n), counts)
        first = np.zeros(len(self.point_body), bool)
        first[self.point_adr[:-1]] = True
        self._first = first
        last = np.zeros(len(self.point_body), bool)
        last[self.point_adr[1:] - 1] = True
        self._last = last
        npt = len(self.point_body)
        # each segment's start in ``[points; end nodes]``: the previous point,
        # or (a tendon's first) its end node
        self._start = np.where(first, npt + self.point_tendon, np.arange(npt) - 1)
        self._next = np.flatnonzero(~last)  # points followed by another
        self.rest_length = np.zeros(n)
        self.rest_length = self.lengths(np.asarray(rest_node, float).reshape(-1, 3),
                                        self.point_rest)

    def __len__(self) -> int:
        return len(self.muscle)

    def _segments(self, node_pos, points):
        """``(start (npoint, 3), vector (npoint, 3))``: the segment that ends at
        each point (from the end node for a tendon's first point)."""
        start = np.concatenate([points, node_pos])[self._start]
        return start, points - start

    def lengths(self, node_pos, points) -> np.ndarray:
        """``(ntendon,)`` polyline lengths, m, from the end nodes' positions
        ``(ntendon, 3)`` and the points' ``(npoint, 3)``."""
        _, seg = self._segments(node_pos, points)
        return np.bincount(self.point_tendon, np.sqrt(np.einsum("ij,ij->i", seg, seg)),
                           len(self.muscle))

    def pulls(self, node_pos, points):
        """``(node (ntendon, 3), points (npoint, 3))``: the unit-tension pulls,
        ``-dL/dx``, at these positions."""
        _, seg = self._segments(node_pos, points)
        length = np.sqrt(np.einsum("ij,ij->i", seg, seg))
        return self._pulls(seg / np.where(length > 0, length, 1.0)[:, None])

    def _pulls(self, u):
        """The pulls from the segments' unit directions ``u``: toward the
        previous point (-u of the segment ending at it), toward the next (+u
        of the segment after it); the end node's along its tendon's first."""
        pull_pts = -u
        pull_pts[self._next] += u[self._next + 1]
        return u[self._first], pull_pts

    def geometry(self, node_pos, node_vel, points, point_vel):
        """``(excess (nmuscle,) m, rate (nmuscle,) m/s, pull)``: each muscle's
        tendon length over its rest length, its rate, and the unit-tension
        pulls (``pull = (node (ntendon, 3), points (npoint, 3))``, the force on
        each point per newton of tension, ``-dL/dx``)."""
        n = len(self.muscle)
        _, seg = self._segments(node_pos, points)
        length = np.sqrt(np.einsum("ij,ij->i", seg, seg))
        u = seg / np.where(length > 0, length, 1.0)[:, None]
        vstart = np.concatenate([point_vel, node_vel])[self._start]
        rate_seg = np.einsum("ij,ij->i", u, point_vel - vstart)
        excess = np.zeros(self.nmuscle)
        rate = np.zeros(self.nmuscle)
        excess[self.muscle] = np.bincount(self.point_tendon, length, n) - self.rest_length
        rate[self.muscle] = np.bincount(self.point_tendon, rate_seg, n)
        return excess, rate, self._pulls(u)

    def forces(self, tension: np.ndarray, pull):
        """``(node (ntendon, 3), points (npoint, 3))``: the forces of the
        muscles' tensions ``(nmuscle,)`` N on the end nodes and the points."""
        pull_node, pull_pts = pull
        t = tension[self.muscle]
        return t[:, None] * pull_node, t[self.point_tendon][:, None] * pull_pts

    def moments(self, pull_pts, points, point, axis, moved) -> np.ndarray:
        """``(nmuscle,)`` the moment about the axis (``point``, ``axis``) of each
        muscle's unit pulls on the points on bodies ``moved`` (``(nbody,)``
        bool): its tendon's share of the moment arm ``-dL/dtheta``, m."""
        on = moved[self.point_body]
        m = cross_rows(points[on] - point, pull_pts[on]) @ axis
        return np.bincount(self.muscle[self.point_tendon[on]], m, self.nmuscle)
