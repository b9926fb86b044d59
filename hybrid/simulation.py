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
2. the active muscles' rest shapes are set for the step's start time (eq. 4);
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

import abc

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


class SimulatorBase(abc.ABC):
    """Elastic side of both simulators (see the module docstring)."""

    solver = "base"

    def __init__(self, sm: SceneModel):
        if sm.scene.simulation.check_dt:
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
        if sm.pins is not None:
            settings["anchors"] = sm.pins.anchors
        self.integrator = make_integrator(sim.integrator, sm.cell, self.dt / self.substeps,
                                          **settings)
        self.state = make_state(sm.cell)
        self.control = make_control(sm.cell, self.state)
        kin = sm.cell.kin_vert
        self._kin_body = sm.vert_body[kin]
        self._kin_local = sm.vert_local[kin]
        self.drive = KinematicDrive(sm.scene.body.drive_deg) \
            if sm.scene.body.drive == "kinematic" else None
        self.wrapping = None
        self.last_pin_force = self.last_pin_point = None
        # the wrapping cylinder sits on the hinge's parent body
        joint_body = next(i for i, d in enumerate(sm.body_defs) if d.joint is not None
                          and d.joint.name == "knee")
        self._wrap_body = sm.body_names.index(sm.body_defs[joint_body].parent)
        b = sm.scene.body
        if b.wrap_radius > 0:
            from .skeleton.wrap import WrapCylinder, Wrapping
            self.wrapping = Wrapping(
                WrapCylinder(sm.hinge.point, sm.hinge.axis, b.wrap_radius, b.wrap_half_length,
                             # capped so that the penalty never sets the explicit step
                             min(b.wrap_frequency, self.substeps / self.dt)),
                sm.cell.vert_rest, ~sm.cell.vert_kinematic, sm.cell.vert_mass)
        self.time = 0.0
        self.steps = 0
        self.last_tissue_torque = 0.0
        self._kin_force = np.zeros((sm.cell.nkin, 3))

    @classmethod
    def from_scene(cls, scene):
        from .assembly import assemble
        return cls(assemble(scene))

    # -- to be provided by the subclasses --------------------------------
    @abc.abstractmethod
    def body_poses(self):
        """``(R (nbody, 3, 3), origin (nbody, 3), omega (nbody, 3), v_origin (nbody, 3))``."""

    @property
    @abc.abstractmethod
    def angle(self) -> float:
        """Hinge angle, rad (flexion positive)."""

    @property
    @abc.abstractmethod
    def velocity(self) -> float:
        """Hinge angular velocity, rad/s."""

    # -- the shared elastic part of a step ---------------------------------
    def attached_points(self, body: np.ndarray, local: np.ndarray):
        """``(n, 3)`` world positions and velocities of points fixed on bodies."""
        rot, origin, omega, vel = self.body_poses()
        rel = np.einsum("nij,nj->ni", rot[body], local)
        return origin[body] + rel, vel[body] + np.cross(omega[body], rel)

    def riding_vertices(self) -> tuple[np.ndarray, np.ndarray]:
        """``(nkin, 3)`` positions and velocities of the riding vertices, from the bones."""
        return self.attached_points(self._kin_body, self._kin_local)

    def advance_tissue(self):
        """Steps 1-3. Returns ``(forces (n, 3) N, points (n, 3) m, bodies (n,))``: the
        loads on the bones (riding vertices, then pins, then wrapping)."""
        p, v = self.riding_vertices()
        st, ctrl = self.state, self.control
        kin = self.sm.cell.kin_vert
        st.vert_pos[kin] = p
        st.vert_vel[kin] = v
        pins, wrap = self.sm.pins, self.wrapping
        if pins is not None:
            pp, pv = self.attached_points(pins.body, pins.local)
            pin_reaction = np.zeros((pins.npin, 3))
        if wrap is not None:
            wrap_reaction = np.zeros((len(wrap.verts), 3))
        h = self.dt / self.substeps
        force = self._kin_force
        force[:] = 0.0
        # rest shapes for the step, once, at its start time (they change by a
        # factor c^(dt/1 ms) per step: the substeps share them)
        self.sm.muscles.apply_contraction(ctrl, self.time)
        for s in range(self.substeps):
            ctrl.vert_force[:] = 0.0
            if wrap is not None:
                fw = wrap.forces(st.vert_pos)
                ctrl.vert_force[wrap.verts] += fw
                wrap_reaction -= fw
            if pins is not None:  # where the step's forces act: its start or its end
                lead = s + 1 if self.integrator.forces_at_end else s
                ctrl.anchor_target = pp + (lead * h) * pv
            ctrl.kin_pos[:] = p + ((s + 1) * h) * v
            ctrl.kin_vel[:] = v
            self.integrator.step(st, ctrl)
            force += st.kin_force
            if pins is not None:
                pin_reaction += st.anchor_force
        force /= self.substeps
        parts_f, parts_p, parts_b = [force], [p], [self._kin_body]
        if pins is not None:
            self.last_pin_force = pin_reaction / self.substeps
            self.last_pin_point = pp
            parts_f.append(self.last_pin_force)
            parts_p.append(pp)
            parts_b.append(pins.body)
        if wrap is not None:
            parts_f.append(wrap_reaction / self.substeps)
            parts_p.append(st.vert_pos[wrap.verts])
            parts_b.append(np.full(len(wrap.verts), self._wrap_body))
        return np.concatenate(parts_f), np.concatenate(parts_p), np.concatenate(parts_b)

    def tissue_hinge_torque(self, force, points, bodies, axis_world) -> float:
        """Moment about the hinge axis of the tissue loads on distal bodies, N m."""
        d = self.sm.hinge.distal[bodies]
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
        pins = self.sm.pins
        pin = None if pins is None or self.last_pin_force is None else (
            self.last_pin_force, self.last_pin_point, pins.muscle,
            self.sm.hinge.distal[pins.body])
        meas = m.measure(self.state, self.control, (self.distal_rotation(),
                                                     self.hinge_point_world()), pin)
        out = {"time": self.time, "angle": self.angle, "velocity": self.velocity,
               "tissue_torque": self.last_tissue_torque,
               "muscle": meas, "muscle_volume": m.volumes(self.state.vert_pos)}
        if with_positions:
            out["vert_pos"] = self.state.vert_pos
            rot, origin, _, _ = self.body_poses()
            out["body_rot"] = rot
            out["body_pos"] = origin
        return out

    @abc.abstractmethod
    def step(self) -> None:
        """Advance the whole scene by ``dt``, in the module docstring's order."""


def make_simulator(scene):
    """The simulator the scene's ``[simulation] solver`` names."""
    if scene.simulation.solver == "pure":
        from .pure import PureSimulator
        return PureSimulator.from_scene(scene)
    from .coupling import HybridSimulator
    return HybridSimulator.from_scene(scene)
