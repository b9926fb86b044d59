"""The pure elastic reference solver: the same scene without MuJoCo.

The same cell model, forces, muscles and splitting as the coupled simulator
(:mod:`hybrid.simulation`); the bones are integrated by this module's own
one-degree-of-freedom hinge:

* inertia: the distal bodies' moment of inertia about the hinge axis
  (parallel-axis theorem on the same de Leva numbers MuJoCo receives);
* gravity torque ``((R(q) (com - c)) x m g) . axis``;
* tissue torque: the moment of the cells' reactions on the distal riding
  vertices;
* joint damping ``-D qdot``, integrated implicitly as MuJoCo's Euler
  integrator does: ``qacc = tau / (I + h D)``;
* the limit: MuJoCo's soft-constraint law for one scalar constraint,
  re-implemented: with ``J = +1`` (lower limit) or ``-1`` (upper), violation
  ``r < 0``, ``A = 1/I``, constant impedance ``d``, ``R = (1 - d)/d A``,
  ``b = 2 / (d tau_c)``, ``k = 1 / (d^2 tau_c^2 zeta^2)``,
  ``a_ref = -b J qdot - k d r`` and the force ``f = max(0, (a_ref - J a0) / (A + R))``;
* semi-implicit Euler: ``qdot += h qacc``, ``q += h qdot``.
"""

from __future__ import annotations

import numpy as np

from .assembly import SceneModel
from .simulation import SimulatorBase, rotation_about
from .skeleton.mjcf import LIMIT_DAMPRATIO, LIMIT_IMPEDANCE, LIMIT_TIMECONST


class PureSimulator(SimulatorBase):
    """Elastic tissue + the project's own hinge (no MuJoCo)."""

    solver = "pure"

    def __init__(self, sm: SceneModel):
        super().__init__(sm)
        self.q = self.drive.angle(0.0) if self.drive else np.radians(
            sm.scene.body.initial_knee_deg)
        self.qd = 0.0
        self._origin = sm.body_origin
        self._distal = sm.hinge.distal
        self._gravity = sm.cell.gravity
        self.constraint_force = 0.0

    @property
    def angle(self) -> float:
        return float(self.q)

    @property
    def velocity(self) -> float:
        return float(self.qd)

    def body_poses(self):
        h = self.sm.hinge
        n = len(self._origin)
        r = rotation_about(h.axis, self.q)
        rot = np.tile(np.eye(3), (n, 1, 1))
        rot[self._distal] = r
        origin = self._origin.copy()
        origin[self._distal] = h.point + (self._origin[self._distal] - h.point) @ r.T
        omega = np.zeros((n, 3))
        omega[self._distal] = self.qd * h.axis
        vel = np.zeros((n, 3))
        vel[self._distal] = np.cross(omega[self._distal], origin[self._distal] - h.point)
        return rot, origin, omega, vel

    def limit_force(self, qacc_smooth: float) -> float:
        """MuJoCo's soft limit force for the current state (module docstring)."""
        h = self.sm.hinge
        lo, hi = h.range_rad
        if self.q < lo:
            j, r = 1.0, self.q - lo
        elif self.q > hi:
            j, r = -1.0, hi - self.q
        else:
            return 0.0
        a = 1.0 / h.inertia_axis
        d = LIMIT_IMPEDANCE
        reg = (1.0 - d) / d * a
        b = 2.0 / (d * LIMIT_TIMECONST)
        k = 1.0 / (d * d * LIMIT_TIMECONST**2 * LIMIT_DAMPRATIO**2)
        aref = -b * j * self.qd - k * d * r
        f = max(0.0, (aref - j * qacc_smooth) / (a + reg))
        return j * f

    def step(self) -> None:
        h = self.sm.hinge
        force_b, moment_b = self.advance_tissue()
        axis = h.axis  # the hinge axis is fixed in space (proximal side fixed)
        tau_tissue = self.tissue_hinge_torque(force_b, moment_b, axis)
        self.last_tissue_torque = tau_tissue
        dt = self.dt
        if self.drive is None:
            arm = rotation_about(h.axis, self.q) @ (h.com - h.point)
            tau_g = float(np.cross(arm, h.mass * self._gravity) @ axis)
            tau = tau_tissue + tau_g - h.damping * self.qd
            qacc_smooth = tau / h.inertia_axis
            fc = self.limit_force(qacc_smooth)
            self.constraint_force = fc
            qacc = (tau + fc) / (h.inertia_axis + dt * h.damping)
            self.qd += dt * qacc
            self.q += dt * self.qd
        else:
            t = self.time + dt
            self.q = self.drive.angle(t)
            self.qd = self.drive.velocity(t)
        self.time += dt
        self.steps += 1
