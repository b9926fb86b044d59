"""The pure elastic reference solver: the same scene without MuJoCo.

The same cell model, forces, muscles and splitting as the coupled simulator
(:mod:`hybrid.simulation`); the bones are integrated by this module's own
dynamics of a fixed-base tree of hinges (the scene's moving joints; the
others welded), derived here by Newton-Euler and the principle of virtual
work, independently of MuJoCo:

* kinematics, parents first: ``R_b = R_p Rot(a_j, q_j)``, ``o_b = o_p + R_p
  (o_b0 - o_p0)``, ``w_b = w_p + R_p a_j qd_j`` (every body frame is aligned
  with the world at ``q = 0``; a body's origin is its joint's centre);
* mass matrix ``M_jk = sum_b m_b (a_j x (c_b - p_j)) . (a_k x (c_b - p_k)) +
  a_j . I_b a_k`` over the bodies both joints move (``I_b`` the world inertia
  about the body's centre of mass, the same de Leva numbers MuJoCo receives);
* bias (velocity products and gravity), the Newton-Euler sum with ``qdd =
  0``: ``c_j = a_j . sum_b [(c_b - p_j) x m_b (acc_b - g) + I_b alpha_b + w_b
  x I_b w_b]``;
* tissue torque ``tau_j``: the moment of the cells' reactions on the bodies
  joint ``j`` moves, about its axis; plus the scene's external joint torque;
* joint damping ``-D qd``, integrated implicitly as MuJoCo's Euler integrator
  does: ``qacc = (M + h D)^-1 (tau - c - D qd + J^T f)``;
* the limits: MuJoCo's soft-constraint law, re-implemented. Each violated
  limit is a row ``J = +e_j`` (lower) or ``-e_j`` (upper) with violation
  ``r < 0``; ``A = J M^-1 J^T``; ``R = (1 - d)/d diag(M0^-1)`` (``M0`` the mass
  matrix at ``q = 0``); ``b = 2 / (d tau_c)``, ``k = 1 / (d^2 tau_c^2
  zeta^2)``, ``a_ref = -b J qd - k d r``; the forces ``f >= 0`` solve the
  complementarity problem ``(A + R) f - (a_ref - J a0) >= 0``, ``f . (...) =
  0`` with ``a0 = M^-1 (tau - c - D qd)`` (solved exactly over the subsets of
  the few active rows);
* semi-implicit Euler: ``qd += h qacc``, ``q += h qd``.
"""

from __future__ import annotations

import itertools

import numpy as np

from .build import SceneModel
from .elastic.geometry import cross_rows, rotation_about
from .simulation import SimulatorBase
from .skeleton.mjcf import LIMIT_DAMPRATIO, LIMIT_IMPEDANCE, LIMIT_TIMECONST

#: MuJoCo's inertia for a body given none (:func:`hybrid.skeleton.mjcf.build_spec`)
_TOKEN_MASS, _TOKEN_INERTIA = 1e-6, 1e-9


class PureSimulator(SimulatorBase):
    """Elastic tissue + the project's own tree of hinges (no MuJoCo)."""

    solver = "pure"

    def __init__(self, sm: SceneModel):
        super().__init__(sm)
        hs = sm.hinges
        self.q = self.initial_angles()
        self.qd = np.zeros(len(hs))
        self._gravity = sm.cell.gravity
        self.constraint_force = np.zeros(len(hs))
        nb = len(sm.body_names)
        self._parent = np.array([-1 if d.parent is None else sm.body_names.index(d.parent)
                                 for d in sm.body_defs])
        #: the moving joint of each body (-1: welded to its parent)
        self._joint_of = np.full(nb, -1)
        for j, h in enumerate(hs):
            self._joint_of[h.body] = j
        self._axis = np.array([h.axis for h in hs])
        self._distal = np.array([h.distal for h in hs])
        self._mass = np.array([_TOKEN_MASS if d.inertia is None else d.inertia.mass
                               for d in sm.body_defs])
        self._com0 = np.array([sm.body_origin[i] if d.inertia is None else d.inertia.com
                               for i, d in enumerate(sm.body_defs)])
        self._inertia0 = np.array([_TOKEN_INERTIA * np.eye(3) if d.inertia is None
                                   else d.inertia.inertia for d in sm.body_defs])
        self._damping = np.array([h.damping for h in hs])
        self._range = np.array([h.range_rad for h in hs])
        q, qd = self.q, self.qd
        self.q, self.qd = np.zeros(len(hs)), np.zeros(len(hs))
        #: ``diag(M(0)^-1)``: the limits' regularisation scale (MuJoCo's dof_invweight0)
        self.invweight0 = np.diag(np.linalg.inv(self.mass_matrix()))
        self.q, self.qd = q, qd
        self.settle()

    def _bones_state(self):
        return None  # the joints' q, qd are plain arrays among the parts

    def _set_bones_state(self, bones) -> None:
        pass

    def set_joint_state(self, angles, velocities) -> None:
        self._last_motion = None  # no extrapolation across the jump
        self.q = np.array(angles, float)
        self.qd = np.array(velocities, float)

    @property
    def angles(self) -> np.ndarray:
        return self.q.copy()

    @property
    def velocities(self) -> np.ndarray:
        return self.qd.copy()

    def body_poses(self):
        sm = self.sm
        o0 = sm.body_origin
        n = len(o0)
        rot = np.tile(np.eye(3), (n, 1, 1))
        origin = o0.copy()
        omega = np.zeros((n, 3))
        vel = np.zeros((n, 3))
        for b in range(n):  # bodies, parents first (a handful)
            p = self._parent[b]
            if p < 0:
                continue
            d = rot[p] @ (o0[b] - o0[p])
            origin[b] = origin[p] + d
            vel[b] = vel[p] + cross_rows(omega[p], d)
            j = self._joint_of[b]
            if j < 0:
                rot[b], omega[b] = rot[p], omega[p]
            else:
                rot[b] = rot[p] @ rotation_about(self._axis[j], self.q[j])
                omega[b] = omega[p] + (rot[p] @ self._axis[j]) * self.qd[j]
        return rot, origin, omega, vel

    def _bodies_now(self, poses):
        """World centres of mass ``(nbody, 3)`` and inertias ``(nbody, 3, 3)``."""
        rot, origin, _, _ = poses
        com = origin + np.einsum("nij,nj->ni", rot, self._com0 - self.sm.body_origin)
        inertia = np.einsum("nij,njk,nlk->nil", rot, self._inertia0, rot)
        return com, inertia

    def mass_matrix(self, poses=None) -> np.ndarray:
        """``(njoint, njoint)`` the joints' mass matrix at the current angles."""
        poses = self.body_poses() if poses is None else poses
        points, axes = self.joint_frames(poses)
        com, inertia = self._bodies_now(poses)
        nj = len(points)
        # per joint and body: the linear and angular Jacobian columns (0 where
        # the joint does not move the body)
        jv = cross_rows(axes[:, None, :], com[None, :, :] - points[:, None, :])
        jv = jv * self._distal[:, :, None]
        jw = axes[:, None, :] * self._distal[:, :, None]
        m = np.einsum("b,jbi,kbi->jk", self._mass, jv, jv)
        m += np.einsum("jbi,bil,kbl->jk", jw, inertia, jw)
        return m.reshape(nj, nj)

    def bias(self, poses=None) -> np.ndarray:
        """``(njoint,)`` the velocity-product and gravity forces ``c`` (``M qdd + c
        = tau``), N m."""
        poses = self.body_poses() if poses is None else poses
        rot, origin, omega, _ = poses
        points, axes = self.joint_frames(poses)
        com, inertia = self._bodies_now(poses)
        n = len(origin)
        alpha = np.zeros((n, 3))
        acc_o = np.zeros((n, 3))  # of each body's origin, with qdd = 0
        for b in range(n):  # bodies, parents first
            p = self._parent[b]
            if p < 0:
                continue
            d = origin[b] - origin[p]
            acc_o[b] = (acc_o[p] + cross_rows(alpha[p], d)
                        + cross_rows(omega[p], cross_rows(omega[p], d)))
            j = self._joint_of[b]
            alpha[b] = alpha[p] if j < 0 else alpha[p] + cross_rows(
                omega[p], (rot[p] @ self._axis[j]) * self.qd[j])
        r = com - origin
        acc_c = acc_o + cross_rows(alpha, r) + cross_rows(omega, cross_rows(omega, r))
        force = self._mass[:, None] * (acc_c - self._gravity)
        iw = np.einsum("nij,nj->ni", inertia, omega)
        moment = np.einsum("nij,nj->ni", inertia, alpha) + cross_rows(omega, iw)
        c = np.empty(len(points))
        for j in range(len(points)):
            d = self._distal[j]
            c[j] = axes[j] @ (cross_rows(com[d] - points[j], force[d]) + moment[d]).sum(axis=0)
        return c

    def limit_forces(self, a0: np.ndarray, minv: np.ndarray) -> np.ndarray:
        """``(njoint,)`` MuJoCo's soft limit forces (generalized, ``J^T f``) for the
        current state and unconstrained acceleration ``a0`` (module docstring)."""
        lo, hi = self._range[:, 0], self._range[:, 1]
        rows = []  # (joint, J sign, violation)
        for j in range(len(self.q)):
            if self.q[j] < lo[j]:
                rows.append((j, 1.0, self.q[j] - lo[j]))
            elif self.q[j] > hi[j]:
                rows.append((j, -1.0, hi[j] - self.q[j]))
        out = np.zeros(len(self.q))
        if not rows:
            return out
        idx = np.array([r[0] for r in rows])
        sgn = np.array([r[1] for r in rows])
        dist = np.array([r[2] for r in rows])
        d = LIMIT_IMPEDANCE
        b = 2.0 / (d * LIMIT_TIMECONST)
        k = 1.0 / (d * d * LIMIT_TIMECONST**2 * LIMIT_DAMPRATIO**2)
        a = sgn[:, None] * minv[np.ix_(idx, idx)] * sgn[None, :]
        reg = (1.0 - d) / d * self.invweight0[idx]
        aref = -b * sgn * self.qd[idx] - k * d * dist
        rhs = aref - sgn * a0[idx]
        ar = a + np.diag(reg)
        f = None
        for size in range(len(rows), 0, -1):  # the complementarity problem, exactly
            for sub in itertools.combinations(range(len(rows)), size):
                s = list(sub)
                fs = np.linalg.solve(ar[np.ix_(s, s)], rhs[s])
                if (fs < 0).any():
                    continue
                trial = np.zeros(len(rows))
                trial[s] = fs
                if (ar @ trial - rhs >= -1e-12 * (1 + np.abs(rhs))).all():
                    f = trial
                    break
            if f is not None:
                break
        if f is None:
            return out
        np.add.at(out, idx, sgn * f)
        return out

    def _advance_bones(self, force_b, moment_b, prescribed) -> None:
        if prescribed is not None:
            self.q, self.qd = (np.array(v, float) for v in prescribed)
            return
        dt = self.dt
        poses = self._poses
        m = self.mass_matrix(poses)
        tau = (self.last_tissue_torques + self.last_external_torques - self.bias(poses)
               - self._damping * self.qd)
        minv = np.linalg.inv(m)
        fc = self.limit_forces(minv @ tau, minv)
        self.constraint_force = fc
        qacc = np.linalg.solve(m + dt * np.diag(self._damping), tau + fc)
        self.qd = self.qd + dt * qacc
        self.q = self.q + dt * self.qd
