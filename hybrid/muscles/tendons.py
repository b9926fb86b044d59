"""Tendons: a muscle's path past its belly, through points fixed on bones.

A belly (:mod:`hybrid.muscles.fibres`) ends at the centroids of its end
polygons, which ride on bones or are free (a musculotendon junction held by
the tissue round it). Where the tissue table gives a muscle a ``tendon``
(past its insertion end) or an ``origin_tendon`` (past its origin end), its
path goes on from that end node through points fixed on bones (via points)
to its attachment, the last one: the quadriceps' line from the patella to
the tibia, which the belly itself cannot reach, the hamstrings' from their
junctions in the thigh to the tibia, the gastrocnemii's heads from the
femur over the back of the knee. The tendon is rigid and frictionless at
its via points (OpenSim's path points, MuJoCo's spatial tendon sites), so:

* the muscle-tendon length is the belly's path plus the tendon's polyline
  ``L_t = sum_i |x_{i+1} - x_i|``; the fibre length of the Hill-type model
  follows it (a rigid tendon: ``l = L_belly + L_t - L_t(rest)``), and its
  rate ``sum_i u_i . (v_{i+1} - v_i)`` (``u_i`` the unit segment directions);
* every point carries the tension's pull toward its neighbours,
  ``T (u_i - u_{i-1})``: the end node ``T u_0`` (with the belly's own
  force: to its bone through its riding vertices, or to the tissue of a
  free end), the attachment ``-T u_last``,
  a via point the resultant of both sides (to their bones directly);
* the path's moment arm about a joint (``-dL/dtheta``) is the moment of those
  unit pulls on the points the joint moves.

A tendon may also wrap round a **cylinder** fixed on a bone between two of
its points (MuJoCo's spatial-tendon wrapping, which MyoLeg's hamstrings and
gastrocnemii use at the condyles): the path is the shortest that goes round
the cylinder's centre the way the polyline through its side point does; it
runs from the first point along its tangent to the cylinder, round it on a
helix (a straight line on the unrolled surface), and off along the tangent
to the second, or straight where that is shortest (:func:`circle_wraps`,
the side rule of MuJoCo's newer ``mju_wrap``: on MyoLeg's own paths it gives
MuJoCo 3.17's lengths to 1e-9 over the joints' ranges, a test; the older
rule, which picks the tangent pair nearest the side point, sends a path
starting close to the cylinder the long way round). The tangent points are
the path's shortest, so (frictionless) the cylinder takes the tension's pull
at them along the two tangents, and the rate and moment arms follow from
those two points moving with the bone. A cylinder is carried as four points fixed on its bone (its centre, and one
radius along its axis and two across): any point of the bone, a tangent
point among them, is their affine combination, which gives its velocity and
shares its load among them with the same force and moment.

Nothing here is per vertex: a tendon has a handful of points, and all
tendons are handled as flat arrays (one ``bincount`` per quantity).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..elastic.geometry import across_axis, cross_rows
from ..elastic.kernels import axial_moments, resolve_backend
from ..elastic.kernels.jit import jit


class Tendons:
    """The scene's tendon paths.

    Args:
        muscle: ``(ntendon,)`` muscle index of each tendon (a muscle may have
            one past each end).
        end_node: ``(ntendon,)`` the belly's end node it starts at (a path
            node of :class:`~hybrid.muscles.fibres.FibrePaths`).
        point_adr: ``(ntendon + 1,)`` where each tendon's via points start in
            the flat arrays below.
        point_body: ``(nvia,)`` body index of every via point.
        point_rest: ``(nvia, 3)`` the via points in the world at the reference
            pose, m.
        rest_node: ``(ntendon, 3)`` the end nodes at rest, m.
        nmuscle: the scene's muscle count.
        wraps: ``[(tendon, after, body, centre (3,), axis (3,), radius, side
            (3,)[, motion]), ...]``: a cylinder of ``radius`` (m) on body
            ``body`` through ``centre`` along ``axis`` (world at the reference
            pose), wrapped on the side of the point ``side``, between the
            tendon's via point ``after - 1`` (its end node when ``after`` is
            0) and via point ``after``; at most one per segment, its side
            point outside it; ``motion`` as ``point_motion``'s.
        point_motion: ``(nvia,)`` the coupled motion each via point follows on
            its body (:mod:`hybrid.muscles.motions`; -1, the default: fixed).
        backend: ``"auto"``, ``"numpy"`` (the reference: flat array
            operations) or ``"numba"`` (:func:`tendon_paths`, one compiled pass
            over the segments and cylinders; the same to round-off, a test).

    :attr:`point_body`, :attr:`point_rest` and :attr:`point_motion` hold the
    via points and then four points per cylinder: the points the bodies carry.
    """

    def __init__(self, muscle, end_node, point_adr, point_body, point_rest, rest_node,
                 nmuscle: int, wraps=(), point_motion=None, backend: str = "auto"):
        self.backend = resolve_backend(backend)
        self.muscle = np.asarray(muscle, np.int64)
        self.end_node = np.asarray(end_node, np.int64)
        self.point_adr = np.asarray(point_adr, np.int64)
        via_body = np.asarray(point_body, np.int64)
        via_rest = np.asarray(point_rest, float).reshape(-1, 3)
        self.nmuscle = nmuscle
        n = len(self.muscle)
        nvia = len(via_body)
        self._nvia = nvia
        counts = np.diff(self.point_adr)
        if n and (counts < 1).any():
            raise ValueError("a tendon needs at least one point past its belly")
        via_tendon = np.repeat(np.arange(n), counts)
        # the knots: the via points, then the end nodes; each tendon's
        # segments join its end node and via points in order
        start = np.where(np.isin(np.arange(nvia), self.point_adr[:-1]),
                         nvia + via_tendon, np.arange(nvia) - 1)
        wrapped = np.zeros(nvia, bool)
        frames_body, frames_rest, self._wrap_radius, wrap_tendon = [], [], [], []
        frames_motion = []
        self._wrap_span = np.zeros((len(wraps), 2), np.int64)
        for w, (t, after, body, centre, axis, radius, side, *motion) in enumerate(wraps):
            if not (0 <= t < n and 0 <= after < counts[t]):
                raise ValueError(f"wrap {w}: tendon {t} has no via point {after}")
            k = self.point_adr[t] + after
            if wrapped[k]:
                raise ValueError(f"wrap {w}: its segment already has a cylinder")
            wrapped[k] = True
            self._wrap_span[w] = start[k], k
            centre, axis = np.asarray(centre, float), np.asarray(axis, float)
            axis = axis / np.linalg.norm(axis)
            across = across_axis(side, centre, axis)
            if np.linalg.norm(across) <= radius:
                raise ValueError(f"wrap {w}: its side point lies inside the cylinder "
                                 f"(radius {radius} m); put it outside, on the side the path "
                                 f"goes round")
            e1 = across / np.linalg.norm(across)
            e2 = np.cross(axis, e1)
            frames_body += [body] * 4
            frames_motion += [motion[0] if motion else -1] * 4
            frames_rest += [centre, centre + radius * axis, centre + radius * e1,
                            centre + radius * e2]
            self._wrap_radius.append(float(radius))
            wrap_tendon += [t] * 4
        self._wrap_radius = np.array(self._wrap_radius, float)
        self.nwrap = len(wraps)
        self._seg_start, self._seg_end = start[~wrapped], np.flatnonzero(~wrapped)
        # each tendon's first via point, and the cylinders on an end node's segment
        self._first_point = self.point_adr[:-1].copy()
        self._first_wraps = np.flatnonzero(self._wrap_span[:, 0] >= nvia)
        #: ``(ntendon,)`` the cylinder on each tendon's first segment, -1 where none
        self._first_wrap_of = np.full(n, -1, np.int64)
        self._first_wrap_of[self._wrap_span[self._first_wraps, 0] - nvia] = self._first_wraps
        self._seg_tendon = via_tendon[~wrapped]
        #: ``(npoint,)`` body and rest position of every point the bodies carry
        self.point_body = np.concatenate([via_body, np.asarray(frames_body, np.int64)])
        self.point_rest = np.concatenate([via_rest, np.reshape(frames_rest, (-1, 3))])
        via_motion = (np.full(nvia, -1) if point_motion is None
                      else np.asarray(point_motion, np.int64))
        self.point_motion = np.concatenate([via_motion, np.asarray(frames_motion, np.int64)])
        #: ``(npoint,)`` tendon of every point
        self.point_tendon = np.concatenate([via_tendon, np.asarray(wrap_tendon, np.int64)])
        self._wrap_tendon = np.asarray(wrap_tendon[::4], np.int64)
        self._layout_tuple = None  # the compiled paths' static arrays (_layout)
        self.rest_length = np.zeros(n)
        self.rest_length = self.lengths(np.asarray(rest_node, float).reshape(-1, 3),
                                        self.point_rest)

    def __len__(self) -> int:
        return len(self.muscle)

    def _paths(self, node_pos, points, node_vel=None, point_vel=None):
        """The paths now: ``(length (ntendon,), rate (ntendon,) or None, pull
        on the knots (nvia + ntendon, 3), pull on the cylinders' points
        (4 nwrap, 3), (on, w1))``, the last the cylinders' (:meth:`_wrap_geometry`)."""
        n, nvia = len(self.muscle), self._nvia
        knots = np.concatenate([points[:nvia], node_pos])
        kvel = None if node_vel is None else np.concatenate([point_vel[:nvia], node_vel])
        if self.backend == "numba":
            return self._paths_numba(knots, kvel, points[nvia:],
                                     None if kvel is None else point_vel[nvia:])
        seg = knots[self._seg_end] - knots[self._seg_start]
        dist = np.sqrt(np.einsum("ij,ij->i", seg, seg))
        u = seg / np.where(dist > 0, dist, 1.0)[:, None]
        length = np.bincount(self._seg_tendon, dist, n).astype(float)  # float if empty
        pull = np.zeros((len(knots), 3))
        np.add.at(pull, self._seg_start, u)
        np.add.at(pull, self._seg_end, -u)
        rate = None
        if kvel is not None:
            rate = np.bincount(self._seg_tendon, np.einsum(
                "ij,ij->i", u, kvel[self._seg_end] - kvel[self._seg_start]), n).astype(float)
        frame_pull = np.zeros((4 * self.nwrap, 3))
        wraps = (np.zeros(0, bool), np.zeros((0, 4)))
        if self.nwrap:
            wraps = self._wrap_paths(knots, kvel, points[nvia:], None if kvel is None
                                     else point_vel[nvia:], length, rate, pull, frame_pull)
        return length, rate, pull, frame_pull, wraps

    def _paths_numba(self, knots, kvel, frames, fvel):
        """:meth:`_paths` by :func:`tendon_paths` (the same quantities)."""
        n = len(self.muscle)
        length, rate = np.zeros(n), np.zeros(n)
        pull, frame_pull = np.zeros_like(knots), np.zeros((4 * self.nwrap, 3))
        on, w1 = np.zeros(self.nwrap, np.bool_), np.zeros((self.nwrap, 4))
        with_rate = kvel is not None
        tendon_paths(np.ascontiguousarray(knots, float),
                     np.ascontiguousarray(kvel if with_rate else knots, float),
                     np.ascontiguousarray(frames, float),
                     np.ascontiguousarray(fvel if with_rate else frames, float), with_rate,
                     self._layout(),
                     length, rate, pull, frame_pull, on, w1)
        return length, rate if with_rate else None, pull, frame_pull, (on, w1)

    def _layout(self) -> tuple:
        """The paths' static arrays as :func:`tendon_paths` takes them (made once)."""
        if self._layout_tuple is None:
            self._layout_tuple = tuple(TendonLayout(
                self._seg_start, self._seg_end, self._seg_tendon, self._wrap_span,
                self._wrap_radius, self._wrap_tendon))
        return self._layout_tuple

    def _wrap_geometry(self, knots, frames):
        """The cylinders' paths now: ``(on (nwrap,), arc,
        z1, z2, w1 (nwrap, 4), w2, p1 (nwrap, 3), p2)``: whether it wraps, the
        arc length, the tangent points' axial places, their affine weights on
        the cylinder's four points and their places."""
        r = self._wrap_radius
        f = frames.reshape(-1, 4, 3)
        c = f[:, 0]
        basis = (f[:, 1:] - c[:, None]) / r[:, None, None]  # rows: axis, e1, e2
        span = self._wrap_span
        a_w, b_w = knots[span[:, 0]], knots[span[:, 1]]
        a = np.einsum("wkj,wj->wk", basis, a_w - c)  # (axial, x, y)
        b = np.einsum("wkj,wj->wk", basis, b_w - c)
        side = np.column_stack([r, np.zeros_like(r)])
        on, t1, t2, arc = circle_wraps(a[:, 1:], b[:, 1:], r, side)
        l0 = np.linalg.norm(a[:, 1:] - t1, axis=1)
        l1 = np.linalg.norm(b[:, 1:] - t2, axis=1)
        total = np.where(on, l0 + arc + l1, 1.0)
        z1 = a[:, 0] + (b[:, 0] - a[:, 0]) * l0 / total
        z2 = a[:, 0] + (b[:, 0] - a[:, 0]) * (l0 + arc) / total
        # the tangent points' affine weights on the four points, and their places
        w1 = np.column_stack([1.0 - (z1 + t1[:, 0] + t1[:, 1]) / r, z1 / r, t1[:, 0] / r,
                              t1[:, 1] / r])
        w2 = np.column_stack([1.0 - (z2 + t2[:, 0] + t2[:, 1]) / r, z2 / r, t2[:, 0] / r,
                              t2[:, 1] / r])
        p1 = np.einsum("wk,wkj->wj", w1, f)
        p2 = np.einsum("wk,wkj->wj", w2, f)
        return on, arc, z1, z2, w1, w2, p1, p2

    def _wrap_paths(self, knots, kvel, frames, fvel, length, rate, pull, frame_pull):
        """Add the wrapped segments' lengths, rates and pulls (in place);
        returns the cylinders' ``(on, w1)`` (:meth:`_wrap_geometry`)."""
        on, arc, z1, z2, w1, w2, p1, p2 = self._wrap_geometry(knots, frames)
        a_w, b_w = knots[self._wrap_span[:, 0]], knots[self._wrap_span[:, 1]]
        # wrapped: a -> p1, the helix, p2 -> b; otherwise straight a -> b
        p1 = np.where(on[:, None], p1, b_w)
        p2 = np.where(on[:, None], p2, a_w)
        s_in, s_out = p1 - a_w, b_w - p2
        d_in = np.sqrt(np.einsum("ij,ij->i", s_in, s_in))
        d_out = np.where(on, np.sqrt(np.einsum("ij,ij->i", s_out, s_out)), 0.0)
        u_in = s_in / np.where(d_in > 0, d_in, 1.0)[:, None]
        u_out = np.where(on[:, None], s_out / np.where(d_out > 0, d_out, 1.0)[:, None], 0.0)
        helix = np.where(on, np.sqrt(arc**2 + (z2 - z1) ** 2), 0.0)
        length += np.bincount(self._wrap_tendon, d_in + helix + d_out, len(length))
        np.add.at(pull, self._wrap_span[:, 0], u_in)
        np.add.at(pull, self._wrap_span[:, 1], -u_out - np.where(on[:, None], 0.0, u_in))
        fp = frame_pull.reshape(-1, 4, 3)
        fp -= np.where(on[:, None, None], w1[:, :, None] * u_in[:, None], 0.0)
        fp += w2[:, :, None] * u_out[:, None]
        if rate is not None:
            fv = fvel.reshape(-1, 4, 3)
            va, vb = kvel[self._wrap_span[:, 0]], kvel[self._wrap_span[:, 1]]
            v1 = np.where(on[:, None], np.einsum("wk,wkj->wj", w1, fv), vb)
            v2 = np.einsum("wk,wkj->wj", w2, fv)
            rate += np.bincount(self._wrap_tendon, np.einsum("ij,ij->i", u_in, v1 - va)
                                + np.einsum("ij,ij->i", u_out, vb - v2), len(rate))
        return on, w1

    def _split(self, pull, frame_pull):
        """``(node (ntendon, 3), points (npoint, 3))`` from the knots' pulls."""
        return pull[self._nvia:], np.concatenate([pull[:self._nvia], frame_pull])

    def lengths(self, node_pos, points) -> np.ndarray:
        """``(ntendon,)`` path lengths, m, from the end nodes' positions
        ``(ntendon, 3)`` and the points' ``(npoint, 3)``."""
        return self._paths(node_pos, points)[0]

    def pulls(self, node_pos, points):
        """``(node (ntendon, 3), points (npoint, 3))``: the unit-tension pulls,
        ``-dL/dx``, at these positions."""
        return self.lengths_and_pulls(node_pos, points)[1]

    def lengths_and_pulls(self, node_pos, points):
        """``(lengths (ntendon,) m, pulls)``: :meth:`lengths` and :meth:`pulls`
        from one pass over the paths."""
        length, _, pull, frame_pull, _ = self._paths(node_pos, points)
        return length, self._split(pull, frame_pull)

    def geometry(self, node_pos, node_vel, points, point_vel, anchors: bool = False):
        """``(excess (nmuscle,) m, rate (nmuscle,) m/s, pull)``: each muscle's
        tendon length over its rest length, its rate, and the unit-tension
        pulls (``pull = (node (ntendon, 3), points (npoint, 3))``, the force on
        each point per newton of tension, ``-dL/dx``); ``anchors``: and the
        cylinders' ``(on, w1)`` as a fourth item, for :meth:`anchors` (computed
        once for both)."""
        length, rate_t, pull, frame_pull, wraps = self._paths(node_pos, points, node_vel,
                                                              point_vel)
        excess = np.bincount(self.muscle, length - self.rest_length, self.nmuscle)
        rate = np.bincount(self.muscle, rate_t, self.nmuscle)
        out = excess, rate, self._split(pull, frame_pull)
        if anchors:
            out += (wraps,)
        return out

    def anchors(self, tendons, node_pos, points, point_vel, wraps, k_out, v_out, rows):
        """The first straight segments of ``tendons`` (indices) as the fibres'
        implicit step's anchors, written into rows ``rows`` of ``k_out``
        ``(nnode, 3, 3)`` (``(I - u u^T) / length``, 1/m; zero for a segment
        of no length) and ``v_out`` ``(nnode, 3)`` (the anchor's velocity,
        m/s); ``node_pos`` ``(ntendon, 3)`` the end nodes, ``wraps`` the
        cylinders' ``(on, w1)`` of :meth:`geometry`. Returns ``(index (j, 4),
        weight (j, 4))``: each anchor as an affine combination of the points
        (:meth:`first_segments`). The numba backend in one compiled pass
        (:func:`first_anchors`), the same numbers."""
        on, w1 = wraps
        if self.backend == "numba":
            j = len(tendons)
            index, weight = np.empty((j, 4), np.int64), np.empty((j, 4))
            first_anchors(np.asarray(tendons, np.int64), np.ascontiguousarray(node_pos, float),
                          np.ascontiguousarray(points, float),
                          np.ascontiguousarray(point_vel, float), self._first_point,
                          self._first_wrap_of, on, np.ascontiguousarray(w1, float), self._nvia,
                          np.asarray(rows, np.int64), k_out, v_out, index, weight)
            return index, weight
        first = self._first_wraps
        u, length, index, weight = self._first(node_pos, points, on[first], w1[first])
        u, length, index, weight = u[tendons], length[tendons], index[tendons], weight[tendons]
        inv = np.where(length > 0, 1.0 / np.where(length > 0, length, 1.0), 0.0)
        k_out[rows] = (np.eye(3) - u[:, :, None] * u[:, None, :]) * inv[:, None, None]
        v_out[rows] = np.einsum("tk,tkj->tj", weight, point_vel[index])
        return index, weight

    def lateral_loads(self, ring, vert_vel, scale, k, v, rows, index, weight, out) -> None:
        """Add to ``out`` ``(npoint, 3)`` the reaction on the anchors' points
        of the end nodes' lateral stiffness: per anchor ``i``, ``f = scale_i
        k[rows_i] (ring_i . vert_vel - v[rows_i])`` shared over its points
        ``index`` by ``weight`` (``ring``: ``(j, nvert)`` CSR, each anchored
        node from its vertices; :meth:`anchors`' ``k``, ``v``, ``index``,
        ``weight``). Compiled with numba (:func:`lateral_reaction`)."""
        if self.backend == "numba":
            lateral_reaction(ring.indptr, ring.indices, ring.data,
                             np.ascontiguousarray(vert_vel, float),
                             np.ascontiguousarray(scale, float), k, v,
                             np.asarray(rows, np.int64), index, weight, out)
            return
        v1 = ring @ vert_vel
        f = scale[:, None] * np.einsum("kpq,kq->kp", k[rows], v1 - v[rows])
        np.add.at(out, index, weight[:, :, None] * f[:, None, :])

    def first_segments(self, node_pos, points):
        """``(u (ntendon, 3), length (ntendon,), index (ntendon, 4), weight
        (ntendon, 4))``: each tendon's first straight segment, from its end
        node to its first via point or, where a cylinder on that segment
        wraps, to the tangent point (an affine combination of the cylinder's
        four points: ``index`` into the points, ``weight``): its unit direction
        and length (m). Under tension ``T`` it holds the end node sideways
        with the geometric stiffness ``T / length (I - u u^T)``
        (:meth:`hybrid.muscles.fibres.FibrePaths.implicit_step`)."""
        on, w1 = self._paths(node_pos, points)[4]  # the cylinders, as the paths have them
        first = self._first_wraps
        return self._first(node_pos, points, on[first], w1[first])

    def _first(self, node_pos, points, on, w1):
        """:meth:`first_segments` from whether the cylinders on the end nodes'
        segments wrap, ``on``, and their first tangent points' weights ``w1``."""
        n, nvia, first = len(self.muscle), self._nvia, self._first_wraps
        index = np.repeat(self._first_point[:, None], 4, axis=1)
        weight = np.zeros((n, 4))
        weight[:, 0] = 1.0
        wrapped = first[on]  # wrapped: to the tangent point
        tw = self._wrap_span[wrapped, 0] - nvia
        index[tw] = nvia + 4 * wrapped[:, None] + np.arange(4)
        weight[tw] = w1[on]
        anchor = np.einsum("tk,tkj->tj", weight, points[index])
        d = anchor - node_pos
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        return d / np.where(length > 0, length, 1.0)[:, None], length, index, weight

    def forces(self, tension: np.ndarray, pull):
        """``(node (ntendon, 3), points (npoint, 3))``: the forces of the
        muscles' tensions ``(nmuscle,)`` N on the end nodes and the points."""
        pull_node, pull_pts = pull
        if self.backend == "numba":  # the same products in one call
            node, pts = np.empty_like(pull_node), np.empty_like(pull_pts)
            tendon_forces(np.ascontiguousarray(tension, float), self.muscle, self.point_tendon,
                          pull_node, pull_pts, node, pts)
            return node, pts
        t = tension[self.muscle]
        return t[:, None] * pull_node, t[self.point_tendon][:, None] * pull_pts

    def moments(self, pull_pts, points, point, axis, moved, own=None) -> np.ndarray:
        """``(nmuscle,)`` the moment about the axis (``point``, ``axis``) of each
        muscle's unit pulls on the points on bodies ``moved`` (``(nbody,)``
        bool): its tendon's share of the moment arm ``-dL/dtheta``, m. ``own``:
        ``(index, rate (k, 3))``, points that also move on their bodies with
        this joint, at ``rate`` per radian (world; :mod:`hybrid.muscles.motions`)."""
        on = moved[self.point_body]
        if self.backend == "numba":  # the same moments in one compiled sum
            rows = np.flatnonzero(on)
            out = np.zeros(self.nmuscle)
            axial_moments(self.muscle[self.point_tendon[rows]], np.ascontiguousarray(points, float),
                          rows, np.ascontiguousarray(pull_pts, float), rows,
                          np.asarray(point, float), np.asarray(axis, float), out)
        else:
            m = cross_rows(points[on] - point, pull_pts[on]) @ axis
            out = np.bincount(self.muscle[self.point_tendon[on]], m, self.nmuscle)
        if own is not None and len(own[0]):
            i, rate = own
            out += np.bincount(self.muscle[self.point_tendon[i]],
                               np.einsum("ij,ij->i", pull_pts[i], rate), self.nmuscle)
        return out


def _crossing(p, q, r, s) -> np.ndarray:
    """``(n,)`` whether the 2-D segments ``p -> q`` and ``r -> s`` (rows) cross."""
    d1, d2 = q - p, s - r
    det = d2[:, 1] * d1[:, 0] - d2[:, 0] * d1[:, 1]
    ok = np.abs(det) > 1e-14
    det = np.where(ok, det, 1.0)
    e = p - r
    a = (d2[:, 0] * e[:, 1] - d2[:, 1] * e[:, 0]) / det
    b = (d1[:, 0] * e[:, 1] - d1[:, 1] * e[:, 0]) / det
    return ok & (a >= 0) & (a <= 1) & (b >= 0) & (b <= 1)


def _winding(p, q) -> np.ndarray:
    """``(n,)`` the signed angle from ``p`` to ``q`` about the origin (rows of
    2-D points), in (-pi, pi]."""
    return np.arctan2(p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0], np.einsum("ij,ij->i", p, q))


def circle_wraps(a, b, radius, side):
    """Paths from ``a`` to ``b`` round circles at the origin (rows: 2-D
    points outside them, ``radius (n,)``, ``side (n, 2)`` a point on the side
    the path goes round): ``(on (n,) bool, t1 (n, 2), t2 (n, 2), arc (n,))``,
    whether the path wraps, the tangent points from ``a`` and to ``b`` and the
    arc length between them. MuJoCo's rule (3.x ``mju_wrap`` with a side
    site): the path is the shortest one that winds round the centre as the
    polyline ``a -> side -> b`` does; it wraps where that is not the straight
    segment (the segment meets the circle, or winds the other way), unless
    the two tangents would cross."""
    r2 = radius**2
    la, lb = np.einsum("ij,ij->i", a, a), np.einsum("ij,ij->i", b, b)
    d = b - a
    dd = np.einsum("ij,ij->i", d, d)
    on = (la >= r2) & (lb >= r2) & (dd > 1e-14)
    s = np.clip(-np.einsum("ij,ij->i", d, a) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    near = a + s[:, None] * d
    clear = np.einsum("ij,ij->i", near, near) > r2
    wind = _winding(a, side) + _winding(side, b)
    on &= ~clear | (np.abs(wind - _winding(a, b)) >= np.pi)
    ccw = wind > 0  # counterclockwise round the centre
    qa = np.sqrt(np.maximum(la - r2, 0.0))
    qb = np.sqrt(np.maximum(lb - r2, 0.0))
    la, lb = np.where(la > 0, la, 1.0), np.where(lb > 0, lb, 1.0)
    sign = np.where(ccw, -1.0, 1.0)  # the tangent pair that turns that way
    t1 = np.column_stack([a[:, 0] * r2 + sign * radius * a[:, 1] * qa,
                          a[:, 1] * r2 - sign * radius * a[:, 0] * qa]) / la[:, None]
    t2 = np.column_stack([b[:, 0] * r2 - sign * radius * b[:, 1] * qb,
                          b[:, 1] * r2 + sign * radius * b[:, 0] * qb]) / lb[:, None]
    on &= ~_crossing(a, t1, b, t2)
    arc = radius * np.abs(wind - _winding(a, t1) - _winding(t2, b))
    return on, t1, t2, np.where(on, arc, 0.0)


# -- the compiled paths (numba) ----------------------------------------------
def _winding2(px, py, qx, qy):
    """:func:`_winding` of one pair of 2-D points."""
    return np.arctan2(px * qy - py * qx, px * qx + py * qy)


def _crossing2(px, py, qx, qy, rx, ry, sx, sy):
    """:func:`_crossing` of one pair of 2-D segments."""
    d1x, d1y, d2x, d2y = qx - px, qy - py, sx - rx, sy - ry
    det = d2y * d1x - d2x * d1y
    if not abs(det) > 1e-14:
        return False
    ex, ey = px - rx, py - ry
    a = (d2x * ey - d2y * ex) / det
    b = (d1x * ey - d1y * ex) / det
    return a >= 0.0 and a <= 1.0 and b >= 0.0 and b <= 1.0


class TendonLayout(NamedTuple):
    """The tendons' straight segments (their first and last knot, their
    tendon) and wrapping cylinders (their span of knots, radius m, tendon),
    as :func:`tendon_paths` takes them."""

    seg_start: np.ndarray
    seg_end: np.ndarray
    seg_tendon: np.ndarray
    wrap_span: np.ndarray
    wrap_radius: np.ndarray
    wrap_tendon: np.ndarray


def _tendon_paths(knots, kvel, frames, fvel, with_rate, layout, length, rate, pull, frame_pull,
                  on, w1):
    """:meth:`Tendons._paths` over ``layout`` (a :class:`TendonLayout`) in one
    pass (into the zeroed outputs ``length``,
    ``rate``, ``pull``, ``frame_pull``, ``on``, ``w1``): the straight segments,
    then each cylinder's wrap by :func:`circle_wraps`' rule with the side point
    on its ``e1`` (the same formulas, scalar)."""
    seg_start, seg_end, seg_tendon, wrap_span, wrap_radius, wrap_tendon = layout
    for s in range(seg_start.shape[0]):
        i, j, t = seg_start[s], seg_end[s], seg_tendon[s]
        dx, dy, dz = knots[j, 0] - knots[i, 0], knots[j, 1] - knots[i, 1], knots[j, 2] - knots[i, 2]
        d = np.sqrt(dx * dx + dy * dy + dz * dz)
        inv = 1.0 / d if d > 0.0 else 1.0
        ux, uy, uz = dx * inv, dy * inv, dz * inv
        length[t] += d
        pull[i, 0] += ux
        pull[i, 1] += uy
        pull[i, 2] += uz
        pull[j, 0] -= ux
        pull[j, 1] -= uy
        pull[j, 2] -= uz
        if with_rate:
            rate[t] += (ux * (kvel[j, 0] - kvel[i, 0]) + uy * (kvel[j, 1] - kvel[i, 1])
                        + uz * (kvel[j, 2] - kvel[i, 2]))
    ca = np.empty(3)
    cb = np.empty(3)
    w2 = np.empty(4)
    p1 = np.empty(3)
    p2 = np.empty(3)
    for w in range(wrap_radius.shape[0]):
        r = wrap_radius[w]
        f0 = 4 * w
        ia, ib, t = wrap_span[w, 0], wrap_span[w, 1], wrap_tendon[w]
        for k in range(3):  # the ends in the cylinder's frame: (axial, x, y)
            sa = 0.0
            sb = 0.0
            for d in range(3):
                e = (frames[f0 + 1 + k, d] - frames[f0, d]) / r
                sa += e * (knots[ia, d] - frames[f0, d])
                sb += e * (knots[ib, d] - frames[f0, d])
            ca[k] = sa
            cb[k] = sb
        ax, ay, bx, by = ca[1], ca[2], cb[1], cb[2]
        r2 = r * r
        la, lb = ax * ax + ay * ay, bx * bx + by * by
        ddx, ddy = bx - ax, by - ay
        dd = ddx * ddx + ddy * ddy
        wraps = la >= r2 and lb >= r2 and dd > 1e-14
        sn = -(ddx * ax + ddy * ay) / (dd if dd > 0.0 else 1.0)
        sn = min(max(sn, 0.0), 1.0)
        nx, ny = ax + sn * ddx, ay + sn * ddy
        clear = nx * nx + ny * ny > r2
        wind = _winding2(ax, ay, r, 0.0) + _winding2(r, 0.0, bx, by)
        wraps = wraps and (not clear or abs(wind - _winding2(ax, ay, bx, by)) >= np.pi)
        qa = np.sqrt(max(la - r2, 0.0))
        qb = np.sqrt(max(lb - r2, 0.0))
        la = la if la > 0.0 else 1.0
        lb = lb if lb > 0.0 else 1.0
        sign = -1.0 if wind > 0.0 else 1.0
        t1x = (ax * r2 + sign * r * ay * qa) / la
        t1y = (ay * r2 - sign * r * ax * qa) / la
        t2x = (bx * r2 - sign * r * by * qb) / lb
        t2y = (by * r2 + sign * r * bx * qb) / lb
        wraps = wraps and not _crossing2(ax, ay, t1x, t1y, bx, by, t2x, t2y)
        arc = (r * abs(wind - _winding2(ax, ay, t1x, t1y) - _winding2(t2x, t2y, bx, by))
               if wraps else 0.0)
        l0 = np.sqrt((ax - t1x) ** 2 + (ay - t1y) ** 2)
        l1 = np.sqrt((bx - t2x) ** 2 + (by - t2y) ** 2)
        total = l0 + arc + l1 if wraps else 1.0
        z1 = ca[0] + (cb[0] - ca[0]) * l0 / total
        z2 = ca[0] + (cb[0] - ca[0]) * (l0 + arc) / total
        w1[w, 0] = 1.0 - (z1 + t1x + t1y) / r
        w1[w, 1] = z1 / r
        w1[w, 2] = t1x / r
        w1[w, 3] = t1y / r
        w2[0] = 1.0 - (z2 + t2x + t2y) / r
        w2[1] = z2 / r
        w2[2] = t2x / r
        w2[3] = t2y / r
        on[w] = wraps
        for d in range(3):  # wrapped: a -> p1, the helix, p2 -> b; otherwise straight a -> b
            s1 = 0.0
            s2 = 0.0
            for k in range(4):
                s1 += w1[w, k] * frames[f0 + k, d]
                s2 += w2[k] * frames[f0 + k, d]
            p1[d] = s1 if wraps else knots[ib, d]
            p2[d] = s2 if wraps else knots[ia, d]
        ix, iy, iz = p1[0] - knots[ia, 0], p1[1] - knots[ia, 1], p1[2] - knots[ia, 2]
        ox, oy, oz = knots[ib, 0] - p2[0], knots[ib, 1] - p2[1], knots[ib, 2] - p2[2]
        d_in = np.sqrt(ix * ix + iy * iy + iz * iz)
        d_out = np.sqrt(ox * ox + oy * oy + oz * oz) if wraps else 0.0
        inv_in = 1.0 / d_in if d_in > 0.0 else 1.0
        inv_out = (1.0 / d_out if d_out > 0.0 else 1.0) if wraps else 0.0
        u_in = (ix * inv_in, iy * inv_in, iz * inv_in)
        u_out = (ox * inv_out, oy * inv_out, oz * inv_out)
        helix = np.sqrt(arc * arc + (z2 - z1) ** 2) if wraps else 0.0
        length[t] += d_in + helix + d_out
        for d in range(3):
            pull[ia, d] += u_in[d]
            pull[ib, d] += -u_out[d] - (0.0 if wraps else u_in[d])
            for k in range(4):
                if wraps:
                    frame_pull[f0 + k, d] -= w1[w, k] * u_in[d]
                frame_pull[f0 + k, d] += w2[k] * u_out[d]
        if with_rate:
            q = 0.0
            for d in range(3):
                v1 = 0.0
                v2 = 0.0
                for k in range(4):
                    v1 += w1[w, k] * fvel[f0 + k, d]
                    v2 += w2[k] * fvel[f0 + k, d]
                if not wraps:
                    v1 = kvel[ib, d]
                q += u_in[d] * (v1 - kvel[ia, d]) + u_out[d] * (kvel[ib, d] - v2)
            rate[t] += q


def _first_anchors(tendons, node_pos, points, point_vel, first_point, first_wrap, on, w1, nvia,
                   rows, k_out, v_out, index, weight):
    """:meth:`Tendons.anchors` compiled: for each of ``tendons``, its first
    segment's far end as four points' affine combination (the first via point,
    or the tangent point of the cylinder ``first_wrap`` where it wraps), and
    rows ``rows`` of ``k_out``, ``v_out``; the same sums in the same order as
    :meth:`Tendons._first`'s numpy."""
    d = np.empty(3)
    for i in range(tendons.shape[0]):
        t = tendons[i]
        w = first_wrap[t]
        if w >= 0 and on[w]:
            for kk in range(4):
                index[i, kk] = nvia + 4 * w + kk
                weight[i, kk] = w1[w, kk]
        else:
            for kk in range(4):
                index[i, kk] = first_point[t]
                weight[i, kk] = 1.0 if kk == 0 else 0.0
        for p in range(3):
            a = 0.0
            for kk in range(4):
                a += weight[i, kk] * points[index[i, kk], p]
            d[p] = a - node_pos[t, p]
        length = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        scale = length if length > 0 else 1.0
        inv = 1.0 / length if length > 0 else 0.0
        r = rows[i]
        for p in range(3):
            for q in range(3):
                k_out[r, p, q] = ((1.0 if p == q else 0.0) - (d[p] / scale) * (d[q] / scale)) * inv
            a = 0.0
            for kk in range(4):
                a += weight[i, kk] * point_vel[index[i, kk], p]
            v_out[r, p] = a


def _lateral_reaction(ring_adr, ring_vert, ring_w, vert_vel, scale, k, v, rows, index, weight,
                      out):
    """:meth:`Tendons.lateral_loads` compiled (the same sums in the same order)."""
    dv, f = np.empty(3), np.empty(3)
    for i in range(rows.shape[0]):
        r = rows[i]
        dv[:] = 0.0
        for jj in range(ring_adr[i], ring_adr[i + 1]):
            for p in range(3):
                dv[p] += ring_w[jj] * vert_vel[ring_vert[jj], p]
        for p in range(3):
            dv[p] -= v[r, p]
        for p in range(3):
            a = 0.0
            for q in range(3):
                a += k[r, p, q] * dv[q]
            f[p] = scale[i] * a
        for kk in range(4):
            for p in range(3):
                out[index[i, kk], p] += weight[i, kk] * f[p]


def _tendon_forces(tension, muscle, point_tendon, pull_node, pull_pts, node, pts):
    """:meth:`Tendons.forces` compiled (the same products)."""
    for i in range(pull_node.shape[0]):
        t = tension[muscle[i]]
        for j in range(3):
            node[i, j] = t * pull_node[i, j]
    for i in range(pull_pts.shape[0]):
        t = tension[muscle[point_tendon[i]]]
        for j in range(3):
            pts[i, j] = t * pull_pts[i, j]


# compiled (None without numba: hybrid.elastic.kernels.jit); a callee before its callers
_winding2 = jit(_winding2)
tendon_forces = jit(_tendon_forces)
_crossing2 = jit(_crossing2)
tendon_paths = jit(_tendon_paths)
first_anchors = jit(_first_anchors)
lateral_reaction = jit(_lateral_reaction)
