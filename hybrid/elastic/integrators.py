"""Time integrators of the elastic layer: one interface, chosen by name.

``make_integrator(name, model, dt, ...)`` returns an object whose
``step(state, control)`` advances ``state`` by ``dt`` in place (like
``mj_step`` on ``mjData``). All three share:

* forces: eq. (3) restoring forces + gravity ``m g`` + ``control.vert_force``;
* optional mass-proportional damping ``-alpha m (v - control.damping_vel)``
  (``damping = alpha`` in 1/s, default 0: none; ``damping_vel`` None: the
  absolute velocity);
* kinematic vertices set to ``control.kin_pos``/``kin_vel`` at the end of the
  step;
* ``state.vert_force``/``kin_force`` from the force
  evaluation that acted during the step: at the start positions for the
  explicit schemes, at the end positions for ``implicit`` (backward Euler).
  ``kin_force`` is what a bone riding those vertices receives over the step,
  so momentum passes between the layers exactly;
* optional ``anchors`` (:mod:`hybrid.elastic.anchors`): targets
  ``control.anchor_target`` at the step's start moving with
  ``control.anchor_vel``; their reaction is ``state.anchor_force``;
* optional ``contact``: a penalty obstacle with ``verts`` (candidate
  vertices) and ``forces(vert_pos)`` (:mod:`hybrid.elastic.contact`),
  evaluated at the step's start positions; its reaction is
  ``state.contact_force``;
* ``control.after_step`` (if set) at the end of every step, then the optional
  ``volume``: a :class:`~hybrid.elastic.volume.VolumeConstraint`
  projected at the end of every step (kinematic vertices already at
  ``control.kin_pos``), with the velocity correction ``v += dx / h``; its
  force ``m dx / h^2`` (free vertices) and reaction (kinematic ones) are
  added to ``state.vert_force``/``kin_force``;
* the per-step :class:`~hybrid.elastic.diagnostics.DivergenceCheck`.

Schemes (``h = dt``, ``f`` the total force, ``m`` the lumped mass):

``paper``       eqs. (1)-(2) as printed: ``v' = v + h f(x)/m``, ``x' = x + h v``
                (forward Euler; old velocity in the position update).
``symplectic``  semi-implicit Euler: ``v' = v + h f(x)/m``, ``x' = x + h v'``.
                With ``stiff_substeps = n > 1`` it is multirate
                (:class:`MultirateSymplectic`): the stiff cells' forces are
                subcycled ``n`` times within the step.
``implicit``    backward Euler solved by projective dynamics (Bouaziz et al.
                2014): each cell's energy ``k/2 sum_i |x_i - c - Q R0_i|^2`` is a
                projective constraint. A *local* step finds every cell's ``Q``
                (the rotation of eq. 3), a *global* step solves the linear
                system ``(M/h^2 + alpha M/h + L) x = rhs`` with ``L = D^T K D``.
                The matrix is constant while the set of kinematic vertices is
                fixed, so it is factorised once (scipy SuperLU); rest-shape
                changes only move the right-hand side. Iterations stop at
                ``max_iterations`` or when no vertex moved more than ``tol`` (m).
"""

from __future__ import annotations

import abc

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import kernels
from .contact import CylinderContact
from .diagnostics import DivergenceCheck, DivergenceError, check_step, stiffness_matrix
from .forces import ForceEvaluator
from .kernels import resolve_backend
from .kernels.bundles import AnchorSplit, CylinderSplit, MultirateParts, StepInputs, StepState
from .model import CellModel
from .partition import stiff_cells, submodel
from .state import Control, State

INTEGRATORS = ("paper", "symplectic", "implicit")


class Integrator(abc.ABC):
    """Base class: settings common to every scheme.

    Args:
        model: the cell model.
        dt: time step, s (> 0).
        damping: mass-proportional damping rate alpha, 1/s (>= 0).
        rotation_iterations: passes of the warm-started rotation refinement per
            force evaluation. Two by default: with one, the rotation lags the
            deformation by ~1e-4 rad and the forces are slightly
            non-conservative (an undamped column gained 70 % energy over 1e5
            steps); with two it does not drift (tests/test_stability.py).
        check: divergence-check settings; ``None`` disables the check.
        anchors: :class:`~hybrid.elastic.anchors.Anchors` or None.
        contact: a penalty obstacle (see the module docstring) or None.
        volume: a :class:`~hybrid.elastic.volume.VolumeConstraint` or None.
        backend: force evaluation backend, ``"auto"``, ``"numpy"`` or ``"numba"``
            (:mod:`hybrid.elastic.kernels`).
    """

    name = "base"
    #: a multirate step (stiff cells subcycled): its time step is checked part by part
    multirate = False

    def __init__(self, model: CellModel, dt: float, damping: float = 0.0,
                 rotation_iterations: int = 2, check: DivergenceCheck | None = DivergenceCheck(),
                 anchors=None, contact=None, backend: str = "auto", volume=None):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        if not (np.isfinite(damping) and damping >= 0):
            raise ValueError(f"damping must be >= 0 (1/s), got {damping!r}")
        if int(rotation_iterations) < 1:
            raise ValueError("rotation_iterations must be >= 1")
        self.model = model
        self.dt = float(dt)
        self.damping = float(damping)
        self.rotation_iterations = int(rotation_iterations)
        self.check = check
        self.anchors = anchors
        self.contact = contact
        self.volume = volume
        free = ~model.vert_kinematic
        # per-vertex 1/m, zero on kinematic vertices (they are overwritten anyway)
        self._inv_mass = model.vert_inv_mass[:, None]
        self._gravity = np.ascontiguousarray(free[:, None] * model.gravity[None, :])
        self._eval = ForceEvaluator(model, backend)
        self.backend = self._eval.backend
        self._last_cov = None

    def _forces(self, state: State, pos: np.ndarray, control: Control, goal_only=False):
        res = self._eval.evaluate(pos, control.slot_rest, state.cell_rot,
                                  self.rotation_iterations, control.rest_version, goal_only)
        state.cell_rot = res.cell_rot
        self._last_cov = res.cell_cov
        return res

    def _damping_accel(self, state: State, control: Control) -> np.ndarray:
        """``-alpha (v - damping_vel)``, ``(nvert, 3)``."""
        if control.damping_vel is None:
            return -self.damping * state.vert_vel
        return -self.damping * (state.vert_vel - control.damping_vel)

    def _external_accel(self, control: Control) -> np.ndarray:
        """``(nvert, 3)`` gravity plus external force over mass (0 on kinematic)."""
        return self._gravity + control.vert_force * self._inv_mass

    @staticmethod
    def _anchor_target(control: Control, after: float) -> np.ndarray:
        """``(nanchor, 3)`` anchor targets ``after`` seconds into the step."""
        if control.anchor_vel is None or after == 0.0:
            return control.anchor_target
        return control.anchor_target + after * control.anchor_vel

    def _anchor_force(self, state: State, control: Control, pos: np.ndarray, after=0.0):
        """Vertex forces of the anchors at ``pos`` (and their reaction into the state)."""
        a = self.anchors
        f = a.spring_force(pos, self._anchor_target(control, after))
        state.anchor_force = -f
        return a.share @ f

    def _contact_accel(self, state: State, pos: np.ndarray, acc: np.ndarray) -> None:
        """Add the contact's acceleration at ``pos`` to ``acc``; reaction into the state."""
        c = self.contact
        f = c.forces(pos)
        state.contact_force = -f
        acc[c.verts] += f * self._inv_mass[c.verts]

    def _finish(self, state: State, control: Control, old_pos: np.ndarray, force) -> None:
        m = self.model
        if self.backend == "numba":
            kernels.set_rows(state.vert_pos, state.vert_vel, m.kin_vert,
                             np.ascontiguousarray(control.kin_pos, float),
                             np.ascontiguousarray(control.kin_vel, float))
        else:
            state.vert_pos[m.kin_vert] = control.kin_pos
            state.vert_vel[m.kin_vert] = control.kin_vel
        if control.after_step is not None:
            control.after_step(state)
        if self.volume is not None and self.backend == "numba":  # the same, in one call
            impulse = self.volume.project(state.vert_pos)
            out = np.empty_like(force)
            state.kin_force = np.empty((m.nkin, 3))
            state.constraint_force = np.empty((m.nkin, 3))
            kernels.apply_impulse(impulse, state.vert_vel, self._inv_mass[:, 0], self.dt,
                                  np.ascontiguousarray(force, float), m.kin_vert, out,
                                  state.kin_force, state.constraint_force)
            state.vert_force = out
        else:
            if self.volume is not None:
                force = self._project(state, force)
            state.vert_force = force
            state.kin_force = force[m.kin_vert]
        state.step += 1
        state.time += self.dt
        if self.check is not None and (state.step % self.check.every == 0
                                       or not np.isfinite(state.vert_pos.sum())):
            check_step(m, self.check, state, old_pos, self._last_cov, self.name, self.dt,
                       self._remedy, self.backend)

    def _project(self, state: State, force: np.ndarray) -> np.ndarray:
        """The volume projection with its velocity correction; returns ``force``
        plus the constraint's forces (``m dx / h^2``; the reaction on kinematic
        vertices)."""
        impulse = self.volume.project(state.vert_pos)
        state.vert_vel += impulse * (self._inv_mass / self.dt)
        state.constraint_force = impulse[self.model.kin_vert] * (1.0 / self.dt**2)
        return force + impulse * (1.0 / self.dt**2)

    @abc.abstractmethod
    def step(self, state: State, control: Control) -> None:
        """Advance ``state`` by ``dt`` in place, with the inputs in ``control``."""

    #: a zero-argument callable naming the remedy in a divergence error, or None
    #: for the default (the predicted step limit)
    _remedy = None

    def warm_up(self, state: State, control: Control) -> None:
        """Take one step on a copy of ``state`` (``state`` and ``control`` are left
        as they are), so that compiled kernels are loaded now rather than in the
        first real step (numba: ~0.3 s from its cache, seconds to compile)."""
        if self.backend == "numba":
            try:
                self.step(state.copy(), control)
            except DivergenceError:
                pass  # the kernels are loaded; the run's own first step reports it, typed


class _Explicit(Integrator):
    """Explicit schemes: one force evaluation per step, at the start."""

    use_new_velocity = False

    def step(self, state: State, control: Control) -> None:
        h = self.dt
        old = state.vert_pos.copy()
        force = self._forces(state, old, control).vert_force
        if self.anchors is not None:
            force = force + self._anchor_force(state, control, old)
        acc = force * self._inv_mass
        acc += self._external_accel(control)
        if self.contact is not None:
            self._contact_accel(state, old, acc)
        if self.damping:
            acc += self._damping_accel(state, control)
        if self.use_new_velocity:
            state.vert_vel += h * acc
            state.vert_pos += h * state.vert_vel
        else:
            state.vert_pos += h * state.vert_vel
            state.vert_vel += h * acc
        self._finish(state, control, old, force)


class PaperEuler(_Explicit):
    """Eqs. (1)-(2) exactly as printed (forward Euler)."""

    name = "paper"
    use_new_velocity = False


class SymplecticEuler(_Explicit):
    """Semi-implicit (symplectic) Euler."""

    name = "symplectic"
    use_new_velocity = True


class ProjectiveImplicit(Integrator):
    """Backward Euler by projective dynamics (see the module docstring).

    Extra args:
        max_iterations: local/global iterations per step (>= 1).
        tol: stop when no free vertex moved more than this in an iteration, m.
    """

    name = "implicit"

    def __init__(self, model: CellModel, dt: float, damping: float = 0.0,
                 rotation_iterations: int = 2, check: DivergenceCheck | None = DivergenceCheck(),
                 max_iterations: int = 10, tol: float = 1e-9, anchors=None, contact=None,
                 backend: str = "auto", volume=None):
        super().__init__(model, dt, damping, rotation_iterations, check, anchors, contact,
                         backend, volume)
        if int(max_iterations) < 1:
            raise ValueError("max_iterations must be >= 1")
        if not tol >= 0:
            raise ValueError("tol must be >= 0 (m)")
        self.max_iterations = int(max_iterations)
        self.tol = float(tol)
        h = self.dt
        f, k = model.free_vert, model.kin_vert
        lap = stiffness_matrix(model)
        if anchors is not None:
            lap = (lap + anchors.matrix()).tocsr()  # linear: into the constant matrix
        coef = 1.0 / h**2 + self.damping / h
        mf = model.vert_mass[f]
        a_ff = (sp.diags(coef * mf) + lap[f][:, f]).tocsc()
        # the matrix is symmetric: a symmetric fill-reducing order (the knee's
        # factors 66k nonzeros against COLAMD's 115k); with numba the two
        # substitutions are compiled (0.11 ms against splu.solve's 0.26 for
        # the knee's 1,371 unknowns and three right-hand sides)
        self._lu = spla.splu(a_ff, permc_spec="MMD_AT_PLUS_A") if f.size else None
        self._lu_arrays = None
        if self._lu is not None and self.backend == "numba":
            lo = sp.tril(self._lu.L, k=-1).tocsc()
            up = self._lu.U.tocsc()
            diag, up = up.diagonal(), sp.triu(up, k=1).tocsc()
            self._lu_arrays = tuple(np.ascontiguousarray(x, t) for x, t in (
                (lo.indptr, np.int64), (lo.indices, np.int64), (lo.data, float),
                (up.indptr, np.int64), (up.indices, np.int64), (diag, float), (up.data, float),
                (self._lu.perm_r, np.int64), (self._lu.perm_c, np.int64)))
        self._a_fk = lap[f][:, k].tocsr()
        self._mf = mf[:, None]
        #: iterations used by the last step.
        self.last_iterations = 0

    def step(self, state: State, control: Control) -> None:
        m = self.model
        f = m.free_vert
        h = self.dt
        old = state.vert_pos.copy()
        x0 = old[f]
        v0 = state.vert_vel[f]
        # the part of the right-hand side that does not change over the iterations
        acc = self._external_accel(control)
        if self.contact is not None:  # explicit: at the start positions
            self._contact_accel(state, old, acc)
        rhs0 = self._mf * (x0 * (1.0 / h**2 + self.damping / h) + v0 / h + acc[f])
        if self.damping and control.damping_vel is not None:  # -alpha m (v - v_ref)
            rhs0 += self._mf * (self.damping * control.damping_vel[f])
        if m.nkin:
            rhs0 -= self._a_fk @ control.kin_pos
        if self.anchors is not None:
            a = self.anchors
            rhs0 += (a.share @ (a.k[:, None] * self._anchor_target(control, h)))[f]
        pos = old.copy()
        pos[m.kin_vert] = control.kin_pos
        pos[f] = x0 + h * v0  # predictor
        it = 0
        for it in range(1, self.max_iterations + 1):
            goal = self._forces(state, pos, control, goal_only=True).vert_force  # local step
            new = self._solve(rhs0 + goal[f]) if f.size else x0  # global step
            change = float(np.max(np.abs(new - pos[f]))) if f.size else 0.0
            pos[f] = new
            if not change > self.tol:
                break
        self.last_iterations = it
        state.vert_pos[:] = pos
        state.vert_vel[f] = (pos[f] - x0) / h
        force = self._forces(state, pos, control).vert_force
        if self.anchors is not None:
            force = force + self._anchor_force(state, control, pos, h)
        self._finish(state, control, old, force)

    def _solve(self, rhs: np.ndarray) -> np.ndarray:
        """``A_ff^-1 rhs`` for ``rhs (nfree, 3)`` (the factor's compiled
        substitutions with numba, SuperLU's own otherwise)."""
        if self._lu_arrays is None:
            return self._lu.solve(rhs)
        rhs = np.ascontiguousarray(rhs, float)
        out = np.empty_like(rhs)
        kernels.lu_solve(*self._lu_arrays, rhs, np.empty_like(rhs), out)
        return out


class MultirateSymplectic(SymplecticEuler):
    """Symplectic Euler with the stiff cells subcycled (multirate, impulse form).

    The forces split into a soft part (every cell not marked stiff, gravity,
    external forces, damping and the anchors and contact candidates that
    touch no stiff cell) and a stiff part (the stiff cells, with the anchors
    and contact candidates on their vertices). One step of ``dt``:

    1. kick: every vertex's velocity takes ``dt`` of the soft part at the
       start positions;
    2. ``n = stiff_substeps`` substeps of ``h = dt / n`` of symplectic Euler
       under the stiff part alone, on the stiff cells' vertices (kinematic ones
       moving on linearly to ``control.kin_pos``, anchors to their targets);
    3. every other vertex drifts ``dt`` with its new velocity.

    Each stage is a symplectic map (a kick by a potential force, a symplectic
    sub-flow, a drift), so their composition is symplectic: the impulse
    multiple-time-step method (Grubmueller et al. 1991; Tuckerman, Berne and
    Martyna 1992, r-RESPA) in its first-order, one-sided form. With ``n = 1``
    it is exactly :class:`SymplecticEuler`. The soft part must satisfy
    ``w_soft dt < 2``, the stiff part ``w_stiff h < 2``
    (:func:`hybrid.elastic.partition.stiff_cells` picks the stiff cells
    from their own frequency; ``hybrid.build.check_time_step`` checks both
    limits with exact eigenvalues). The price of the speed: the soft forces
    on the stiff cells' vertices are held over the step (an O(dt) splitting
    error of the same order as the scheme's own), and as for every impulse
    method a soft force coupled to a stiff mode whose half period is a
    multiple of ``dt`` can resonate (none seen: tests/test_multirate.py runs
    1e4 undamped steps 4x past the uniform limit without energy growth; the
    paper-model knee runs 3 s). The numba backend runs the whole step in one call
    (:func:`hybrid.elastic.kernels.multirate_step`), the numpy one in array
    operations on the two parts' sub-models; they agree to round-off.

    Extra args:
        stiff_substeps: ``n`` (>= 1).
        stiff: ``(ncell,)`` bool, the stiff cells; default
            ``stiff_cells(model, dt)``.
    """

    name = "symplectic"
    multirate = True

    def __init__(self, model: CellModel, dt: float, damping: float = 0.0,
                 rotation_iterations: int = 2, check: DivergenceCheck | None = DivergenceCheck(),
                 anchors=None, contact=None, backend: str = "auto", stiff_substeps: int = 2,
                 stiff=None, volume=None):
        super().__init__(model, dt, damping, rotation_iterations, check, anchors, contact,
                         backend, volume)
        if int(stiff_substeps) < 1:
            raise ValueError("stiff_substeps must be >= 1")
        self.stiff_substeps = int(stiff_substeps)
        stiff = stiff_cells(model, self.dt) if stiff is None else np.asarray(stiff, bool)
        if stiff.shape != (model.ncell,):
            raise ValueError(f"stiff must be a ({model.ncell},) bool mask, got {stiff.shape}")
        self.stiff = stiff
        touched = np.zeros(model.nvert, bool)
        touched[model.slot_vert[stiff[model.slot_cell]]] = True
        stiff_anchor = np.zeros(0, bool)
        if anchors is not None:
            stiff_anchor = np.array([touched[g].any() for g in anchors.groups], bool)
            for i in np.flatnonzero(stiff_anchor):
                touched[anchors.groups[i]] = True
        self._stiff_anchor = np.flatnonzero(stiff_anchor)
        self._soft_anchor = np.flatnonzero(~stiff_anchor)
        extra_stiff = np.flatnonzero(touched)
        stiff_cand = np.zeros(0, bool)
        extra_soft = np.zeros(0, np.int64)
        if contact is not None:
            stiff_cand = touched[contact.verts]
            extra_soft = contact.verts[~stiff_cand]
        if anchors is not None and self._soft_anchor.size:
            extra_soft = np.concatenate([extra_soft] + [anchors.groups[i]
                                                        for i in self._soft_anchor])
        # free vertices of no cell still take the kick and the drift
        self.stiff_part = submodel(model, stiff, extra_stiff)
        self.soft_part = submodel(model, ~stiff, extra_soft)
        stiff_model, soft_model = self.stiff_part.model, self.soft_part.model
        if self.backend == "numpy":  # the numba step works on whole-model arrays
            self._soft_eval = ForceEvaluator(soft_model, "numpy", self.soft_part.slots)
            self._stiff_eval = ForceEvaluator(stiff_model, "numpy", self.stiff_part.slots)
        self._stiff_inv_mass = self._inv_mass[self.stiff_part.verts]
        self._drift = np.setdiff1d(np.arange(model.nvert), self.stiff_part.verts)
        kin_index = np.full(model.nvert, -1, np.int64)
        kin_index[model.kin_vert] = np.arange(model.nkin)
        self._stiff_kin = kin_index[self.stiff_part.verts[stiff_model.kin_vert]]
        self._anchor_stiff = self._anchor_soft = None
        if anchors is not None:
            if self._stiff_anchor.size:
                self._anchor_stiff = anchors.subset(self._stiff_anchor, self.stiff_part.vert_map,
                                                   stiff_model.nvert)
            if self._soft_anchor.size:
                self._anchor_soft = anchors.subset(self._soft_anchor, self.soft_part.vert_map,
                                                   soft_model.nvert)
        self._contact_stiff = self._contact_soft = None
        self._stiff_cand = self._soft_cand = np.zeros(0, np.int64)
        self._stiff_cand_mask = stiff_cand
        if contact is not None:
            self._stiff_cand = np.flatnonzero(stiff_cand)
            self._soft_cand = np.flatnonzero(~stiff_cand)
            if self._stiff_cand.size:
                self._contact_stiff = contact.subset(stiff_cand, self.stiff_part.vert_map)
            if self._soft_cand.size:
                self._contact_soft = contact.subset(~stiff_cand, self.soft_part.vert_map)
                self._soft_cand_verts = contact.verts[~stiff_cand]
        self._cov = np.zeros((3, 3, model.ncell))
        if self.backend == "numba":
            self._kernel = self._kernel_inputs()

    def _kernel_inputs(self) -> dict:
        """The compiled step's static bundles (whole-model vertex and cell ids)."""
        m, a, c = self.model, self.anchors, self.contact
        stiff_cand = self._stiff_cand_mask

        def groups(ids):
            g = [] if a is None else [a.groups[i] for i in ids]
            adr = np.concatenate([[0], np.cumsum([len(x) for x in g])]).astype(np.int64)
            verts = (np.concatenate(g) if g else np.zeros(0)).astype(np.int64)
            k = np.zeros(0) if a is None else np.ascontiguousarray(a.k[ids])
            return adr, verts, k

        if c is not None and not isinstance(c, CylinderContact):
            raise ValueError("the numba backend handles cylinder contacts only; use "
                             "backend = 'numpy' for another kind of contact")
        sa, fa = groups(self._soft_anchor), groups(self._stiff_anchor)
        empty_i, empty_f = np.zeros(0, np.int64), np.zeros(0)
        return dict(
            inv_mass=np.ascontiguousarray(self._inv_mass[:, 0]), no_target=np.zeros((0, 3)),
            no_damping_vel=np.zeros((m.nvert, 3)),
            cells=self._eval.cell_arrays,  # the whole model's, built once
            parts=tuple(MultirateParts(self.stiff_substeps, self.soft_part.cells,
                                       self.stiff_part.cells, self.stiff_part.verts, self._drift,
                                       self.stiff_part.verts[self.stiff_part.model.kin_vert],
                                       self._stiff_kin)),
            anchors=tuple(AnchorSplit(self._soft_anchor, *sa, self._stiff_anchor, *fa)),
            cylinder=tuple(CylinderSplit(
                self._soft_cand, empty_i if c is None else c.verts[~stiff_cand],
                empty_f if c is None else c.k[~stiff_cand],
                self._stiff_cand, empty_i if c is None else c.verts[stiff_cand],
                empty_f if c is None else c.k[stiff_cand],
                np.zeros(3) if c is None else c.point,
                np.array([1.0, 0.0, 0.0]) if c is None else c.axis,
                0.0 if c is None else float(c.radius), 0.0 if c is None else float(c.half_length))))

    def _step_numba(self, state: State, control: Control) -> None:
        k = self._kernel
        old = state.vert_pos.copy()
        na = 0 if self.anchors is None else self.anchors.n
        target, tvel = k["no_target"], k["no_target"]
        if na:
            target = np.ascontiguousarray(control.anchor_target, dtype=float)
            if control.anchor_vel is not None:
                tvel = np.ascontiguousarray(control.anchor_vel, dtype=float)
            else:
                tvel = np.zeros((na, 3))
        anchor_out = np.empty((na, 3))
        contact_out = np.empty((0 if self.contact is None else len(self.contact.verts), 3))
        force = np.empty_like(old)
        inputs = tuple(StepInputs(
            k["inv_mass"], self._gravity, np.ascontiguousarray(control.vert_force, dtype=float),
            float(self.damping), k["no_damping_vel"] if control.damping_vel is None else
            np.ascontiguousarray(control.damping_vel, dtype=float), float(self.dt),
            int(self.rotation_iterations), np.ascontiguousarray(control.slot_rest, dtype=float),
            np.ascontiguousarray(control.kin_pos, dtype=float),
            np.ascontiguousarray(control.kin_vel, dtype=float), target, tvel))
        kernels.multirate_step(
            tuple(StepState(state.vert_pos, state.vert_vel, state.cell_rot, self._cov, force)),
            inputs,
            k["cells"], k["parts"], k["anchors"], k["cylinder"], anchor_out, contact_out)
        self._last_cov = self._cov
        if na:
            state.anchor_force = anchor_out
        if self.contact is not None:
            state.contact_force = contact_out
        self._finish(state, control, old, force)

    def _remedy(self) -> str:
        w_soft, w_stiff = self.frequencies()
        n = self.stiff_substeps
        return (f"multirate step dt = {self.dt:.3g} s with {n} stiff substeps "
                f"({int(self.stiff.sum())} stiff cells); predicted limits: soft part dt < "
                f"{2.0 / max(w_soft, 1e-300):.3g} s, stiff part dt / {n} < "
                f"{2.0 / max(w_stiff, 1e-300):.3g} s. Reduce dt, add stiff_substeps or "
                f"damping, or use the implicit integrator")

    def frequencies(self, exact: bool = True) -> tuple[float, float]:
        """``(w_soft, w_stiff)`` rad/s: the highest linear modes of the two parts
        (each on its own vertices, with their whole lumped masses)."""
        from .diagnostics import max_frequency
        return (max_frequency(self.soft_part.model, exact, self._anchor_soft),
                max_frequency(self.stiff_part.model, exact, self._anchor_stiff))

    def step(self, state: State, control: Control) -> None:
        if self.backend == "numba":
            self._step_numba(state, control)
            return
        h, n = self.dt, self.stiff_substeps
        model = self.model
        old = state.vert_pos.copy()
        soft, stiff = self.soft_part, self.stiff_part
        rest = control.slot_rest  # each part picks its own slots
        # 1. kick by the soft part at the start positions
        xs = old[soft.verts]
        res = self._soft_eval.evaluate(xs, rest, state.cell_rot[:, :, soft.cells],
                                       self.rotation_iterations, control.rest_version)
        fs = res.vert_force
        if self._anchor_soft is not None:
            fa_slow = self._anchor_soft.spring_force(xs, control.anchor_target[self._soft_anchor])
            fs = fs + self._anchor_soft.share @ fa_slow
        force = np.zeros((model.nvert, 3))
        force[soft.verts] = fs
        acc = force * self._inv_mass
        acc += self._external_accel(control)
        if self._contact_soft is not None:
            fc_slow = self._contact_soft.forces(xs)
            cv = self._soft_cand_verts
            acc[cv] += fc_slow * self._inv_mass[cv]
        if self.damping:
            acc += self._damping_accel(state, control)
        state.vert_vel += h * acc
        self._cov[:, :, soft.cells] = res.cell_cov
        state.cell_rot[:, :, soft.cells] = res.cell_rot
        # 2. the stiff part, subcycled
        xf = old[stiff.verts]
        vf = state.vert_vel[stiff.verts]
        rot = np.ascontiguousarray(state.cell_rot[:, :, stiff.cells])
        kin_start = xf[stiff.model.kin_vert]
        kin_step = control.kin_pos[self._stiff_kin] - kin_start
        kin_vel = control.kin_vel[self._stiff_kin]
        na = 0 if self._anchor_stiff is None else self._anchor_stiff.n
        target = vtarget = np.zeros((na, 3))
        if na:
            target = control.anchor_target[self._stiff_anchor]
            if control.anchor_vel is not None:
                vtarget = control.anchor_vel[self._stiff_anchor]
        fsum, asum, csum, cov = self._subcycle(xf, vf, rot, control, kin_start, kin_step,
                                               kin_vel, target, vtarget)
        # 3. everything else drifts
        d = self._drift
        state.vert_pos[d] += h * state.vert_vel[d]
        state.vert_pos[stiff.verts] = xf
        state.vert_vel[stiff.verts] = vf
        state.cell_rot[:, :, stiff.cells] = rot
        self._cov[:, :, stiff.cells] = cov
        self._last_cov = self._cov
        force[stiff.verts] += fsum / n
        if self.anchors is not None:
            out = np.zeros((self.anchors.n, 3))
            out[self._stiff_anchor] = asum / n
            if self._anchor_soft is not None:
                out[self._soft_anchor] = -fa_slow
            state.anchor_force = out
        if self.contact is not None:
            out = np.zeros((len(self.contact.verts), 3))
            out[self._stiff_cand] = csum / n
            if self._contact_soft is not None:
                out[self._soft_cand] = -fc_slow
            state.contact_force = out
        self._finish(state, control, old, force)

    def _subcycle(self, xf, vf, rot, control, kin_start, kin_step, kin_vel, target, vtarget):
        """Step 2 in place on ``xf``, ``vf``, ``rot``; returns the sums over the
        substeps of the forces on the vertices, on the anchors' targets and on the
        obstacle, and the last covariances."""
        n = self.stiff_substeps
        hs = self.dt / n
        af, cf = self._anchor_stiff, self._contact_stiff
        fsum = np.zeros_like(xf)
        asum = np.zeros((len(target), 3))
        ncand = 0 if cf is None else len(cf.verts)
        csum = np.zeros((ncand, 3))
        kin = self.stiff_part.model.kin_vert
        for i in range(n):
            r = self._stiff_eval.evaluate(xf, control.slot_rest, rot,
                                         self.rotation_iterations if i == 0 else 1,
                                         control.rest_version)
            rot[:] = r.cell_rot
            f = r.vert_force
            if af is not None:
                fa = af.spring_force(xf, target + (i * hs) * vtarget)
                f += af.share @ fa
                asum -= fa
            fsum += f
            a = f * self._stiff_inv_mass
            if cf is not None:
                fc = cf.forces(xf)
                a[cf.verts] += fc * self._stiff_inv_mass[cf.verts]
                csum -= fc
            vf += hs * a
            xf += hs * vf
            if kin.size:
                xf[kin] = kin_start + ((i + 1) / n) * kin_step
                vf[kin] = kin_vel
        return fsum, asum, csum, r.cell_cov

class CompiledSymplectic(MultirateSymplectic):
    """:class:`SymplecticEuler` with the numba backend: the whole step (forces,
    contact, damping, the update) in one compiled call, the multirate kernel
    with no stiff part (which is exactly symplectic Euler). It checks and
    reports its step as the uniform scheme does."""

    multirate = False  # no stiff part: the build check treats it as the uniform step
    _remedy = None

    def __init__(self, model: CellModel, dt: float, damping: float = 0.0,
                 rotation_iterations: int = 2, check: DivergenceCheck | None = DivergenceCheck(),
                 anchors=None, contact=None, backend: str = "numba", volume=None):
        super().__init__(model, dt, damping, rotation_iterations, check, anchors, contact,
                         "numba", stiff_substeps=1, stiff=np.zeros(model.ncell, bool),
                         volume=volume)


_REGISTRY = {"paper": PaperEuler, "symplectic": SymplecticEuler, "implicit": ProjectiveImplicit}


def make_integrator(name: str, model: CellModel, dt: float, **settings) -> Integrator:
    """Integrator by name: ``paper``, ``symplectic`` or ``implicit``.

    ``settings`` are passed on (``damping``, ``rotation_iterations``, ``check``,
    ``anchors``, ``contact``, ``backend``, ``volume``; for ``implicit`` also ``max_iterations`` and
    ``tol``; for ``symplectic`` also ``stiff_substeps`` and ``stiff``, which
    make it :class:`MultirateSymplectic` when ``stiff_substeps > 1``).
    """
    try:
        cls = _REGISTRY[name]
    except KeyError:
        raise ValueError(
            f"unknown integrator {name!r}; choose one of {', '.join(INTEGRATORS)}"
        ) from None
    try:
        if name == "symplectic" and settings.get("stiff_substeps", 1) > 1:
            return MultirateSymplectic(model, dt, **settings)
        settings.pop("stiff", None)
        if settings.pop("stiff_substeps", 1) != 1:
            raise ValueError(f"stiff_substeps > 1 needs the symplectic integrator, not {name!r}")
        if name == "symplectic" and resolve_backend(settings.get("backend", "auto")) == "numba":
            return CompiledSymplectic(model, dt, **settings)
        return cls(model, dt, **settings)
    except TypeError as e:
        raise ValueError(f"bad setting for the {name} integrator: {e}") from None
