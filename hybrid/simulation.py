"""One protocol for both simulators, and what they share.

``Simulator`` is what tests, benchmarks and sweeps use: build one from a scene
(``HybridSimulator.from_scene`` — MuJoCo bones — or
``PureSimulator.from_scene`` — the project's own hinge), call ``step()``, read
``time``, ``angle``, ``velocity`` and ``frame()``. :func:`make_simulator`
picks one by the scene's ``solver``.

The shared part, :class:`SimulatorBase`, owns the elastic side of every
step, in one fixed order:

1. the bone poses at ``t`` (from the subclass) move every riding vertex
   rigidly with its bone (positions and velocities);
2. the active muscles' rest shapes are set for the (sub)step's time (eq. 4);
3. the elastic layer advances ``dt`` in ``substeps`` substeps, the riding
   vertices moving on with their bone's velocity;
4. the reaction of the cells on the riding vertices (mean over substeps) is
   returned as forces at points, for the subclass to apply to the bones before
   it advances them.

A wrapping cylinder on the proximal bone (:mod:`hybrid.skeleton.wrap`) pushes
free vertices out of the condyles in step 3; its reaction goes to the
proximal bone, which is fixed in the shipped scenes.

This is a first-order (Lie) splitting: the bones see the tissue forces of the
start of the step and the tissue sees the bones moving with their velocity
of the start of the step, so the coupling adds an O(dt) error on top of the
integrators' own first-order error; both simulators make the same splitting,
and their converged answer is the same.
"""

from __future__ import annotations

import numpy as np

from .assembly import SceneModel, check_time_step
from .elastic import DivergenceCheck, make_control, make_integrator, make_state


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle`` (rad) about unit ``axis``."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


class KinematicDrive:
    """A prescribed hinge angle: piecewise linear through ``(t s, angle deg)`` points."""

    def __init__(self, points_deg):
        pts = np.asarray(points_deg, float).reshape(-1, 2)
        self.t = pts[:, 0]
        self.q = np.radians(pts[:, 1])

    def angle(self, t: float) -> float:
        return float(np.interp(t, self.t, self.q))

    def velocity(self, t: float) -> float:
        if len(self.t) < 2 or t < self.t[0] or t >= self.t[-1]:
            return 0.0
        i = int(np.searchsorted(self.t, t, side="right")) - 1
        return float((self.q[i + 1] - self.q[i]) / (self.t[i + 1] - self.t[i]))


class SimulatorBase:
    """Elastic side of both simulators (see the module docstring)."""

    solver = "base"

    def __init__(self, sm: SceneModel):
        check_time_step(sm)
        self.sm = sm
        sim = sm.scene.simulation
        self.dt = sim.dt
        self.substeps = sim.substeps
        settings = dict(damping=sm.scene.materials.damping,
                        rotation_iterations=sim.rotation_iterations,
                        check=DivergenceCheck(allow_inverted=sim.allow_inverted))
        if sim.integrator == "implicit":
            settings.update(max_iterations=sim.implicit_iterations, tol=sim.implicit_tol)
        self.integrator = make_integrator(sim.integrator, sm.cell, self.dt / self.substeps,
                                          **settings)
        self.state = make_state(sm.cell)
        self.control = make_control(sm.cell, self.state)
        kin = sm.cell.kin_vert
        self._kin_body = sm.vert_body[kin]
        self._kin_local = sm.vert_local[kin]
        self._distal_kin = sm.hinge.distal[self._kin_body]
        self.drive = KinematicDrive(sm.scene.body.drive_deg) \
            if sm.scene.body.drive == "kinematic" else None
        self.wrapping = None
        b = sm.scene.body
        if b.wrap_radius > 0:
            from .skeleton.wrap import WrapCylinder, Wrapping
            self.wrapping = Wrapping(
                WrapCylinder(sm.hinge.point, sm.hinge.axis, b.wrap_radius, b.wrap_half_length,
                             b.wrap_stiffness), sm.cell.vert_rest, ~sm.cell.vert_kinematic)
        self.time = 0.0
        self.steps = 0
        self.last_tissue_torque = 0.0
        self._kin_force = np.zeros((sm.cell.nkin, 3))
        self._kin_point = np.zeros((sm.cell.nkin, 3))

    @classmethod
    def from_scene(cls, scene):
        from .assembly import assemble
        return cls(assemble(scene))

    # -- to be provided by the subclasses --------------------------------
    def body_poses(self):
        """``(R (nbody, 3, 3), origin (nbody, 3), omega (nbody, 3), v_origin (nbody, 3))``."""
        raise NotImplementedError

    @property
    def angle(self) -> float:
        raise NotImplementedError

    @property
    def velocity(self) -> float:
        raise NotImplementedError

    # -- the shared elastic part of a step ---------------------------------
    def riding_vertices(self) -> tuple[np.ndarray, np.ndarray]:
        """``(nkin, 3)`` positions and velocities of the riding vertices, from the bones."""
        rot, origin, omega, vel = self.body_poses()
        b = self._kin_body
        rel = np.einsum("nij,nj->ni", rot[b], self._kin_local)
        return origin[b] + rel, vel[b] + np.cross(omega[b], rel)

    def advance_tissue(self) -> tuple[np.ndarray, np.ndarray]:
        """Steps 1-3; returns ``(forces (nkin, 3) N, points (nkin, 3) m)`` on the bones."""
        p, v = self.riding_vertices()
        st, ctrl = self.state, self.control
        kin = self.sm.cell.kin_vert
        st.vert_pos[kin] = p
        st.vert_vel[kin] = v
        h = self.dt / self.substeps
        force = self._kin_force
        force[:] = 0.0
        for s in range(self.substeps):
            self.sm.muscles.apply_contraction(ctrl, self.time + s * h)
            if self.wrapping is not None:
                ctrl.vert_force[self.wrapping.verts] = self.wrapping.forces(st.vert_pos)
            ctrl.kin_pos[:] = p + ((s + 1) * h) * v
            ctrl.kin_vel[:] = v
            self.integrator.step(st, ctrl)
            force += st.kin_force
        force /= self.substeps
        self._kin_point[:] = p
        return force, p

    def tissue_hinge_torque(self, force: np.ndarray, points: np.ndarray, axis_world) -> float:
        """Moment about the hinge axis of the tissue forces on distal bodies, N m."""
        d = self._distal_kin
        pivot = self.hinge_point_world()
        return float(np.cross(points[d] - pivot, force[d]).sum(axis=0) @ axis_world)

    def hinge_point_world(self) -> np.ndarray:
        return self.sm.hinge.point  # proximal side is fixed in every scene

    def distal_rotation(self) -> np.ndarray:
        return rotation_about(self.sm.hinge.axis, self.angle)

    # -- measurements -------------------------------------------------------
    def frame(self, with_positions: bool = True) -> dict:
        """Everything a results frame holds, at the current time."""
        m = self.sm.muscles
        meas = m.measure(self.state, self.control, (self.distal_rotation(),
                                                     self.hinge_point_world()))
        out = {"time": self.time, "angle": self.angle, "velocity": self.velocity,
               "tissue_torque": self.last_tissue_torque,
               "muscle": meas, "muscle_volume": m.volumes(self.state.vert_pos)}
        if with_positions:
            out["vert_pos"] = self.state.vert_pos
            rot, origin, _, _ = self.body_poses()
            out["body_rot"] = rot
            out["body_pos"] = origin
        return out

    def step(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


def make_simulator(scene):
    """The simulator the scene's ``[simulation] solver`` names."""
    if scene.simulation.solver == "pure":
        from .pure import PureSimulator
        return PureSimulator.from_scene(scene)
    from .coupling import HybridSimulator
    return HybridSimulator.from_scene(scene)
