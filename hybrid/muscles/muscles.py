"""Muscles on the elastic layer: contraction, tension, joint torque.

Two muscle models (``[materials] muscle_model``):

* ``hill`` (the default): a Hill-type fibre force along each active muscle's
  centroid path, on soft passive cells (:mod:`hybrid.muscles.fibres`),
  driven by excitations through activation dynamics (:mod:`.hill`). The
  muscle's tension is its fibre force.
* ``paper``: eq. (4), below.

* Contraction (``paper``): every cell of an active muscle gets its rest shape scaled along
  the muscle's long axis (origin-insertion line) by the schedule's factor and
  across it by ``sqrt(1 / factor)`` (:class:`hybrid.elastic.CellScaler`).
* Tension (paper section 3.2): the resultant of the forces of the muscle's
  two end cells on their attachment vertices, ``|sum_s k (Q R0_s - r_s)|`` over
  the end polygon's slots, at the origin and at the insertion; the muscle's
  tension is their mean.
* Joint torque: each muscle's contribution to each moving joint is the
  moment about that joint's axis of the forces its cells (and its fibre
  force) exert on vertices riding on bodies distal to the joint; the
  effective moment arm is torque / tension. A muscle's origin and insertion
  sides are split at the first moving joint it crosses (the first of the
  scene where it crosses none).

All of it is vectorized over the slots involved (no loop over muscles, cells
or vertices per step).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..elastic import CellModel, CellScaler, Control, State, kernels
from ..elastic.forces import SlotForces
from ..elastic.geometry import cross_rows, signed_volumes, sum_rows
from .activation import Activation, Contraction, Excitations, ratio_or_zero
from .fibres import THETA, FibrePaths, HillParameters
from .hill import ActivationDynamics
from .tendons import Tendons


def _surface_triangles(model: CellModel, cell_muscle: np.ndarray):
    """The muscles' cell-boundary triangles without the faces two cells of one
    muscle share (they cancel in the divergence-theorem volume), and the muscle
    of each: ``(ntri, 3)``, ``(ntri,)``."""
    on = np.flatnonzero(cell_muscle[model.tri_cell] >= 0)
    tri = model.tri_vert[on]
    owner = cell_muscle[model.tri_cell[on]]
    # a shared face appears twice with opposite orientation: same sorted vertices,
    # opposite parity of the rotation that sorts them
    key = np.sort(tri, axis=1)
    order = np.argsort(tri, axis=1)
    parity = ((order[:, 0] < order[:, 1]).astype(int) + (order[:, 1] < order[:, 2])
              + (order[:, 0] < order[:, 2])) % 2
    rows = np.concatenate([owner[:, None], key], axis=1)
    _, inv, counts = np.unique(rows, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    keep = counts[inv] == 1
    # a pair of one face in both orientations cancels; anything else stays
    pair = counts[inv] == 2
    psum = np.bincount(inv, weights=parity, minlength=len(counts))
    keep |= pair & (psum[inv] != 1)
    return tri[keep], owner[keep]


class MuscleSet:
    """The muscles of one scene.

    Args:
        model: the elastic cell model.
        names: ``(nmuscle,)`` muscle names.
        cell_muscle: ``(ncell,)`` muscle index of every cell, -1 for non-muscle.
        cell_axis: ``(ncell, 3)`` unit long axis per cell.
        active: names of the contracting muscles.
        vert_body: ``(nvert,)`` body index of riding vertices, -1 for free ones.
        hinges: the moving joints (:class:`hybrid.build.Hinge`: ``distal``,
            bodies each moves; ``point``/``axis``, its line at the reference pose).
        muscle_bodies: ``(nmuscle, 2)`` body of each muscle's origin and
            insertion (-1: unknown), to split its two sides.
        vert_frame_body: ``(nvert,)`` the body each vertex moves with in the
            excursion moment arm (its own for riding vertices, its segment's
            for free ones); None: the riding vertices alone move.
        activation, contraction: the schedule of the active muscles.
        excitations: per-muscle excitations of the active muscles (their
            activation follows ``dynamics``), or None.
        hill: the Hill-type parameters (``(nmuscle,)`` arrays): the ``hill``
            model; None: eq. (4). The Hill model needs ``excitations``.
        tendons: the paths past some bellies, ``[(muscle index, elements,
            end), ...]`` (via points ``(body, (x, y, z), motion)`` and
            cylinders ``(body, centre, radius, axis, side, motion)``, m at the
            reference pose; ``motion`` the coupled motion it follows, -1 none),
            each from the belly's insertion (lowest) node on, or its origin
            (highest) node where ``end`` is ``"origin"``, which rides on a
            bone or is free (:mod:`hybrid.muscles.tendons`).
        backend: the fibre force (its path, force and implicit step), the
            tendons' paths and the measured slot forces: numba kernels or numpy.
        motions: the coupled motions the tendons' points name, ``[(body,
            joint, angles (rad), affine (k, 12)), ...]``
            (:class:`~hybrid.muscles.motions.MovingPoints`).
        mtu_top: ``(nmuscle,)`` m or None: per muscle the height at the
            reference pose above which its belly's path is a fleshy origin
            along its bone, left out of its musculotendon length
            (:meth:`fleshy_origin_lengths`; the tissue table's ``mtu_top``;
            None or NaN: none).
    """

    def __init__(self, model: CellModel, names, cell_muscle, cell_axis, active, vert_body,
                 hinges, muscle_bodies, activation: Activation,
                 contraction: Contraction, excitations: Excitations | None = None,
                 dynamics: ActivationDynamics | None = None,
                 hill: HillParameters | None = None, backend: str = "auto", tendons=None,
                 vert_frame_body=None, motions=(), mtu_top=None):
        self.model = model
        #: the coupled motions the tendons' points may follow, ``[(body, joint,
        #: angles, affine), ...]`` (:class:`~hybrid.muscles.motions.MovingPoints`)
        self.motions = list(motions)
        self.hill = hill
        if hill is not None and excitations is None and len(active):
            raise ValueError("the Hill-type model needs the active muscles' excitations")
        self.names = list(names)
        self.nmuscle = len(self.names)
        self.activation = activation
        self.contraction = contraction
        #: per-muscle excitations of the active muscles (in ``active`` order), or
        #: None (the ``activation`` schedule drives them directly)
        self.excitations = excitations
        if excitations is not None and list(excitations.names) != list(active):
            raise ValueError("the excitation curves must be those of the active muscles, "
                             "in order")
        self.dynamics = dynamics or ActivationDynamics()
        # the excited muscles' state: activation, its time integral (s), its
        # maximum so far, and the time they are advanced to
        na = len(active)
        self._act = np.full(na, self.dynamics.a_min)
        if excitations is not None and excitations.activations:  # given from t = 0
            self._act = np.clip(excitations.at(0.0), self.dynamics.a_min, 1.0)
        self._act_integral = np.zeros(na)
        self._act_peak = self._act.copy()
        self._act_time = 0.0
        #: ``(njoint, nbody)`` bodies each moving joint moves
        self.joint_distal = np.array([h.distal for h in hinges], bool).reshape(len(hinges), -1)
        self.joint_names = [h.name for h in hinges]
        cell_muscle = np.asarray(cell_muscle, np.int64)
        idx = {n: i for i, n in enumerate(self.names)}
        unknown = [a for a in active if a not in idx]
        if unknown:
            raise ValueError(f"unknown muscle(s) {unknown} to activate; the scene has "
                             f"{', '.join(self.names) or 'no muscles'}")
        self.active = np.array([idx[a] for a in active], np.int64)
        act_cells = np.flatnonzero(np.isin(cell_muscle, self.active))
        self._scaler = CellScaler(model, act_cells, cell_axis[act_cells]) \
            if len(act_cells) and hill is None else None
        # each scaled cell's position in ``active`` (per-muscle factors -> cells)
        rank = np.full(self.nmuscle, -1, np.int64)
        rank[self.active] = np.arange(len(self.active))
        self._act_cell_rank = rank[cell_muscle[act_cells]]
        #: muscle cells (muscle order), for volumes
        self.cell_muscle = cell_muscle
        self._vol_tri, self._vol_owner = _surface_triangles(model, cell_muscle)
        slot_muscle = cell_muscle[model.slot_cell]
        vb = np.asarray(vert_body, np.int64)
        slot_body = vb[model.slot_vert]
        riding = slot_body >= 0
        # each muscle's insertion side: the bodies below the first moving joint
        # it crosses (the scene's first where it crosses none)
        jd = self.joint_distal
        mb = np.asarray(muscle_bodies, np.int64).reshape(self.nmuscle, 2)
        crossed = (mb >= 0).all(axis=1)[:, None] & (jd[:, np.maximum(mb[:, 0], 0)].T
                                                     != jd[:, np.maximum(mb[:, 1], 0)].T)
        split = np.where(crossed.any(axis=1), np.argmax(crossed, axis=1), 0)
        #: ``(nmuscle, njoint)`` the joints each muscle crosses (its origin's and
        #: insertion's bodies on either side)
        self.crosses = crossed
        #: ``(nmuscle, nbody)`` each muscle's insertion side
        self._insertion_side = jd[split] if len(jd) else np.zeros((self.nmuscle, 0), bool)
        mine = (slot_muscle >= 0) & riding
        ins = np.zeros(len(slot_body), bool)
        ins[mine] = self._insertion_side[slot_muscle[mine], slot_body[mine]]
        # muscle slots on riding vertices, and which side of their muscle they load
        self._riding_slots = np.flatnonzero(mine)
        self._insertion_slots = np.flatnonzero(mine & ins)
        self._origin_slots = np.flatnonzero(mine & ~ins)
        # end slots: top polygon of each muscle's last cell (origin), bottom of its first
        end_slots, end_owner = [], []
        for m in range(self.nmuscle):
            cells = np.flatnonzero(cell_muscle == m)
            if not len(cells):
                raise ValueError(f"muscle {self.names[m]!r} has no cells")
            lo, hi = cells[0], cells[-1]
            n_lo, n_hi = model.cell_nvert[lo] // 2, model.cell_nvert[hi] // 2
            end_slots += [model.cell_adr[lo] + np.arange(n_lo),
                          model.cell_adr[hi] + n_hi + np.arange(n_hi)]
            end_owner += [np.full(n_lo, 2 * m + 1), np.full(n_hi, 2 * m)]  # even: origin
        self._end_slots = np.concatenate(end_slots) if end_slots else np.zeros(0, np.int64)
        self._end_owner = np.concatenate(end_owner) if end_owner else np.zeros(0, np.int64)
        slots = np.union1d(self._riding_slots, self._end_slots)
        self._slots = slots
        self._pos_riding = np.searchsorted(slots, self._riding_slots)
        self._pos_origin = np.searchsorted(slots, self._origin_slots)
        self._pos_insertion = np.searchsorted(slots, self._insertion_slots)
        self._pos_end = np.searchsorted(slots, self._end_slots)
        #: ``(njoint, nriding)``: which riding muscle slots each joint moves
        self._riding_joint = jd[:, slot_body[self._riding_slots]]
        self._riding_owner = slot_muscle[self._riding_slots]
        self._slot_forces = SlotForces(model, slots, backend)
        #: each muscle's path through its cells' cross-section centroids
        solved = np.flatnonzero(hill.f0 > 0) if hill is not None else ()
        self.fibres = FibrePaths(model, cell_muscle, self.nmuscle, solved, backend)
        ring = self.fibres.ring.tocoo()
        rb = vb[ring.col]
        node_muscle = self.fibres.node_muscle[ring.row]
        def rings(body):
            """Per joint: the ``(nnode, nvert)`` node weights of the vertices whose
            ``body`` (``(nvert,)``, -1 none) the joint moves, and each node's total."""
            b = body[ring.col]
            mats, shares = [], []
            for d in jd:
                on = (b >= 0) & d[np.maximum(b, 0)]
                mats.append(sp.csr_matrix((ring.data[on], (ring.row[on], ring.col[on])),
                                          shape=ring.shape))
                shares.append(np.bincount(ring.row[on], ring.data[on], ring.shape[0]))
            return mats, shares
        #: per joint, over the vertices riding on the bodies it moves (its loads)
        self._ring_joint, self._ring_joint_share = rings(vb)
        #: per joint, over every vertex the excursion arm turns with it (by its
        #: frame body: the free tissue below the knee turns with the shank)
        self._ring_moved, self._ring_moved_share = rings(
            vb if vert_frame_body is None else np.asarray(vert_frame_body, np.int64))
        #: each node's weight on vertices riding on its muscle's insertion / origin side
        on = (rb >= 0)
        on_ins = on.copy()
        on_ins[on] = self._insertion_side[node_muscle[on], rb[on]]
        self._ring_insertion_share = np.bincount(ring.row[on_ins], ring.data[on_ins],
                                                 ring.shape[0])
        org = on & ~on_ins
        self._ring_origin_share = np.bincount(ring.row[org], ring.data[org], ring.shape[0])
        self._step = None  # the fibre step's start
        self._sides = None  # measure's loads by side (_side_owners), made on first use
        self._riding_rows_cache = None  # measure's riding rows per joint (_riding_rows)
        self._vel_ref = None  # the path nodes' velocities the last fibre step left
        #: per muscle, at the last fibre step: tension (N), normalised fibre
        #: length and velocity; and the fibre force on each path node (N)
        self.last_tension = np.zeros(self.nmuscle)
        self.last_norm_length = (np.array(hill.norm_rest, float) if hill is not None
                                 else np.ones(self.nmuscle))  # at rest before a step
        self.last_norm_velocity = np.zeros(self.nmuscle)
        self._node_force = np.zeros((self.fibres.ring.shape[0], 3))
        #: the tendons past the bellies (or None), and their last loads: the
        #: points' positions and the forces on them (the simulators pass them
        #: to the bones)
        self.tendons = self._tendons(tendons) if tendons else None
        npt = 0 if self.tendons is None else len(self.tendons.point_body)
        #: ``(ntendon, nvert)`` the tendons' end nodes from the vertices; and
        #: whether any tendon carries a force (its muscle has an F0)
        self.tendon_ring = None if self.tendons is None else \
            self.fibres.ring[self.tendons.end_node].tocsr()
        self._tendons_pull = (self.tendons is not None and hill is not None
                              and bool((hill.f0[self.tendons.muscle] > 0).any()))
        self._anchor = None  # the tendons' lateral anchors of the step (fibre_forces)
        self._rate_ext = None  # the paths' rates the bones' points make (fibre_forces)
        #: the tendons whose end node is free and whose muscle the implicit step solves
        self._anchored = np.zeros(0, np.int64) if self.tendons is None else np.flatnonzero(
            (self.fibres.node_mass[self.tendons.end_node] > 0)
            & np.isin(self.tendons.muscle, self.fibres.solved))
        self._anchor_ring = None if self.tendons is None else \
            self.fibres.ring[self.tendons.end_node[self._anchored]].tocsr()
        self._anchor_k = self._anchor_v = None
        self.last_tendon_points = np.zeros((npt, 3))
        self.last_tendon_loads = np.zeros((npt, 3))
        #: ``(nmuscle,)`` belly path lengths at rest, m
        self.rest_length = self.path_lengths(model.vert_rest)
        #: ``(nseg,)`` each path segment's share above its muscle's fleshy
        #: origin height (by rest height, linear along the segment; 0 everywhere
        #: without ``mtu_top``), or None where no muscle has one
        self._fleshy_share = None
        top = np.full(self.nmuscle, np.nan) if mtu_top is None else np.array(
            [np.nan if z is None else z for z in mtu_top], float)
        if np.isfinite(top).any():
            f = self.fibres
            rest = f.ring @ model.vert_rest
            lo, hi = rest[f.seg_a, 2], rest[f.seg_b, 2]  # each cell's bottom and top node
            cut = top[f.seg_muscle]
            span = hi - lo
            above = np.clip((hi - cut) / np.where(span > 0, span, 1.0), 0.0, 1.0)
            self._fleshy_share = np.where(np.isfinite(cut), np.where(
                span > 0, above, (lo > cut).astype(float)), 0.0)

    def _tendons(self, paths) -> Tendons:
        """:class:`Tendons` from ``[(muscle, elements, end), ...]``, each
        element a via point ``(body, (x, y, z), motion)`` or a cylinder ``(body,
        centre, radius, axis, side, motion)`` (:class:`hybrid.anatomy.table.TendonWrap`'s
        fields; ``motion`` the index of the coupled motion it follows, -1 for
        none): each starts at its belly's lowest path node (``end``
        ``"insertion"``) or highest (``"origin"``), riding on a bone or free."""
        rest = self.fibres.ring @ self.model.vert_rest
        muscle, end, adr, body, pts, wraps, motion = [], [], [0], [], [], [], []
        for m, elements, side in paths:  # build time only
            nodes = np.flatnonzero(self.fibres.node_muscle == m)
            pick = np.argmax if side == "origin" else np.argmin
            node = nodes[pick(rest[nodes, 2])]
            t = len(muscle)
            muscle.append(m)
            end.append(node)
            nvia = 0
            for e in elements:
                if len(e) == 3:
                    body.append(e[0])
                    pts.append(e[1])
                    motion.append(e[2])
                    nvia += 1
                else:
                    b, centre, radius, axis, side, mo = e
                    wraps.append((t, nvia, b, centre, axis, radius, side, mo))
            adr.append(adr[-1] + nvia)
        return Tendons(muscle, end, adr, body, np.reshape(pts, (-1, 3)), rest[end],
                       self.nmuscle, wraps, motion, backend=self.fibres.backend)

    # ------------------------------------------------------------------
    def _advance(self, t: float) -> None:
        """Activation dynamics of the excited muscles up to time ``t``: exact
        for the interval's mean excitation held over it (second order in the
        step for a varying one), the integral by the trapezoid rule.
        Idempotent in ``t``."""
        h = t - self._act_time
        if self.excitations is None or h <= 0:
            return
        if self.excitations.activations:  # given activations: followed as they are
            a1 = np.clip(self.excitations.at(t), self.dynamics.a_min, 1.0)
        else:
            u = 0.5 * (self.excitations.at(self._act_time) + self.excitations.at(t))
            a1 = self.dynamics.step(self._act, u, h, self.fibres.backend)
        self._act_integral += 0.5 * (self._act + a1) * h
        self._act_peak = np.maximum(self._act_peak, a1)
        self._act, self._act_time = a1, t

    def factor(self, t: float):
        """Rest-length factor of the active muscles at time ``t``: one number
        for the schedule, ``(nactive,)`` for muscles driven by excitations."""
        if self.excitations is not None:
            self._advance(t)
            return self.contraction.factors(self._act, self._act_integral, self._act_peak)
        return self.contraction.factor(self.activation, t)

    def apply_contraction(self, control: Control, t: float) -> None:
        """Set the active muscles' rest shapes for time ``t`` (eq. 4)."""
        if self._scaler is not None:
            f = self.factor(t)
            self._scaler.apply(control, f if np.isscalar(f) else f[self._act_cell_rank])

    def levels(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(excitation, activation)``, each ``(nmuscle,)``, at ``t`` (0 for
        passive muscles; the schedule's level is both)."""
        a = self.activations(t)
        if self.excitations is None:
            return a.copy(), a
        u = np.zeros(self.nmuscle)
        u[self.active] = self.excitations.at(t)
        return u, a

    def activations(self, t: float) -> np.ndarray:
        """``(nmuscle,)`` the activations at ``t`` (:meth:`levels`' second)."""
        a = np.zeros(self.nmuscle)
        if self.excitations is not None:
            self._advance(t)
            a[self.active] = self._act
        else:
            a[self.active] = self.activation.level(t)
        return a

    # -- the Hill-type fibre force (``hill`` model) ---------------------------
    def fibre_forces(self, state: State, t: float, tendon_points=None,
                     frame=None) -> np.ndarray:
        """``(nvert, 3)`` the fibre forces for a step from ``state`` at time ``t``
        (tension at the start length and rate; ``tendon_points``: the tendons'
        points' positions and velocities then, ``(npoint, 3)`` each); call
        :meth:`fibre_implicit` after the step. The forces on the tendons' points
        are left in :attr:`last_tendon_loads`. ``frame``: ``(origin (3,),
        omega (3,), vel (3,))``, the rigid motion of the frame the implicit
        step measures the paths' node velocities in (the skeleton's root where
        it moves; None: the world): the nodes' rates less that motion's, which
        makes a rigidly carried leg's no rate (:meth:`FibrePaths.implicit_step`'s
        ``rate_ext``); the tendons' points' own share waits for the next
        step's tension, as in a fixed frame."""
        a = self.activations(t)
        length, rate, path = self.fibres.geometry(state.vert_pos, state.vert_vel)
        td = self.tendons if self._tendons_pull else None
        if td is not None:  # a rigid tendon: the fibre follows the whole path
            pts, pvel = tendon_points
            end = td.end_node  # the end nodes' rows of the path's node positions
            excess, t_rate, pull, wraps = td.geometry(path["pos"][end], path["vel"][end],
                                                      pts, pvel, anchors=True)
            length, rate = length + excess, rate + t_rate
            # the end node's dL/dx is its belly's and its tendon's: the force
            # and the implicit step's damping along it see the whole path (a
            # free end sliding along its line changes no length)
            path["g"][td.end_node] -= pull[0]
            self._tendon_pull = pull
            self._anchor = self._tendon_anchors(path["pos"][end], pts, pvel, wraps,
                                                len(path["g"]))
        tension, damping, stiffness, self.last_norm_length, self.last_norm_velocity = \
            self.hill.evaluate(a, length, rate, self.fibres.backend)
        self._step = (path, tension, damping, stiffness)
        self._rate_ext = None
        if frame is not None:  # -g . w(x): the nodes' rates in the moving frame
            origin, omega, vel = frame
            w = vel + cross_rows(omega, path["pos"] - origin)
            self._rate_ext = -np.bincount(self.fibres.node_muscle,
                                          np.einsum("ij,ij->i", path["g"], w), self.nmuscle)
        self._node_force = self.fibres.node_forces(tension, path)
        if td is not None:
            self.last_tendon_points = pts
            self.last_tendon_loads = td.forces(tension, pull)[1]
        return self.fibres.vertex_forces(self._node_force)

    def _tendon_anchors(self, node_pos, points, pvel, wraps, nnode: int):
        """The anchored tendons' first straight segments (:meth:`Tendons.anchors`;
        ``node_pos`` their end nodes, ``points``/``pvel`` the points and their
        velocities, ``wraps`` the cylinders') as the implicit step's anchors
        (:meth:`FibrePaths.implicit_step`): ``(k (nnode, 3, 3), v (nnode, 3),
        tendon (j,), index (j, 4), weight (j, 4))``, the lateral stiffness per
        newton of tension on each free end node, its anchor's velocity (a via
        point, or a tangent point as the affine combination ``weight`` of the
        points ``index``), and which tendons they are."""
        on = self._anchored
        if self._anchor_k is None:  # the same nodes every step: rows overwritten in place
            self._anchor_k, self._anchor_v = np.zeros((nnode, 3, 3)), np.zeros((nnode, 3))
        k, v = self._anchor_k, self._anchor_v
        nodes = self.tendons.end_node[on]  # one tendon per end node
        index, weight = self.tendons.anchors(on, node_pos, points, pvel, wraps, k, v, nodes)
        return k, v, on, index, weight

    def fibre_implicit(self, state: State, h: float) -> np.ndarray:
        """The fibre force's stiff parts over the step just taken, implicit
        (the trapezoid, :meth:`FibrePaths.implicit_step`, in place on ``state``). Returns
        ``(nvert, 3)`` their forces (those on kinematic vertices load the bones).

        The force-velocity damping is relative to the path nodes' velocities
        this step left the last time (before the volume projection), not to
        those at the step's start (after it): a muscle held isometric against its own
        volume is shortened a little by every step and lengthened back by the
        projection, and measured against the start rate that pair looked like
        a shortening that cut the force by up to 90 % (the biceps femoris'
        short head at 0 deg). The force itself uses ``f_V`` at the start rate."""
        path, tension, damping, stiffness = self._step
        anchor = self._anchor if self._tendons_pull else None
        extra, dt, self._vel_ref = self.fibres.implicit_step(
            path, tension, damping, stiffness, h, state.vert_pos, state.vert_vel, self._vel_ref,
            anchor=None if anchor is None else anchor[:2], rate_ext=self._rate_ext)
        self.last_tension = tension + dt
        self._node_force = self._node_force + extra
        if self._tendons_pull:  # the extra tension on the tendons
            self.last_tendon_loads = (self.last_tendon_loads
                                      + self.tendons.forces(dt, self._tendon_pull)[1])
            k, v, on, index, weight = anchor
            if len(on):  # the lateral stiffness' reaction on the anchors, shared as they are
                scale = h * (THETA * tension[self.tendons.muscle[on]])
                self.tendons.lateral_loads(self._anchor_ring, state.vert_vel, scale, k, v,
                                           self.tendons.end_node[on], index, weight,
                                           self.last_tendon_loads)
        return self.fibres.vertex_forces(extra)

    def slot_forces(self, state: State, control: Control, vert_pos=None) -> np.ndarray:
        """``(nslot_involved, 3)`` forces of the involved muscle slots on their
        vertices, N (at ``vert_pos``, by default the state's)."""
        x = state.vert_pos if vert_pos is None else vert_pos
        return self._slot_forces(x, state.cell_rot, control.slot_rest)

    def measure(self, state: State, control: Control, joint_frames, pins=None,
                load_pos=None, tendon_points=None, tendon_own=None) -> dict:
        """Tensions (N), joint torques (N m) and moment arms (m) of every muscle.

        Args:
            joint_frames: ``(points (njoint, 3), axes (njoint, 3))``: every
                moving joint's axis now (world).
            pins: optional ``(force on bone (npin, 3), point (npin, 3), muscle
                (npin,), body (npin,), end (npin,) 0 origin / 1 insertion)``
                of pinned ends.
            load_pos: ``(nvert, 3)`` where the last step's loads on the bones
                acted (its start; the simulators pass it), for the torques and
                the forces the bones receive; by default the state's positions.
            tendon_points: ``(npoint, 3)`` the tendons' points now (for the
                excursion arms; needed where there are tendons).
            tendon_own: per joint, ``(index, rate (k, 3))`` the tendon points
                that move on their bodies with it (coupled motions) and their
                world rates per radian, now and where the last loads acted:
                ``[(now, at_load), ...]``; None: none move.

        Returns per muscle ``(nmuscle,)``: ``tension`` (N: with the ``paper``
        model the mean of ``tension_origin`` and ``tension_insertion``, the
        end cells' pull on their end polygons; with ``hill`` the fibre force,
        which is both), ``force_at_origin`` / ``force_at_insertion`` (N, the
        force the muscle passes to its bones: through the pins where its ends
        are pinned; else, its fibre force and its cells' forces on the
        vertices riding on its origin's and its insertion's side); and per
        muscle and joint ``(nmuscle, njoint)``: ``torque`` (N m),
        ``moment_arm`` (m, torque over tension), ``insertion_arm`` (m, the
        insertion force's line-of-action moment arm, torque over the insertion
        force) and ``excursion_arm`` (m, ``-dL/dtheta`` of the path through the
        cross-section centroids and its tendon when the segments the joint
        moves turn and carry their vertices, the riding ones with their bone,
        the free ones with their frame body, their segment by height: the
        path's own moment arm, as a musculoskeletal model's path points fixed
        on segments give it); and ``fibre_length`` (m, :meth:`path_lengths`
        now, from the same pass over the paths).
        """
        x_load = state.vert_pos if load_pos is None else load_pos
        f = self.slot_forces(state, control, x_load)
        points, axes = (np.asarray(a, float).reshape(-1, 3) for a in joint_frames)
        n, nj = self.nmuscle, len(points)
        xr = x_load[self.model.slot_vert[self._riding_slots]]
        fr = f[self._pos_riding]
        torque = np.zeros((n, nj))
        excursion = np.zeros((n, nj))
        nm = self.fibres.node_muscle
        length, grad = self.fibres.lengths_and_gradient(state.vert_pos)
        td = self.tendons
        if td is not None:  # the tendons' unit pulls now, and their last loads
            node = self.tendon_ring @ state.vert_pos
            t_length, (pull_node, pull_pts) = td.lengths_and_pulls(node, tendon_points)
            grad[td.end_node] -= pull_node  # dL/dx of the end node: the tendon's too
            np.add.at(length, td.muscle, t_length - td.rest_length)  # as path_lengths
        compiled = self.fibres.backend == "numba"
        if compiled:  # the moments below in compiled sums (a frame's, not the step's)
            axial_moments = kernels.axial_moments
            rows = self._riding_rows()
            node_rows, origin = np.arange(len(nm)), np.zeros(3)
            neg_grad = -grad
        for j in range(nj):  # the moving joints (a handful)
            w = self._riding_joint[j]
            if compiled:
                owner, xrows, frows = rows[j]
                axial_moments(owner, x_load, xrows, f, frows, points[j], axes[j], torque[:, j])
            else:
                tau = cross_rows(xr[w] - points[j], fr[w]) @ axes[j]
                torque[:, j] = np.bincount(self._riding_owner[w], weights=tau, minlength=n)
            # the excursion moment arm -dL/dtheta: the path's change when the
            # distal segments turn by dtheta and carry their vertices (riding
            # ones by their bone, free ones by their frame body; the rest
            # held), sum over those vertices of ((x - p) x -dL/dx) . axis
            arm = (self._ring_moved[j] @ state.vert_pos
                   - self._ring_moved_share[j][:, None] * points[j])
            if compiled:
                axial_moments(nm, arm, node_rows, neg_grad, node_rows, origin, axes[j],
                              excursion[:, j])
            else:
                excursion[:, j] = np.bincount(nm, cross_rows(arm, -grad) @ axes[j], n)
            if self.hill is not None:  # fibre forces on the riding vertices it moves
                arm_load = (self._ring_joint[j] @ x_load
                            - self._ring_joint_share[j][:, None] * points[j])
                if compiled:
                    axial_moments(nm, arm_load, node_rows, self._node_force, node_rows, origin,
                                  axes[j], torque[:, j])
                else:
                    torque[:, j] += np.bincount(
                        nm, cross_rows(arm_load, self._node_force) @ axes[j], n)
            if td is not None:  # the tendons' points on the bodies it moves
                moved = self.joint_distal[j]
                now, at_load = (None, None) if tendon_own is None else tendon_own[j]
                excursion[:, j] += td.moments(pull_pts, tendon_points, points[j], axes[j], moved,
                                              now)
                torque[:, j] += td.moments(self.last_tendon_loads, self.last_tendon_points,
                                           points[j], axes[j], moved, at_load)
        if self.hill is None:
            fe = f[self._pos_end]
            ends = sum_rows(self._end_owner, fe, 2 * self.nmuscle)
            t_end = np.linalg.norm(ends, axis=1).reshape(self.nmuscle, 2)
            tension = t_end.mean(axis=1)
        at_origin, at_insertion = np.zeros(n), np.zeros(n)
        ins_torque = np.zeros((n, nj))
        if self.hill is not None:  # the fibre force, the same through every cross-section
            tension = self.last_tension.copy()  # a frame keeps its own (the set's is updated)
            t_end = np.stack([tension, tension], axis=1)
            # the loads on the bones, insertion and origin side: fibre and cells
            side = []
            for node_share, pos, owner, points_on in self._side_owners():
                total = (sum_rows(nm, self._node_force * node_share[:, None], n)
                         + sum_rows(owner, f[pos], n))
                if points_on is not None:  # the tendons' points' loads on this side
                    on, muscle_of = points_on
                    total += sum_rows(muscle_of, self.last_tendon_loads[on], n)
                side.append(np.linalg.norm(total, axis=1))
            at_insertion, at_origin = side
            ins_torque = torque.copy()
        if pins is not None:
            pf, pp, pm, pb, pe = pins
            org, ins = pe == 0, pe == 1
            for j in range(nj):
                pd = self.joint_distal[j][pb]
                tp = cross_rows(pp[pd] - points[j], pf[pd]) @ axes[j]
                torque[:, j] += np.bincount(pm[pd], weights=tp, minlength=n)
                ins_torque[:, j] = np.bincount(
                    pm[ins], weights=cross_rows(pp[ins] - points[j], pf[ins]) @ axes[j],
                    minlength=n)
            fmag = np.linalg.norm(pf, axis=1)
            at_origin = np.bincount(pm[org], weights=fmag[org], minlength=n)
            at_insertion = np.bincount(pm[ins], weights=fmag[ins], minlength=n)
        ins_arm = ratio_or_zero(ins_torque, at_insertion[:, None])  # 0 where none is known
        # a joint a muscle does not cross moves all of it rigidly: no excursion
        excursion = np.where(self.crosses, excursion, 0.0)
        arm = ratio_or_zero(torque, tension[:, None])
        return {"tension": tension, "tension_origin": t_end[:, 0],
                "tension_insertion": t_end[:, 1], "torque": torque, "moment_arm": arm,
                "force_at_origin": at_origin, "force_at_insertion": at_insertion,
                "insertion_arm": ins_arm, "excursion_arm": excursion, "fibre_length": length}

    def _riding_rows(self) -> list:
        """Per joint ``(muscle, vertex, slot position)`` of the riding slots it
        moves, for :meth:`measure`'s compiled torques (fixed at build: made once)."""
        if self._riding_rows_cache is None:
            verts = self.model.slot_vert[self._riding_slots]
            self._riding_rows_cache = [
                (np.ascontiguousarray(self._riding_owner[w]), np.ascontiguousarray(verts[w]),
                 np.ascontiguousarray(self._pos_riding[w])) for w in self._riding_joint]
        return self._riding_rows_cache

    def _side_owners(self) -> list:
        """Per side, insertion then origin: ``(node share (nnode,), slot
        positions, their muscles, (tendon points on the side, their muscles) or
        None)``, for :meth:`measure`'s loads on the bones (fixed at build:
        made once)."""
        if self._sides is None:
            td = self.tendons
            if td is not None:  # the tendons' points by their muscle's side
                tm = td.muscle[td.point_tendon]
                t_ins = self._insertion_side[tm, td.point_body]
            self._sides = []
            for k, (share, pos) in enumerate(((self._ring_insertion_share, self._pos_insertion),
                                              (self._ring_origin_share, self._pos_origin))):
                owner = self.cell_muscle[self.model.slot_cell[self._slots[pos]]]
                points_on = None
                if td is not None:
                    on = t_ins if k == 0 else ~t_ins
                    points_on = (on, tm[on])
                self._sides.append((share, pos, owner, points_on))
        return self._sides

    def path_lengths(self, vert_pos: np.ndarray, tendon_points=None) -> np.ndarray:
        """``(nmuscle,)`` length of each muscle's path through the centroids of
        its cells' cross-sections (belly end to belly end), m, plus, given the
        tendons' points ``(npoint, 3)``, how far its tendon is longer than at
        rest (a rigid tendon: the fibre length the exports report; pennation
        ignored)."""
        out = self.fibres.lengths(vert_pos)
        td = self.tendons
        if td is not None and tendon_points is not None:
            node = self.tendon_ring @ vert_pos
            np.add.at(out, td.muscle, td.lengths(node, tendon_points) - td.rest_length)
        return out

    def fleshy_origin_lengths(self, vert_pos: np.ndarray) -> np.ndarray:
        """``(nmuscle,)`` m: the length of each belly's path above its fleshy
        origin height (``mtu_top``; a segment across it counted by the share
        of its rest height above, exact for the straight segment): what its
        musculotendon length leaves out of the belly (0 for the others)."""
        if self._fleshy_share is None:
            return np.zeros(self.nmuscle)
        f = self.fibres
        return np.bincount(f.seg_muscle, self._fleshy_share * f.segment_lengths(vert_pos),
                           self.nmuscle)

    def mtu_lengths(self, vert_pos: np.ndarray, fibre_length: np.ndarray) -> np.ndarray:
        """``(nmuscle,)`` m: each musculotendon length, OpenSim's
        MuscleAnalysis ``Length``: the belly's path below its fleshy origin
        (:meth:`fleshy_origin_lengths`) and its tendons' paths, from the
        frame's ``fibre_length`` (:meth:`path_lengths` with the tendons)."""
        return fibre_length + self.tendon_rest_total - self.fleshy_origin_lengths(vert_pos)

    @property
    def tendon_rest_total(self) -> np.ndarray:
        """``(nmuscle,)`` each muscle's tendons' rest path lengths summed, m (0 without)."""
        out = np.zeros(self.nmuscle)
        if self.tendons is not None:
            np.add.at(out, self.tendons.muscle, self.tendons.rest_length)
        return out

    def surface_triangles(self, muscle: int) -> np.ndarray:
        """``(m, 3)`` vertex ids of muscle ``muscle``'s boundary triangles
        (outward; the surface :meth:`volumes` integrates over)."""
        return self._vol_tri[self._vol_owner == muscle]

    def volumes(self, vert_pos: np.ndarray) -> np.ndarray:
        """``(nmuscle,)`` current volume of every muscle, m^3."""
        if self.fibres.backend == "numba":  # the same sums, compiled
            out = np.zeros(self.nmuscle)
            kernels.signed_volumes(np.ascontiguousarray(vert_pos, float), self._vol_tri,
                                   self._vol_owner, out)
            return out
        return signed_volumes(vert_pos, self._vol_tri, self._vol_owner, self.nmuscle)
