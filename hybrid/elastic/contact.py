"""Contact: vertices kept out of rigid obstacles and off other tissue.

A penalty obstacle, an integrator's ``contact`` (see :mod:`hybrid.elastic.integrators`) is an
object with ``verts`` (candidate vertex ids) and ``forces(vert_pos)``
(``(ncand, 3)`` N on them); the integrators add the forces where the step's
explicit forces act and report the reaction as ``state.contact_force``.

:class:`CylinderContact` is the one penalty obstacle (the condyle wrapping
cylinder, :mod:`hybrid.skeleton.wrap`): a candidate inside a finite cylinder
(``r < R``, ``|along| <= half_length``) is pushed radially out by
``k_i (R - r)``. Vectorized over the candidates (numpy); the numba backend
evaluates the same formula in :func:`hybrid.elastic.kernels.cylinder_forces`.

The position-constraint contacts, swept between the volume constraint's
sweeps (:class:`hybrid.elastic.volume.VolumeConstraint`'s ``contact``; each
has ``verts``, ``begin(vert_pos)`` and ``sweep(vert_pos, inv_mass,
impulse)``): :class:`TissueContact`, the skin against the skin, and
:class:`FieldContact`, tissue vertices against rigid bodies given as signed
distance fields (:mod:`hybrid.elastic.distance`: the bones).
"""

from __future__ import annotations

import typing

import numpy as np

from . import kernels
from .kernels.bundles import ContactLaw, FieldCandidates, FieldGrids, FieldPairs, TrianglePairs
from .geometry import closest_on_triangles, solid_angles, sum_rows


class CylinderContact:
    """Penalty contact of candidate vertices with a cylinder (placed in the
    world; :meth:`place` moves it, and every :meth:`subset` with it).

    Args:
        point: ``(3,)`` a point on the axis, m. axis: ``(3,)`` its direction.
        radius: m. half_length: m, along the axis from ``point``.
        verts: ``(ncand,)`` candidate vertex ids.
        k: ``(ncand,)`` penalty stiffness per candidate, N/m.
        backend: ``"auto"``, ``"numpy"`` or ``"numba"`` (:mod:`hybrid.elastic.kernels`).
    """

    def __init__(self, point, axis, radius: float, half_length: float, verts, k,
                 backend: str = "auto", _frame=None):
        self.backend = kernels.resolve_backend(backend)
        #: ``(2, 3)`` the axis' point and unit direction, shared with the subsets
        self._frame = _frame if _frame is not None else np.zeros((2, 3))
        if _frame is None:
            self.place(point, axis)
        self.radius = float(radius)
        self.half_length = float(half_length)
        self.verts = np.ascontiguousarray(verts, np.int64)
        self.k = np.ascontiguousarray(k, float)
        if self.k.shape != self.verts.shape:
            raise ValueError("contact: one stiffness per candidate vertex is needed")

    @property
    def point(self) -> np.ndarray:
        return self._frame[0]

    @property
    def axis(self) -> np.ndarray:
        return self._frame[1]

    def place(self, point, axis) -> None:
        """Put the cylinder's axis through ``point`` along ``axis`` (world)."""
        axis = np.asarray(axis, float)
        self._frame[0] = point
        self._frame[1] = axis / np.linalg.norm(axis)

    def forces(self, vert_pos: np.ndarray) -> np.ndarray:
        """``(ncand, 3)`` penalty forces on the candidate vertices at ``vert_pos``, N."""
        if self.backend == "numba":
            out = np.empty((len(self.verts), 3))
            kernels.cylinder_forces(np.ascontiguousarray(vert_pos, dtype=float), self.verts,
                                    self.k, self.point, self.axis, self.radius, self.half_length,
                                    out)
            return out
        rel = np.take(vert_pos, self.verts, axis=0) - self.point
        along = rel @ self.axis
        radial = rel - along[:, None] * self.axis
        r = np.sqrt(np.einsum("ij,ij->i", radial, radial))
        depth = self.radius - r
        inside = (depth > 0) & (np.abs(along) <= self.half_length) & (r > 0)
        scale = np.where(inside, self.k * depth / np.where(r > 0, r, 1.0), 0.0)
        return scale[:, None] * radial

    def subset(self, keep: np.ndarray, vert_map: np.ndarray) -> "CylinderContact":
        """The candidates ``keep`` (``(ncand,)`` bool) on a sub-model whose vertex
        ``vert_map[v]`` is vertex ``v`` here."""
        verts = vert_map[self.verts[keep]]
        if np.any(verts < 0):
            raise ValueError("a contact candidate is not in the sub-model")
        return CylinderContact(self.point, self.axis, self.radius, self.half_length, verts,
                               self.k[keep], self.backend, _frame=self._frame)


# -- tissue against tissue ----------------------------------------------------
class ProjectionStage(typing.Protocol):
    """A position constraint swept with the volume constraint's sweeps
    (:class:`~hybrid.elastic.volume.VolumeConstraint` takes any number of
    them): :class:`TissueContact` and :class:`FieldContact`."""

    #: the candidate vertices it moves
    verts: np.ndarray
    #: the cells whose volume sweeps it follows (None: the cells holding its vertices)
    cells: np.ndarray | None
    #: ``"numpy"`` or ``"numba"``
    backend: str
    #: the slot of :func:`hybrid.elastic.kernels.project_stage` it takes in the
    #: compiled one-call stage (``"triangles"`` or ``"fields"``)
    stage_slot: str

    def begin(self, vert_pos: np.ndarray) -> None:
        """Before a projection: its pairs for the positions now."""

    def sweep(self, vert_pos: np.ndarray, inv_mass: np.ndarray, impulse: np.ndarray) -> None:
        """One sweep over its pairs, in place."""

    def kernel_args(self) -> tuple:
        """Its arrays for the compiled stage's slot."""

    def took_sweeps(self) -> None:
        """After the compiled stage swept it: its statistics brought up to date."""


class TissueContact:
    """Contact between parts of the body that were apart at rest, as
    position constraints projected with the volume constraint.

    Candidate vertices are kept outside a set of surface triangles (the
    simulators give the skin's vertices and triangles), one-sided: a candidate
    whose projection falls inside a triangle's face (grown by :attr:`FACE_TOL`)
    at a signed distance ``s`` along its outward normal with ``-depth < s <
    distance`` violates
    ``C = s - distance >= 0``. Each sweep (:meth:`sweep`, called by
    :class:`hybrid.elastic.volume.VolumeConstraint` between its own sweeps, so
    incompressible tissue and contact are resolved together) moves every
    violating pair apart, mass-weighted (``dl = -C / (w_p + sum_i b_i^2
    w_i)``: the candidate by ``w_p n dl``, corner ``i`` by ``-w_i b_i n dl``,
    ``b`` the projection's barycentric weights, ``w`` inverse masses, 0 on
    bone-riding vertices), Jacobi-style: all pairs from the sweep's start
    positions, each pair's ``dl`` divided by the most pairs any of its free
    vertices is in (so a vertex in several does not overshoot), so the numpy
    and numba backends agree to round-off. Each pair's impulses (``n dl`` and
    ``-b_i n dl``) sum to zero; the integrator turns them into the velocity
    correction (an inelastic contact: the approach velocity is removed) and,
    on bone-riding corners, into loads on the bones. No friction.

    Which pairs may touch: those farther than ``exclude`` apart at rest
    (point-triangle distance). What is close at rest (a triangle's own and
    neighbouring vertices, the skin over the muscle beneath it) is held
    together by the cells and the volume constraint; contact is for what
    meets only as the body moves: the back of the thigh against the calf.

    The sweeps run XPBD with a compliance: a pair acts as a spring of
    ``frequency`` on its effective mass along the normal, taken implicitly
    (``alpha = 1 / (w h)^2`` per unit inverse mass), so any stiffness is
    stable; a hard constraint (infinite frequency) fought the incompressible
    tissue squeezed behind the knee and the velocity correction turned the
    fight into a blow-up.

    Broad and near phase (:meth:`near_pairs`): sort and sweep (the candidates
    sorted along the axis they spread most on, the limb's; each triangle's
    box grown by the reach cut out of that order and tested on its other two
    sides: a few dozen candidates a triangle), and the pairs kept whose
    candidate is within ``-depth - slack < s < distance + slack`` with its
    projection inside the grown face or less than the slack outside it (numba,
    :func:`hybrid.elastic.kernels.near_contacts`; the numpy reference tests
    every pair). :meth:`begin` keeps such lists over the steps (a coarse
    one, and a fine one cut from it, each until two parts of the surface may
    have come nearer by its slack, each slab across the limb's own mean move
    taken out: :meth:`_moved`; every few steps while the knee bends fast,
    rarely after); the sweeps test every pair of the fine one. The rest-time exclusion is a
    sorted key list found once with scipy's k-d tree.

    Args:
        vert_rest: ``(nvert, 3)`` rest positions, m.
        verts: ``(ncand,)`` candidate vertex ids.
        tris: ``(ntri, 3)`` outward triangles (vertex ids).
        distance: contact distance, m (candidates are kept this far out).
        exclude: m. depth: m, how deep below a surface a candidate is still
            pushed back out (less than the tissue behind it).
        frequency: rad/s, the contact's stiffness (above). dt: the step, s.
    """

    #: m, how much closer than ``distance`` a pair may come during a step's sweeps
    SLACK = 0.002
    #: how far outside a face (barycentric) a vertex's projection still acts in
    #: a sweep: at an edge a vertex pushes on both triangles, so contact does
    #: not switch on and off as it slides across (without, the crease chattered
    #: and the knee held at 120 deg diverged)
    FACE_TOL = 0.05
    #: m/s, the fastest a pair pushes its vertices apart: a vertex found deep
    #: behind a face (it rose through ``depth`` from behind, or slid in from the
    #: side) is eased out over steps, not kicked out in one (which turned a
    #: 1-cm correction into 10 m/s and diverged the knee held at 120 deg)
    MAX_SPEED = 0.5
    #: m, the slacks of the fine and the coarse pair lists kept over steps (:meth:`begin`)
    MARGIN = 0.01
    COARSE = 0.02
    #: the most candidate-triangle pairs whose exclusion is also kept as a dense
    #: mask for the broad phase (a bit each: 2 MB; a larger surface searches
    #: each candidate's sorted row instead, the same pairs found)
    DENSE_EXCLUSION = 16_000_000

    def __init__(self, vert_rest, verts, tris, distance: float = 0.003, exclude: float = 0.04,
                 depth: float = 0.01, frequency: float = 2000.0, dt: float = 1e-3,
                 backend: str = "auto", cells=None):
        self.backend = kernels.resolve_backend(backend)
        self.verts = np.ascontiguousarray(verts, np.int64)
        self.tris = np.ascontiguousarray(tris, np.int64).reshape(-1, 3)
        if not (distance >= 0 and exclude >= 0 and depth > 0 and frequency > 0 and dt > 0):
            raise ValueError("contact: distance and exclude must be >= 0; depth, frequency "
                             "and dt > 0")
        self.distance, self.depth, self.exclude = float(distance), float(depth), float(exclude)
        #: XPBD compliance per unit inverse mass, ``1 / (w h)^2``
        self.compliance = 1.0 / (float(frequency) * float(dt)) ** 2
        #: m, the most a pair opens its gap in a step (:attr:`MAX_SPEED` times it)
        self.max_push = self.MAX_SPEED * float(dt)
        self._excluded = self._rest_pairs(np.asarray(vert_rest, float))
        self._free_all = None  # (ncand, ntri) the pairs not excluded, made by penetration
        # the same per candidate (CSR rows of sorted triangle ids) for the kernel
        nt = len(self.tris)
        self._excl_tri = np.ascontiguousarray(self._excluded % nt)
        self._excl_adr = np.searchsorted(self._excluded, np.arange(len(self.verts) + 1) * nt)
        # and as a dense mask, where it is small (the broad phase reads it for
        # every candidate in a triangle's box, most of them its own neighbours):
        # a row of bits per triangle (bit i of row t: candidate i), so that a
        # box's reads fall in one or two cache lines
        dense = len(self.verts) * nt <= self.DENSE_EXCLUSION
        self._excl_mask = np.zeros((0, 0), np.uint8)
        if dense:
            mask = np.zeros((nt, len(self.verts)), np.bool_)
            mask[self._excluded % nt, self._excluded // nt] = True
            self._excl_mask = np.ascontiguousarray(np.packbits(mask, axis=1, bitorder="little"))
        self._involved = np.unique(np.concatenate([self.verts, self.tris.ravel()]))
        self._slabs(np.asarray(vert_rest, float))
        # the surface's positions when the fine and the coarse pair lists were
        # made, and their slab pairs' allowances (:meth:`_allowance`)
        self._ref = self._coarse_ref = None
        self._coarse = (np.zeros(0, np.int64), np.zeros(0, np.int64))
        self.rebuilds = 0  # coarse pair lists made so far
        #: the cells whose volume sweeps this contact's follow
        #: (:class:`~hybrid.elastic.volume.VolumeConstraint`; None: those holding its vertices)
        self.cells = None if cells is None else np.asarray(cells, np.int64)
        self.active_v = self.active_t = np.zeros(0, np.int64)  # the pairs the sweeps look at
        #: after the last sweep: pairs closer than ``distance``, the deepest
        #: ``-s`` among them (m; -inf: none)
        self.touching, self.deepest = 0, -np.inf

    def _rest_pairs(self, rest) -> np.ndarray:
        """Sorted keys ``cand * ntri + tri`` of the pairs within ``exclude`` at rest
        (the candidates near each triangle's centroid found with a k-d tree,
        then the point-triangle distance)."""
        from scipy.spatial import cKDTree
        corners = rest[self.tris]
        cen = corners.mean(axis=1)
        rad = np.linalg.norm(corners - cen[:, None], axis=2).max(axis=1)
        lists = cKDTree(cen).query_ball_point(rest[self.verts], rad.max() + self.exclude)
        cand = np.repeat(np.arange(len(self.verts)), [len(x) for x in lists])
        tri = np.fromiter((t for x in lists for t in x), np.int64, len(cand))
        q = closest_on_triangles(rest[self.verts[cand]],
                                 *(rest[self.tris[tri, i]] for i in range(3)))
        close = np.linalg.norm(rest[self.verts[cand]] - q, axis=1) < self.exclude
        own = (self.tris[tri] == self.verts[cand][:, None]).any(axis=1)
        return np.sort(cand[close | own] * len(self.tris) + tri[close | own])

    def _free(self, key: np.ndarray) -> np.ndarray:
        """Which pair keys ``cand * ntri + tri`` are not excluded (any shape)."""
        if not len(self._excluded):
            return np.ones(np.shape(key), bool)
        i = np.minimum(np.searchsorted(self._excluded, key), len(self._excluded) - 1)
        return self._excluded[i] != key

    def near_pairs(self, vert_pos: np.ndarray, slack: float | None = None, among=None):
        """``(cand, tri)``: the pairs near contact at ``vert_pos`` (``-depth -
        slack < s < distance + slack``, the projection inside the face grown
        by :attr:`FACE_TOL` or less than ``slack`` outside that), not
        excluded, sorted (``slack`` default :attr:`SLACK`); with ``among``
        (``(cand, tri)``, sorted, none excluded) those of its pairs."""
        pos = np.ascontiguousarray(vert_pos, float)
        slack = self.SLACK if slack is None else float(slack)
        out, inn = self.distance + slack, self.depth + slack
        if self.backend == "numba":
            if among is None:
                return kernels.near_contacts(pos, self.verts, self.tris, out, inn, self._excl_adr,
                                             self._excl_tri, self._excl_mask, self.FACE_TOL, slack)
            cand, tri = among
            keep = kernels.near_among(pos, np.ascontiguousarray(self.verts[cand]), tri, self.tris,
                                      out, inn, self.FACE_TOL, slack)
            return cand[keep], tri[keep]
        # the reference: every candidate against every triangle (or the pairs given)
        if among is None:
            nc, nt = len(self.verts), len(self.tris)
            cand = np.repeat(np.arange(nc), nt)
            tri = np.tile(np.arange(nt), nc)
            free = self._free(cand * nt + tri)
            cand, tri = cand[free], tri[free]
        else:
            cand, tri = among
        s, bary, _ = _pair_geometry(pos, self.verts[cand], self.tris[tri])
        # the projection at most ``slack`` outside the face grown by FACE_TOL: ``w_i
        # >= -FACE_TOL - slack / h_i``, ``h_i = 2 A / l_i`` the height onto the
        # edge opposite corner i
        c = pos[self.tris[tri]]
        twice_area = np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1)
        edge = np.linalg.norm(c[:, [2, 0, 1]] - c[:, [1, 2, 0]], axis=2)  # opposite a, b, c
        with np.errstate(invalid="ignore"):
            near = ((s < out) & (s > -inn) & (twice_area > 0)
                    & ((bary + self.FACE_TOL) * twice_area[:, None] >= -slack * edge)
                    .all(axis=1))
        return cand[near], tri[near]

    def penetration(self, vert_pos: np.ndarray) -> np.ndarray:
        """``(ncand,)`` how deep each candidate lies inside another part of the
        surface, m (0: none). Of the triangles it may touch (those this contact
        does not exclude), a candidate is inside when (a) their winding number
        about it exceeds 3/4 (on its own stretch of a surface it sees about
        half of the rest; surrounded, pushed through another part, about 1)
        and (b) it lies behind the nearest of them (by its outward normal);
        the depth is its distance to that one. (a) alone flags the apex of a
        fold (the crease behind a flexed knee sees the fold's sides all round
        it, in front of them), (b) alone every vertex of a convex limb (behind
        the faces round the other side). For checks and reports (numpy; the
        numba backend in one compiled pass, :func:`hybrid.elastic.kernels.penetration`,
        ~10x faster, the same to round-off)."""
        pos = np.asarray(vert_pos, float)
        nc, nt = len(self.verts), len(self.tris)
        if self._free_all is None:  # the pairs not excluded (static)
            self._free_all = self._free(np.arange(nc)[:, None] * nt + np.arange(nt)[None, :])
        free = self._free_all
        if self.backend == "numba":
            out = np.empty(nc)
            kernels.penetration(np.ascontiguousarray(pos), self.verts, self.tris, free, out)
            return out
        a, b, c = (pos[self.tris[:, k]][None] for k in range(3))
        p = pos[self.verts][:, None]
        q = closest_on_triangles(p, a, b, c)  # (ncand, ntri, 3)
        dist = np.where(free, np.linalg.norm(p - q, axis=2), np.inf)
        near = dist.argmin(axis=1)
        t = self.tris[near]
        n = np.cross(pos[t[:, 1]] - pos[t[:, 0]], pos[t[:, 2]] - pos[t[:, 0]])
        with np.errstate(invalid="ignore", divide="ignore"):
            n /= np.linalg.norm(n, axis=1)[:, None]
        side = np.einsum("ij,ij->i", pos[self.verts] - q[np.arange(nc), near], n)
        wind = np.where(free, solid_angles(pos[self.verts], pos[self.tris]), 0.0).sum(axis=1)
        inside = np.isfinite(dist.min(axis=1)) & (side < 0) & (wind > 0.75)
        return np.where(inside, -side, 0.0)

    def begin(self, vert_pos: np.ndarray) -> None:
        """Before a step's sweeps: the pairs the sweeps look at (Verlet lists on
        two levels). A coarse list, :meth:`near_pairs` with a slack of
        :attr:`COARSE`, is kept over the steps until a candidate and a
        triangle's corner may have come nearer by that slack since it was made
        (:meth:`_moved`: then a pair found anew cannot have come from farther);
        the fine list the sweeps test, its pairs near with a slack of
        :attr:`MARGIN`, is cut from it the same way. The
        sweeps see the same pairs violating whatever the two slacks (the runs
        agree bit for bit); the slacks set only how often the lists are made."""
        pos = np.ascontiguousarray(vert_pos, float)
        if self._moved(pos, self._ref, self.MARGIN):
            surface = pos[self._involved]
            if self._moved(pos, self._coarse_ref, self.COARSE):
                self._coarse = self.near_pairs(pos, self.COARSE)
                self._coarse_ref = (surface, self._allowance(surface, self.COARSE))
                self.rebuilds += 1
            cand, tri = self.near_pairs(pos, self.MARGIN, among=self._coarse)
            self.active_v = np.ascontiguousarray(self.verts[cand])
            self.active_t = np.ascontiguousarray(tri)
            self._ref = (surface, self._allowance(surface, self.MARGIN))
            self._count = np.zeros(len(pos), np.int64)
            self._scratch = np.zeros((len(self.active_v), 8))  # column 7: the multipliers
        else:
            self._fresh_multipliers()

    #: m, the thickness of the slabs (across the limb, at rest) whose own moves
    #: the lists' check takes out (:meth:`_moved`)
    SLAB = 0.05

    def _slabs(self, rest: np.ndarray) -> None:
        """The surface cut into slabs across the axis it spreads most on at rest
        (the limb's): per involved vertex its slab, whether it is a candidate,
        and per slab the corners of the triangles whose first corner is in it
        (CSR, into :attr:`_involved`)."""
        x = rest[self._involved]
        axis = int(np.argmax(np.ptp(x, axis=0))) if len(x) else 0
        cut = np.floor((x[:, axis] - (x[:, axis].min() if len(x) else 0.0))
                       / self.SLAB).astype(np.int64)
        _, self._slab = np.unique(cut, return_inverse=True)
        self._slab = np.ascontiguousarray(self._slab.ravel(), np.int64)
        nb = int(self._slab.max()) + 1 if len(x) else 0
        self._slab_cand = np.ascontiguousarray(np.isin(self._involved, self.verts))
        corner = np.searchsorted(self._involved, self.tris)  # (ntri, 3) into involved
        self._slab_tris = np.ascontiguousarray(corner)
        owner = np.repeat(self._slab[corner[:, 0]], 3)
        key = np.unique(owner * len(self._involved) + corner.ravel())
        self._slab_tri_corner = np.ascontiguousarray(key % max(len(self._involved), 1))
        self._slab_tri_adr = np.searchsorted(key // max(len(self._involved), 1),
                                             np.arange(nb + 1)).astype(np.int64)
        self._nslab = nb

    def _allowance(self, surface: np.ndarray, slack: float) -> np.ndarray:
        """``(nslab, nslab)``: how far a candidate of slab ``a`` and a corner of
        slab ``b`` may come nearer (besides the slabs' moves) before a list of
        ``slack`` made at ``surface`` (the involved vertices' places) may miss
        a pair: ``slack`` (the classic Verlet bound: two vertices each moving
        half of it), or, for slabs that were far apart, their boxes' gap less
        the farthest a near pair's vertex can be from its triangle
        (``max(distance, depth) + 2 slack + FACE_TOL`` times the longest edge)."""
        reach = max(self.distance, self.depth) + 2.0 * slack
        nb = self._nslab
        allow = np.empty((nb, nb))
        if self.backend == "numba":
            kernels.slab_allowance(surface, self._slab, self._slab_cand, self._slab_tri_adr,
                                   self._slab_tri_corner, self._slab_tris, float(slack),
                                   float(reach), self.FACE_TOL, allow)
            return allow
        corners = surface[self._slab_tris]
        reach += self.FACE_TOL * np.linalg.norm(corners - np.roll(corners, 1, axis=1),
                                                axis=2).max(initial=0.0)
        # the numpy reference: the slabs' boxes (an empty slab's is inverted:
        # no gap, and the check passes it over)
        lo_c, hi_c = np.full((nb, 3), np.inf), np.full((nb, 3), -np.inf)
        cand = self._slab_cand
        np.minimum.at(lo_c, self._slab[cand], surface[cand])
        np.maximum.at(hi_c, self._slab[cand], surface[cand])
        lo_t, hi_t = np.full((nb, 3), np.inf), np.full((nb, 3), -np.inf)
        tri_slab = np.repeat(np.arange(nb), np.diff(self._slab_tri_adr))
        np.minimum.at(lo_t, tri_slab, surface[self._slab_tri_corner])
        np.maximum.at(hi_t, tri_slab, surface[self._slab_tri_corner])
        gap = np.maximum(0.0, np.maximum(lo_c[:, None] - hi_t[None], lo_t[None] - hi_c[:, None]))
        gap = np.linalg.norm(np.where(np.isfinite(gap), gap, 0.0), axis=2)
        allow[:] = np.maximum(slack, gap - reach)
        return allow

    def _moved(self, pos: np.ndarray, ref, slack: float) -> bool:
        """Whether the surface may have moved, since ``ref`` (``(its places then,
        the slab pairs' allowances)``; None: no list yet), enough for a list of
        ``slack`` made then to miss a pair: the surface cut into slabs across
        the limb, each slab's mean move taken out of its vertices' (a shank
        swinging moves all its slabs alike, which the old test, some vertex
        moving ``slack / 2``, took for a change every few steps), a candidate
        and a corner can have come nearer by at most their slabs' most moved
        vertices' moves besides plus the two slabs' mean moves' difference
        (:func:`hybrid.elastic.kernels.moved_beyond`; :meth:`_allowance`)."""
        if ref is None:
            return True
        surface, allow = ref
        if self.backend == "numba":
            return bool(kernels.moved_beyond(pos, self._involved, surface, self._slab,
                                             self._slab_cand, self._slab_tri_adr,
                                             self._slab_tri_corner, allow))
        nb = self._nslab
        d = pos[self._involved] - surface
        u = sum_rows(self._slab, d, nb)
        u /= np.maximum(np.bincount(self._slab, minlength=nb), 1)[:, None]
        e = np.linalg.norm(d - u[self._slab], axis=1)
        dv = np.full(nb, -np.inf)
        np.maximum.at(dv, self._slab[self._slab_cand], e[self._slab_cand])
        dt = np.full(nb, -np.inf)
        np.maximum.at(dt, np.repeat(np.arange(nb), np.diff(self._slab_tri_adr)),
                      e[self._slab_tri_corner])
        du = np.linalg.norm(u[:, None] - u[None], axis=2)
        with np.errstate(invalid="ignore"):
            need = (dv[:, None] + dt[None] + du) * (1.0 + 1e-9)
        on = np.isfinite(need)
        return bool((need[on] >= allow[on]).any())

    def _fresh_multipliers(self) -> None:
        self._scratch[:, 7] = 0.0

    def sweep(self, vert_pos: np.ndarray, inv_mass: np.ndarray, impulse: np.ndarray) -> None:
        """One Jacobi pass over the near pairs, in place on ``vert_pos``;
        ``impulse`` (``(nvert, 3)``, kg m) gets each move's ``n dl`` terms."""
        stat = np.array([0.0, -np.inf])
        if self.backend == "numba":
            kernels.project_contacts(vert_pos, inv_mass, *self._pairs_and_law(), self._count,
                                     self._scratch, impulse, stat)
        else:
            lam = self._scratch[:, 7].copy()
            _project_contacts_numpy(vert_pos, inv_mass, self.active_v, self.tris[self.active_t],
                                    self.distance, self.depth, self.FACE_TOL, self.max_push,
                                    self.compliance, lam, impulse, stat)
            self._scratch[:, 7] = lam
        self.touching, self.deepest = int(stat[0]), float(stat[1])

    #: the slot of :func:`hybrid.elastic.kernels.project_stage` its sweeps take
    stage_slot = "triangles"

    def kernel_args(self) -> tuple:
        """A projection's sweeps as :func:`hybrid.elastic.kernels.project_stage`
        runs them (numba backend; after :meth:`begin`): what :meth:`sweep`
        passes its kernel, the last sweep's counts left for :meth:`took_sweeps`."""
        self._stat = np.array([0.0, -np.inf])
        return (*self._pairs_and_law(), self._count, self._scratch, self._stat)

    def _pairs_and_law(self) -> tuple:
        """The active pairs and the contact's law as the kernels take them (numba)."""
        return (tuple(TrianglePairs(self.active_v, self.active_t, self.tris)),
                tuple(ContactLaw(float(self.distance), float(self.depth), float(self.FACE_TOL),
                                 float(self.max_push), float(self.compliance))))

    def took_sweeps(self) -> None:
        """After :func:`~hybrid.elastic.kernels.project_stage`: :attr:`touching`
        and :attr:`deepest` of its last sweep, as :meth:`sweep` leaves them."""
        self.touching, self.deepest = int(self._stat[0]), float(self._stat[1])


def _pair_geometry(pos, pair_v, corners):
    """Per pair: the signed distance ``s`` of the vertex along its triangle's unit
    normal ``n``, its projection's barycentric weights ``(npair, 3)`` and ``n``."""
    p, a, b, c = pos[pair_v], pos[corners[:, 0]], pos[corners[:, 1]], pos[corners[:, 2]]
    e1, e2 = b - a, c - a
    n = np.cross(e1, e2)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / np.linalg.norm(n, axis=1)[:, None]
        r = p - a
        s = np.einsum("ij,ij->i", r, n)
        q = r - s[:, None] * n
        d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((e1, e1), (e1, e2), (e2, e2)))
        d20, d21 = np.einsum("ij,ij->i", q, e1), np.einsum("ij,ij->i", q, e2)
        den = d00 * d11 - d01 * d01
        wb = (d11 * d20 - d01 * d21) / den
        wc = (d00 * d21 - d01 * d20) / den
    return s, np.stack([1.0 - wb - wc, wb, wc], axis=1), n


def _project_contacts_numpy(pos, inv_mass, pair_v, corners, distance, depth, face_tol,
                            max_push, compliance, lam, impulse, stat):
    """:meth:`TissueContact.sweep`'s numpy reference (of
    :func:`hybrid.elastic.kernels.project_contacts`); ``lam (npair,)`` the
    multipliers so far this step, updated."""
    if not len(pair_v):
        return
    s, bary, n = _pair_geometry(pos, pair_v, corners)
    ends = np.concatenate([pair_v[:, None], corners], axis=1)  # (npair, 4)
    coef = np.concatenate([np.ones((len(s), 1)), -bary], axis=1)  # dC/dx_i = coef_i n
    w = inv_mass[ends]
    denom = np.einsum("ij,ij->i", coef * coef, w)
    on = ((s < distance) & (s > -depth) & (bary >= -face_tol).all(axis=1) & (denom > 0)
          & np.isfinite(s))
    if not on.any():
        return
    ends, coef, w = ends[on], coef[on], w[on]
    free = w > 0
    count = np.bincount(ends[free], minlength=len(pos))
    most = np.where(free, count[ends], 0).max(axis=1)
    alpha = compliance * denom[on]
    dl = (-(s[on] - distance) - alpha * lam[on]) / (denom[on] + alpha) / most
    dl = np.minimum(dl, np.maximum(max_push / denom[on] - lam[on], 0.0))
    lam[on] += dl
    push = (coef * dl[:, None])[:, :, None] * n[on][:, None, :]  # (non, 4, 3): g_i dl
    ends, w, push = ends.ravel(), w.ravel(), push.reshape(-1, 3)
    for d in range(3):
        pos[:, d] += np.bincount(ends, push[:, d] * w, len(pos))
        impulse[:, d] += np.bincount(ends, push[:, d], len(pos))
    stat[0] = on.sum()
    stat[1] = float((-s[on]).max())


class FieldContact:
    """Candidate vertices kept outside rigid bodies (the bones), each body's
    surface a :class:`~hybrid.elastic.distance.DistanceField` in its rest
    frame, as position constraints swept with the volume constraint (like
    :class:`TissueContact`, and through the same ``begin``/``sweep``).

    A candidate at ``x`` against field ``f`` posed by ``(R, o)`` (the body's
    rotation and origin now; ``c`` its origin at rest) is read at ``y = R^T (x -
    o) + c``; where ``phi(y) < distance`` it violates ``C = phi - distance >=
    0`` and each sweep moves it by ``w n dl`` along the field's unit gradient
    ``n = R grad phi / |grad phi|``, ``dl = (-C - alpha lam) / (w + alpha)``
    (XPBD, ``alpha = compliance w``: a spring of ``frequency`` on the vertex's
    mass, as in :class:`TissueContact`; ``lam`` the pair's multiplier this
    step). The body is not moved: its share is the reaction ``-n dl`` (kg m;
    over ``h^2`` the force the bone receives at the vertex), summed per pair
    in :attr:`reaction` over a projection's sweeps. Jacobi over the pairs (all
    from a sweep's start positions, a vertex in several pairs taking each
    ``dl`` over that count), so the numpy and numba backends agree to
    round-off. No friction.

    Which pairs, and how far: a candidate nearer a surface at rest than
    ``distance`` is kept only as far out as it was (``phi_rest``; the fat's
    inner side lies on its bone), and one deeper inside than ``exclude`` at
    rest is left out of that field (the anatomy's own overlap, which the cells
    hold as it is). :meth:`begin` keeps a list of the pairs near the surface
    over the projections (a Verlet list, made anew only when a pair left out
    may have come near: rarely, as the fat moves little in its bones' frames).

    Args:
        fields: the bodies' :class:`~hybrid.elastic.distance.DistanceField`,
            in rest (world) coordinates.
        rest_origin: ``(nfield, 3)`` each field's body origin at rest.
        vert_rest: ``(nvert, 3)`` rest positions. verts: ``(ncand,)`` candidates.
        distance: m, how far out the candidates are kept. exclude: m (above).
        frequency: rad/s. dt: the step the sweeps run in, s.
    """

    #: m, how much farther out than its keeping distance a pair is still swept
    SLACK = 0.01
    #: m, the pair list's slack over the projections (:meth:`begin`)
    MARGIN = 0.01

    def __init__(self, fields, rest_origin, vert_rest, verts, distance: float = 0.003,
                 exclude: float = 0.005, frequency: float = 2000.0, dt: float = 1e-3,
                 backend: str = "auto", cells=None):
        self.backend = kernels.resolve_backend(backend)
        if not (distance >= 0 and exclude >= 0 and frequency > 0 and dt > 0):
            raise ValueError("field contact: distance and exclude must be >= 0; frequency "
                             "and dt > 0")
        self.fields = list(fields)
        nf = len(self.fields)
        self.rest_origin = np.asarray(rest_origin, float).reshape(nf, 3)
        self.verts = np.ascontiguousarray(verts, np.int64)
        self.distance, self.exclude = float(distance), float(exclude)
        self.compliance = 1.0 / (float(frequency) * float(dt)) ** 2
        # the fields packed for the kernel: values end to end, per field its
        # grid origin, spacing, shape and offset
        self._values = np.ascontiguousarray(np.concatenate([f.values.ravel() for f in self.fields])
                                            if nf else np.zeros(0))
        self._grid = np.array([[*f.origin, f.spacing] for f in self.fields], float).reshape(nf, 4)
        self._shape = np.array([f.shape for f in self.fields], np.int64).reshape(nf, 3)
        self._offset = np.concatenate([[0], np.cumsum(np.prod(self._shape, axis=1))[:-1]]
                                      ).astype(np.int64)
        #: ``(nfield, 4, 3)`` per field: rows 0-2 the body's rotation ``R``, row 3 ``t``
        #: (``y = R^T x + t``)
        self.pose = np.zeros((nf, 4, 3))
        self.place(np.repeat(np.eye(3)[None], nf, axis=0), self.rest_origin)
        rest = np.asarray(vert_rest, float)[self.verts]
        phi = np.full((len(rest), nf), np.inf)
        for f, field in enumerate(self.fields):  # a handful of bones
            inside = field.contains(rest)
            if inside.any():
                phi[inside, f] = field.sample(rest[inside])[0]
        #: ``(ncand, nfield)`` which pairs may touch, and how far out each is kept, m
        self.free = np.ascontiguousarray(phi > -self.exclude)
        self.keep = np.minimum(self.distance, phi)
        self._clearance = np.array([f.clearance for f in self.fields], float)
        #: per field, the bound on its change over a move's L1 norm
        #: (:attr:`~hybrid.elastic.distance.DistanceField.slope`)
        self._slope = np.array([f.slope for f in self.fields], float)
        self._grids = tuple(FieldGrids(self._values, self._grid, self._shape, self._offset,
                                       self._slope))
        # every pair's last reading of its field (numba): where, in the field's
        # frame, and what (NaN: none yet)
        self._pair_ref_y = np.zeros((len(self.verts), nf, 3))
        self._pair_ref_phi = np.full((len(self.verts), nf), np.nan)
        self.pair_v = self.pair_f = np.zeros(0, np.int64)
        self.pair_d = np.zeros(0)
        self.reaction = np.zeros((0, 3))
        self._lam = np.zeros(0)
        self._local = None  # the candidates in the fields' frames when the list was made
        self.rebuilds = 0  # pair lists made so far
        #: the cells whose volume sweeps this contact's follow (as :class:`TissueContact`'s)
        self.cells = None if cells is None else np.asarray(cells, np.int64)
        #: after the last sweep: pairs closer than ``distance``, the deepest ``-phi`` (m)
        self.touching, self.deepest = 0, -np.inf

    def place(self, rot, origin) -> None:
        """Pose the fields: ``rot (nfield, 3, 3)`` and ``origin (nfield, 3)`` their
        bodies' rotations and origins now (world)."""
        rot = np.asarray(rot, float)
        self.pose[:, :3] = rot
        self.pose[:, 3] = self.rest_origin - np.einsum("fji,fj->fi", rot, np.asarray(origin, float))

    def place_ahead(self, poses, bodies, ahead: float) -> None:
        """Pose the fields ``ahead`` s past their bodies' ``poses`` (``(rot, origin,
        omega, vel)``, every body's, world): each body turned on by its angular
        velocity, moved on by its velocity; ``bodies (nfield,)`` each field's."""
        rot, origin, omega, vel = (np.ascontiguousarray(a, float) for a in poses)
        if self.backend == "numba":
            kernels.pose_ahead(rot, origin, omega, vel, bodies, float(ahead), self.rest_origin,
                               self.pose)
            return
        from .rotation import rodrigues
        self.place(rodrigues(ahead * omega[bodies]) @ rot[bodies],
                   origin[bodies] + ahead * vel[bodies])

    def local(self, points, field: int) -> np.ndarray:
        """``(n, 3)`` world ``points`` in field ``field``'s frame."""
        return np.asarray(points, float) @ self.pose[field, :3] + self.pose[field, 3]

    def begin(self, vert_pos: np.ndarray) -> None:
        """Before a projection's sweeps: the pairs swept, those whose candidate
        lies less than :attr:`SLACK` farther out than it is kept (``phi <
        keep + SLACK``; no sweep moves a vertex that far), their multipliers
        and reactions zeroed.

        They are cut from a Verlet list kept over the projections: the pairs
        less than :attr:`SLACK` + :attr:`MARGIN` farther out (outside a
        field's grid ``phi`` taken as the field's :attr:`clearance
        <hybrid.elastic.distance.DistanceField.clearance>`), made anew only
        when a pair left out may have come within :attr:`SLACK`: when one's
        move in its field's frame since then, its L1 norm times the field's
        :attr:`~hybrid.elastic.distance.DistanceField.slope` (which bounds the
        trilinear field's change), reaches its ``phi - keep - SLACK`` then
        (numba, :func:`hybrid.elastic.kernels.field_list_holds`).

        Reads of the fields (numba): every pair keeps its last reading (where
        and what), and where that reading and the same bound decide a test --
        listed or not, cut or not, violating or not in a sweep -- the field is
        not read (most pairs, most projections: the fat moves little in its
        bones' frames; exact with the fields' slope of 1,
        :meth:`~hybrid.elastic.distance.DistanceField.from_surface`). The
        sweeps see the same pairs whatever :attr:`MARGIN` and whichever reads
        the bounds spare (the runs agree bit for bit, tested); they set only
        how often the list is made and the fields read."""
        pos = np.ascontiguousarray(vert_pos, float)
        if not self._list_holds(pos):
            self._make_list(pos)
        # the projection's pairs: those of the list now within SLACK
        if self.backend == "numba":
            b = self._cut
            k = kernels.field_cut(pos, tuple(FieldPairs(*self._listed, self._ref_y,
                                                        self._ref_phi)),
                                  self._grids, self.pose, self.SLACK, tuple(FieldPairs(*b[:5])),
                                  b[5], b[6])
            # views of the list's buffers (:attr:`reaction` is one: copy it to keep it)
            self.pair_v, self.pair_f, self.pair_d = b[0][:k], b[1][:k], b[2][:k]
            self._sweep_ref = (b[3][:k], b[4][:k])  # which the sweeps go on updating
            self._lam, self.reaction = b[5][:k], b[6][:k]
            self._scratch = self._cut_scratch[:k]
            return
        lv, lf, ld = self._listed
        near = np.zeros(len(lv), bool)
        for f, field in enumerate(self.fields):  # a handful of bones
            on = np.flatnonzero(lf == f)
            near[on] = field.sample(self.local(pos[lv[on]], f))[0] < ld[on] + self.SLACK
        self.pair_v, self.pair_f, self.pair_d = (np.ascontiguousarray(a[near])
                                                 for a in self._listed)
        self.reaction = np.zeros((len(self.pair_v), 3))
        self._lam = np.zeros(len(self.pair_v))

    def _make_list(self, pos: np.ndarray) -> None:
        nc, nf = len(self.verts), len(self.fields)
        gap, local = np.empty((nc, nf)), np.empty((nc, nf, 3))
        if self.backend == "numba":
            listed, min_gap = np.empty((nc, nf), np.bool_), np.empty(nc)
            cands = tuple(FieldCandidates(self.verts, self.free, self.keep, self._clearance,
                                    float(self.SLACK), float(self.MARGIN)))
            lv, lf, ld, self._ref_y, self._ref_phi = kernels.field_gaps(
                pos, cands, self._grids, self.pose, self._pair_ref_y, self._pair_ref_phi, gap,
                local, listed, min_gap)
            #: the list: its pairs' vertices, fields and keeping distances; and
            #: (``_ref_y``, ``_ref_phi``) each one's last reading, where (field
            #: frame) and what (NaN: none, outside the grid): with the field's
            #: slope they bound ``phi`` after a move, so that the cut and the
            #: sweeps read only the pairs whose outcome the bound leaves open
            self._listed = (lv, lf, ld)
        else:
            x = pos[self.verts]
            for f, fl in enumerate(self.fields):  # a handful of bones
                local[:, f] = y = self.local(x, f)
                phi = np.full(nc, self._clearance[f])
                inside = fl.contains(y)
                if inside.any():
                    phi[inside] = fl.sample(y[inside])[0]
                gap[:, f] = np.where(self.free[:, f], phi - self.keep[:, f] - self.SLACK, np.inf)
            listed = gap < self.MARGIN
            gap[listed] = np.inf
            min_gap = gap.min(axis=1, initial=np.inf)
            field, cand = np.nonzero(listed.T)  # field by field, candidates in order
            self._listed = (self.verts[cand], field, self.keep[cand, field])
        # the cut's buffers, as long as the list: its pairs' vertices, fields,
        # keeping distances, readings, multipliers and reactions (and scratch)
        n = len(self._listed[0])
        self._cut = (np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n),
                     np.empty((n, 3)), np.empty(n), np.empty(n), np.empty((n, 3)))
        self._cut_scratch = np.empty((n, 4))
        self._count = np.zeros(len(pos), np.int64)
        # for the list's check: the left-out pairs' gaps, where their candidates were
        self._gap, self._local, self._min_gap = gap, local, min_gap
        # and for the check's bound: the candidates' and the fields' places then
        self._world0 = np.ascontiguousarray(pos[self.verts])
        self._pose0 = self.pose.copy()
        self._reach = float(np.sqrt(np.einsum("ij,ij->i", self._world0, self._world0)).max(
            initial=0.0))
        self.rebuilds += 1

    def _list_holds(self, pos: np.ndarray) -> bool:
        """Whether no pair left out of the list can have come within :attr:`SLACK`."""
        if self._local is None:
            return False
        if self.backend == "numba":
            return bool(kernels.field_list_holds(pos, self.verts, self.pose, self._local,
                                                 self._gap, self._world0, self._pose0, self._reach,
                                                 self._min_gap, self._slope))
        x = pos[self.verts]
        moved = np.stack([self._slope[f] * np.abs(self.local(x, f) - self._local[:, f]).sum(axis=1)
                          for f in range(len(self.fields))], axis=1)
        return bool((moved * (1.0 + 1e-9) + 1e-15 < self._gap).all())

    def sweep(self, vert_pos: np.ndarray, inv_mass: np.ndarray, impulse: np.ndarray) -> None:
        """One Jacobi pass over the pairs, in place on ``vert_pos``; ``impulse``
        gets each move's ``n dl`` (kg m), :attr:`reaction` its opposite."""
        stat = np.array([0.0, -np.inf])
        if self.backend == "numba":
            kernels.project_fields(vert_pos, inv_mass, self._pairs(), self._grids, self.pose,
                                   self.compliance, self._lam, self._count, self._scratch,
                                   impulse, self.reaction, stat)
        else:
            self._sweep_numpy(vert_pos, inv_mass, impulse, stat)
        self.touching, self.deepest = int(stat[0]), float(stat[1])

    #: the slot of :func:`hybrid.elastic.kernels.project_stage` its sweeps take
    stage_slot = "fields"

    def kernel_args(self) -> tuple:
        """A projection's sweeps as :func:`hybrid.elastic.kernels.project_stage`
        runs them (numba backend; after :meth:`begin`): what :meth:`sweep`
        passes its kernel, the last sweep's counts left for :meth:`took_sweeps`."""
        self._stat = np.array([0.0, -np.inf])
        return (self._pairs(), self._grids, self.pose, float(self.compliance), self._lam,
                self._count, self._scratch, self.reaction, self._stat)

    def _pairs(self):
        """The projection's pairs as the kernels take them (numba; after :meth:`begin`)."""
        return tuple(FieldPairs(self.pair_v, self.pair_f, self.pair_d, *self._sweep_ref))

    def took_sweeps(self) -> None:
        """After :func:`~hybrid.elastic.kernels.project_stage`: :attr:`touching`
        and :attr:`deepest` of its last sweep, as :meth:`sweep` leaves them."""
        self.touching, self.deepest = int(self._stat[0]), float(self._stat[1])

    def _sweep_numpy(self, vert_pos, inv_mass, impulse, stat) -> None:
        """:meth:`sweep`'s numpy reference (of :func:`hybrid.elastic.kernels.project_fields`)."""
        if not len(self.pair_v):
            return
        phi = np.empty(len(self.pair_v))
        grad = np.empty((len(self.pair_v), 3))
        for f, field in enumerate(self.fields):  # a handful of bones
            on = self.pair_f == f
            if on.any():
                phi[on], g = field.sample(self.local(vert_pos[self.pair_v[on]], f))
                grad[on] = g @ self.pose[f, :3].T  # to world
        norm = np.linalg.norm(grad, axis=1)
        w = inv_mass[self.pair_v]
        on = (phi < self.pair_d) & (norm > 0) & (w > 0)
        if not on.any():
            return
        v, n = self.pair_v[on], grad[on] / norm[on, None]
        count = np.bincount(v, minlength=len(vert_pos))
        alpha = self.compliance * w[on]
        dl = (-(phi[on] - self.pair_d[on]) - alpha * self._lam[on]) / (w[on] + alpha) / count[v]
        self._lam[on] += dl
        push = n * dl[:, None]
        for d in range(3):
            vert_pos[:, d] += np.bincount(v, push[:, d] * w[on], len(vert_pos))
            impulse[:, d] += np.bincount(v, push[:, d], len(vert_pos))
        self.reaction[on] -= push
        stat[0] = on.sum()
        stat[1] = float((-phi[on]).max())
