"""Time integrators of the elastic layer: one interface, chosen by name.

``make_integrator(name, model, dt, ...)`` returns an object whose
``step(state, control)`` advances ``state`` by ``dt`` in place (like
``mj_step`` on ``mjData``). All three share:

* forces: eq. (3) restoring forces + gravity ``m g`` + ``control.vert_force``;
* optional mass-proportional damping ``-alpha m v`` (``damping = alpha`` in
  1/s, default 0: none);
* kinematic vertices set to ``control.kin_pos``/``kin_vel`` at the end of the
  step;
* ``state.vert_force``/``kin_force`` from the force
  evaluation that acted during the step: at the start positions for the
  explicit schemes, at the end positions for ``implicit`` (backward Euler).
  ``kin_force`` is what a bone riding those vertices receives over the step,
  so momentum passes between the layers exactly;
* the per-step :class:`~hybrid.elastic.diagnostics.DivergenceCheck`.

Schemes (``h = dt``, ``f`` the total force, ``m`` the lumped mass):

``paper``       eqs. (1)-(2) as printed: ``v' = v + h f(x)/m``, ``x' = x + h v``
                (forward Euler; old velocity in the position update).
``symplectic``  semi-implicit Euler: ``v' = v + h f(x)/m``, ``x' = x + h v'``.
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

from .diagnostics import DivergenceCheck, check_step, stiffness_matrix
from .forces import ForceEvaluator
from .model import CellModel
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
    """

    name = "base"
    #: True where the step's forces act at its end positions (backward Euler):
    #: time-varying targets (kinematic vertices, anchors) are then wanted there
    forces_at_end = False

    def __init__(self, model: CellModel, dt: float, damping: float = 0.0,
                 rotation_iterations: int = 2, check: DivergenceCheck | None = DivergenceCheck(),
                 anchors=None):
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
        free = ~model.vert_kinematic
        # per-vertex 1/m, zero on kinematic vertices (they are overwritten anyway)
        self._inv_mass = np.where(free, 1.0 / np.where(free, model.vert_mass, 1.0), 0.0)[:, None]
        self._gravity = free[:, None] * model.gravity[None, :]
        self._eval = ForceEvaluator(model)
        self._last_cov = None

    def _forces(self, state: State, pos: np.ndarray, control: Control, goal_only=False):
        res = self._eval.evaluate(pos, control.slot_rest, state.cell_rot,
                                  self.rotation_iterations, control.rest_version, goal_only)
        state.cell_rot = res.cell_rot
        self._last_cov = res.cell_cov
        return res

    def _external_accel(self, control: Control) -> np.ndarray:
        """``(nvert, 3)`` gravity plus external force over mass (0 on kinematic)."""
        return self._gravity + control.vert_force * self._inv_mass

    def _anchor_force(self, state: State, control: Control, pos: np.ndarray):
        """Vertex forces of the anchors at ``pos`` (and their reaction into the state)."""
        a = self.anchors
        f = a.spring_force(pos, control.anchor_target)
        state.anchor_force = -f
        return a.share @ f

    def _finish(self, state: State, control: Control, old_pos: np.ndarray, force) -> None:
        m = self.model
        state.vert_pos[m.kin_vert] = control.kin_pos
        state.vert_vel[m.kin_vert] = control.kin_vel
        state.vert_force = force
        state.kin_force = force[m.kin_vert]
        state.step += 1
        state.time += self.dt
        if self.check is not None and (state.step % self.check.every == 0
                                       or not np.isfinite(state.vert_pos.sum())):
            check_step(m, self.check, state, old_pos, self._last_cov, self.name, self.dt)

    @abc.abstractmethod
    def step(self, state: State, control: Control) -> None:
        """Advance ``state`` by ``dt`` in place, with the inputs in ``control``."""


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
        if self.damping:
            acc -= self.damping * state.vert_vel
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
    forces_at_end = True

    def __init__(self, model: CellModel, dt: float, damping: float = 0.0,
                 rotation_iterations: int = 2, check: DivergenceCheck | None = DivergenceCheck(),
                 max_iterations: int = 10, tol: float = 1e-9, anchors=None):
        super().__init__(model, dt, damping, rotation_iterations, check, anchors)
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
        self._lu = spla.splu(a_ff) if f.size else None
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
        rhs0 = self._mf * (x0 * (1.0 / h**2 + self.damping / h) + v0 / h
                           + self._external_accel(control)[f])
        if m.nkin:
            rhs0 -= self._a_fk @ control.kin_pos
        if self.anchors is not None:
            a = self.anchors
            rhs0 += (a.share @ (a.k[:, None] * control.anchor_target))[f]
        pos = old.copy()
        pos[m.kin_vert] = control.kin_pos
        pos[f] = x0 + h * v0  # predictor
        it = 0
        for it in range(1, self.max_iterations + 1):
            goal = self._forces(state, pos, control, goal_only=True).vert_force  # local step
            new = self._lu.solve(rhs0 + goal[f]) if f.size else x0  # global step
            change = float(np.max(np.abs(new - pos[f]))) if f.size else 0.0
            pos[f] = new
            if not change > self.tol:
                break
        self.last_iterations = it
        state.vert_pos[:] = pos
        state.vert_vel[f] = (pos[f] - x0) / h
        force = self._forces(state, pos, control).vert_force
        if self.anchors is not None:
            force = force + self._anchor_force(state, control, pos)
        self._finish(state, control, old, force)


_REGISTRY = {"paper": PaperEuler, "symplectic": SymplecticEuler, "implicit": ProjectiveImplicit}


def make_integrator(name: str, model: CellModel, dt: float, **settings) -> Integrator:
    """Integrator by name: ``paper``, ``symplectic`` or ``implicit``.

    ``settings`` are passed on (``damping``, ``rotation_iterations``, ``check``,
    ``anchors``; for ``implicit`` also ``max_iterations`` and ``tol``).
    """
    try:
        cls = _REGISTRY[name]
    except KeyError:
        raise ValueError(
            f"unknown integrator {name!r}; choose one of {', '.join(INTEGRATORS)}"
        ) from None
    try:
        return cls(model, dt, **settings)
    except TypeError as e:
        raise ValueError(f"bad setting for the {name} integrator: {e}") from None
