"""One protocol for both simulators, and what they share.

``Simulator`` is what tests, benchmarks and sweeps use: build one from a scene
(``HybridSimulator.from_scene`` — MuJoCo bones — or
``PureSimulator.from_scene`` — the project's own hinge), call ``step()``, read
``time``, ``angle``, ``velocity`` and ``frame()``.
:func:`hybrid.solvers.make_simulator` picks one by the scene's ``solver``.

The shared part, :class:`SimulatorBase`, owns the elastic side of every
step, in one fixed order:

1. the bone poses at ``t`` (from the subclass) move every riding vertex
   rigidly with its bone (positions and velocities);
2. the ``paper`` muscle model: the active muscles' rest shapes are set for
   the step's start time (eq. 4);
3. the elastic layer advances ``dt`` in ``substeps`` substeps, the riding
   vertices moving on with their bone's velocity, the tissue damping acting on
   each vertex's velocity relative to the rigid motion of its bone (its
   segment's for a free vertex), so a limb moving rigidly loses nothing to it
   (with ``stiff_substeps > 1`` each substep is multirate: the stiff cells are
   subcycled, see :class:`hybrid.elastic.integrators.MultirateSymplectic`).
   With the ``hill`` model each substep takes the fibre forces of its start
   as external forces, and at its end (``control.after_step``) their stiff
   parts implicitly (:meth:`hybrid.muscles.MuscleSet.fibre_implicit`); then
   the volume constraint is projected (the integrator's ``volume``);
4. the reaction of the cells on the riding vertices (mean over substeps; with
   the ``hill`` model plus the fibre forces on them) is returned as forces
   at points, for the subclass to apply to the bones before it advances them.

A wrapping cylinder on the proximal bone (:mod:`hybrid.skeleton.wrap`) pushes
free vertices out of the condyles in step 3 (the integrator's ``contact``,
its stiffness capped per vertex at what the step that moves the vertex
holds); its reaction goes to the proximal bone, which is fixed in the shipped
scenes. Tissue against tissue (:class:`hybrid.elastic.contact.TissueContact`:
the skin's vertices kept off the skin where they were apart at rest) is a
position constraint swept with the volume constraint in step 3; its reaction
on riding vertices goes to their bones with the cells'.

This is a first-order (Lie) splitting: the bones see the tissue forces of the
start of the step and the tissue sees the bones moving with their velocity
of the start of the step, so the coupling adds an O(dt) error on top of the
integrators' own first-order error; both simulators make the same splitting,
and their converged answer is the same.
"""

from __future__ import annotations

import abc

import numpy as np
import scipy.sparse as sp

from .anatomy.surface import SKIN_QUAD
from .assembly import SceneModel, check_time_step
from .elastic import (DivergenceCheck, DivergenceError, VolumeConstraint, make_control,
                      make_integrator, make_state)
from .elastic.contact import TissueContact
from .elastic.forces import SlotForces
from .elastic.geometry import cross_rows, rigid_velocities
from .elastic.partition import stiff_cells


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
        self.sm = sm
        sim = sm.scene.simulation
        self.dt = sim.dt
        self.substeps = sim.substeps
        h = self.dt / self.substeps
        settings = dict(damping=sm.scene.materials.damping,
                        rotation_iterations=sim.rotation_iterations, backend=sim.backend,
                        check=DivergenceCheck(allow_inverted=sim.allow_inverted))
        if sim.integrator == "implicit":
            settings.update(max_iterations=sim.implicit_iterations, tol=sim.implicit_tol)
        if sm.pins is not None:
            settings["anchors"] = sm.pins.anchors
        #: tissue against tissue (swept with the volume constraint), or None
        self.tissue_contact = self._tissue_contact(sm)
        settings["volume"] = self._volume_constraint(sm, self.tissue_contact)
        # the contact's stiffness is capped at what the step moving each vertex holds
        contact_cap = np.full(sm.cell.nvert, 1.0 / h)
        if sim.stiff_substeps > 1:
            stiff = stiff_cells(sm.cell, h)
            settings.update(stiff_substeps=sim.stiff_substeps, stiff=stiff)
            contact_cap[sm.cell.slot_vert[stiff[sm.cell.slot_cell]]] *= sim.stiff_substeps
        self.wrapping = None
        b = sm.scene.body
        if b.wrap_radius > 0:
            from .skeleton.wrap import WrapCylinder, wrapping
            self.wrapping = wrapping(
                WrapCylinder(sm.hinge.point, sm.hinge.axis, b.wrap_radius, b.wrap_half_length,
                             b.wrap_frequency),
                sm.cell.vert_rest, ~sm.cell.vert_kinematic, sm.cell.vert_mass, contact_cap,
                sim.backend)
            settings["contact"] = self.wrapping
        self.integrator = make_integrator(sim.integrator, sm.cell, h, **settings)
        self._damp_bone = sm.scene.materials.damping_relative_to == "bone"
        self._rigid_jit = None  # the compiled reference field, with the numba backend
        if self.integrator.backend == "numba":
            from .elastic.kernels import rigid_velocities as jit
            self._rigid_jit = jit
        if sim.check_dt:
            check_time_step(sm, self.integrator)
        self.state = make_state(sm.cell)
        self.control = make_control(sm.cell, self.state)
        if sm.pins is not None:  # pins at their rest points until the first step
            self.control.anchor_target = sm.pins.anchors.mean @ sm.cell.vert_rest
        self.integrator.warm_up(self.state, self.control)
        kin = sm.cell.kin_vert
        self._kin_body = sm.vert_body[kin]
        self._kin_local = sm.vert_local[kin]
        self.drive = KinematicDrive(sm.scene.body.drive_deg) \
            if sm.scene.body.drive == "kinematic" else None
        self.last_pin_force = self.last_pin_point = None
        # the wrapping cylinder sits on the hinge's parent body
        joint_body = next(i for i, d in enumerate(sm.body_defs) if d.joint is not None
                          and d.joint.name == "knee")
        self._wrap_body = sm.body_names.index(sm.body_defs[joint_body].parent)
        self.time = 0.0
        self.steps = 0
        self.last_tissue_torque = 0.0
        # points fixed on bodies: the riding vertices, then the pins
        self._att_body, self._att_local = self._kin_body, self._kin_local
        if sm.pins is not None:
            self._att_body = np.concatenate([self._kin_body, sm.pins.body])
            self._att_local = np.concatenate([self._kin_local, sm.pins.local])
        self._att_load = np.zeros((len(self._att_body), 3))
        # the last step's loads on the distal bones, kept to split its hinge
        # torque by tissue (:meth:`torque_parts`): where they acted (the start
        # of its last substep) and the projected constraints' share
        cm = sm.cell
        self._load_pos = self.state.vert_pos.copy()
        self._constraint_load = np.zeros((cm.nkin, 3))
        vb = sm.vert_body
        on_distal = (vb >= 0) & sm.hinge.distal[np.maximum(vb, 0)]
        self._kin_distal = np.flatnonzero(on_distal[cm.kin_vert])
        fat_slots = np.flatnonzero((sm.cell_kind[cm.slot_cell] == "fat") & on_distal[cm.slot_vert])
        self._fat_slot_forces = SlotForces(cm, fat_slots)
        self._att_sum = sp.csr_matrix(
            (np.ones(len(self._att_body)), (self._att_body, np.arange(len(self._att_body)))),
            shape=(len(sm.body_names), len(self._att_body)))

    @staticmethod
    def _volume_constraint(sm: SceneModel, contact=None):
        """The scene's :class:`~hybrid.elastic.volume.VolumeConstraint` (with the
        tissue contact's sweeps, if any), or None."""
        mat, sim = sm.scene.materials, sm.scene.simulation
        kinds = {"none": (), "muscle": ("muscle",), "fat": ("fat",),
                 "all": ("muscle", "fat")}[mat.volume_constraint]
        cells = np.flatnonzero(np.isin(sm.cell_kind, kinds))
        if not cells.size and contact is None:
            return None
        sweeps = np.where(sm.cell_kind[cells] == "fat", mat.fat_volume_iterations,
                          mat.volume_iterations) if cells.size else mat.volume_iterations
        return VolumeConstraint(sm.cell, cells, sweeps, sim.backend, mat.volume_tolerance,
                                contact)

    @staticmethod
    def _tissue_contact(sm: SceneModel):
        """The scene's :class:`~hybrid.elastic.contact.TissueContact` (the skin's
        vertices against the skin), or None.

        The skin only: with the muscles' sides as obstacles too, the calf's
        skin pressed onto the hamstrings' and gastrocnemius' bellies crushed
        between the bones behind the flexed knee, and the knee scene diverged
        at 0.41 s (125 degrees)."""
        mat = sm.scene.materials
        fat = np.flatnonzero(sm.cell_kind == "fat")
        if not mat.tissue_contact or not fat.size:
            return None
        cm, sim = sm.cell, sm.scene.simulation
        quads = np.array([cm.cell_vertices(c)[SKIN_QUAD] for c in fat], np.int64)
        tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
        return TissueContact(cm.vert_rest, np.unique(quads), tris, mat.contact_distance,
                             mat.contact_exclude, mat.contact_depth, mat.contact_frequency,
                             sim.dt / sim.substeps, backend=sim.backend)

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
    def attached_points(self, body: np.ndarray, local: np.ndarray, poses=None):
        """``(n, 3)`` world positions and velocities of points fixed on bodies
        (``poses``: a :meth:`body_poses` result, fetched if not given)."""
        rot, origin, omega, vel = self.body_poses() if poses is None else poses
        r = rot[body]
        rel = (r[:, :, 0] * local[:, 0:1] + r[:, :, 1] * local[:, 1:2]
               + r[:, :, 2] * local[:, 2:3])
        return origin[body] + rel, vel[body] + cross_rows(omega[body], rel)

    def riding_vertices(self, poses=None) -> tuple[np.ndarray, np.ndarray]:
        """``(nkin, 3)`` positions and velocities of the riding vertices, from the bones."""
        return self.attached_points(self._kin_body, self._kin_local, poses)

    def advance_tissue(self):
        """Steps 1-3. Returns ``(force (nbody, 3) N, moment (nbody, 3) N m)``: the
        resultant of the tissue's loads on each body (riding vertices, pins,
        wrapping), the moment about the world origin."""
        poses = self.body_poses()
        # riding vertices and pin points: one set of points fixed on bodies
        x, xv = self.attached_points(self._att_body, self._att_local, poses)
        nkin = self.sm.cell.nkin
        p, v = x[:nkin], xv[:nkin]
        st, ctrl = self.state, self.control
        kin = self.sm.cell.kin_vert
        st.vert_pos[kin] = p
        st.vert_vel[kin] = v
        if self.integrator.damping and self._damp_bone:  # relative to each vertex's bone
            _, origin, omega, vel = poses
            b = self.sm.vert_frame_body
            if self._rigid_jit is not None:
                if ctrl.damping_vel is None:
                    ctrl.damping_vel = np.empty_like(st.vert_pos)
                self._rigid_jit(st.vert_pos, b, vel, omega, origin, ctrl.damping_vel)
            else:
                ctrl.damping_vel = rigid_velocities(st.vert_pos, b, vel, omega, origin)
        pins, wrap = self.sm.pins, self.wrapping
        # the loads on the attached points (riding vertices, then pins), summed
        # over the substeps
        load = self._att_load
        load[:] = 0.0
        constraint = np.zeros((nkin, 3))
        if pins is not None:
            pp, pv = x[nkin:], xv[nkin:]
            ctrl.anchor_vel = pv
        if wrap is not None:
            wrap_reaction = np.zeros((len(wrap.verts), 3))
        h = self.dt / self.substeps
        muscles = self.sm.muscles
        # rest shapes for the step, once, at its start time (they change by a
        # factor c^(dt/1 ms) per step: the substeps share them)
        muscles.apply_contraction(ctrl, self.time)
        for s in range(self.substeps):
            if pins is not None:  # the targets at the substep's start, moving on
                ctrl.anchor_target = pp + (s * h) * pv
            ctrl.kin_pos[:] = p + ((s + 1) * h) * v
            self._load_pos[:] = st.vert_pos
            ctrl.kin_vel[:] = v
            if muscles.hill is not None:  # the fibre force at the substep's start
                # (activation: the step's, advanced once per step as it is recorded)
                ctrl.vert_force = muscles.fibre_forces(st, self.time)
                # its stiff parts implicit, at the step's end before the volume projection
                ctrl.after_step = self._fibre_implicit
            self.integrator.step(st, ctrl)
            if muscles.hill is not None:  # the integrators leave kinematic vertices' out
                load[:nkin] += (ctrl.vert_force + self._fibre_extra)[kin]
            load[:nkin] += st.kin_force
            if st.constraint_force is not None:
                constraint += st.constraint_force
            if pins is not None:
                load[nkin:] += st.anchor_force
            if wrap is not None:
                wrap_reaction += st.contact_force
        load /= self.substeps
        self._constraint_load = constraint / self.substeps
        if pins is not None:
            self.last_pin_force = load[nkin:].copy()
            self.last_pin_point = pp
        # per-body resultants: one sparse sum over the attached points
        fm = self._att_sum @ np.concatenate([load, cross_rows(x, load)], axis=1)
        fb, mb = fm[:, :3], fm[:, 3:]
        if wrap is not None:  # the candidates in contact, on the wrapping body
            on = np.flatnonzero((wrap_reaction != 0.0).any(axis=1))
            fw = wrap_reaction[on] / self.substeps
            fb[self._wrap_body] += fw.sum(axis=0)
            mb[self._wrap_body] += cross_rows(st.vert_pos[wrap.verts[on]], fw).sum(axis=0)
        return fb, mb

    def _fibre_implicit(self, state) -> None:
        """``control.after_step`` of the Hill model: the fibre force's implicit
        correction; its forces kept for the bones' loads."""
        self._fibre_extra = self.sm.muscles.fibre_implicit(state, self.integrator.dt)

    def tissue_hinge_torque(self, force_b, moment_b, axis_world) -> float:
        """Moment about the hinge axis of the tissue loads on the distal bodies, N m
        (from :meth:`advance_tissue`'s per-body resultants)."""
        d = self.sm.hinge.distal
        p = self.hinge_point_world()
        f, m = force_b[d].sum(axis=0).tolist(), moment_b[d].sum(axis=0).tolist()
        # the moment about the pivot, m - p x f, along the axis (3-vectors: plain floats)
        mp = (m[0] - (p[1] * f[2] - p[2] * f[1]), m[1] - (p[2] * f[0] - p[0] * f[2]),
              m[2] - (p[0] * f[1] - p[1] * f[0]))
        a = axis_world
        return float(mp[0] * a[0] + mp[1] * a[1] + mp[2] * a[2])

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
            self.sm.hinge.distal[pins.body], pins.end)
        meas = m.measure(self.state, self.control, (self.distal_rotation(),
                                                     self.hinge_point_world()), pin,
                         load_pos=self._load_pos)
        excitation, activation = m.levels(self.time)
        length = m.path_lengths(self.state.vert_pos)
        if m.hill is not None:
            norm_length, norm_velocity = m.last_norm_length, m.last_norm_velocity
        else:
            norm_length, norm_velocity = length / m.rest_length, np.zeros(m.nmuscle)
        meas.update(excitation=excitation, activation=activation, fibre_length=length,
                    fibre_length_norm=norm_length, fibre_velocity_norm=norm_velocity)
        fat, constraint = self.torque_parts()
        out = {"time": self.time, "angle": self.angle, "velocity": self.velocity,
               "tissue_torque": self.last_tissue_torque, "fat_torque": fat,
               "constraint_torque": constraint,
               "unattributed_torque": (self.last_tissue_torque - float(meas["knee_torque"].sum())
                                       - fat - constraint),
               "muscle": meas, "muscle_volume": m.volumes(self.state.vert_pos)}
        if with_positions:
            out["vert_pos"] = self.state.vert_pos
            rot, origin, _, _ = self.body_poses()
            out["body_rot"] = rot
            out["body_pos"] = origin
        self._check_finite(out)
        return out

    def torque_parts(self) -> tuple[float, float]:
        """``(fat, constraints)``: the parts of the last step's hinge torque
        (N m) that the fat cells and the projected constraints (volume, tissue
        contact) put on the distal bones; the muscles' own (their cells and
        fibre force) are each muscle's ``knee_torque``. With one substep and
        no stiff substeps (the Hill knee) the muscles' and these sum to
        ``tissue_torque`` to round-off; otherwise the loads are means over
        substeps that these, taken at the last one, approximate, and the
        frame's ``unattributed_torque`` says by how much (also any soft volume
        penalty's share, ``*_volume_ratio > 0``, which is not split)."""
        p, a = self.hinge_point_world(), self.sm.hinge.axis
        x = self._load_pos
        fs = self._fat_slot_forces
        f = fs(x, self.state.cell_rot, self.control.slot_rest)
        fat = float(np.sum(cross_rows(x[self.sm.cell.slot_vert[fs.slots]] - p, f) @ a))
        kd = self._kin_distal
        cons = float(np.sum(cross_rows(x[self.sm.cell.kin_vert[kd]] - p,
                                       self._constraint_load[kd]) @ a))
        return fat, cons

    def _check_finite(self, frame: dict) -> None:
        """The typed error, naming the quantities, if any value of ``frame`` is
        not finite: no NaN is ever stored or drawn."""
        bad = []
        for key, value in frame.items():
            items = value.items() if isinstance(value, dict) else ((None, value),)
            for sub, v in items:
                if not np.isfinite(v).all():
                    bad.append(key if sub is None else f"{key}/{sub}")
        if bad:
            raise DivergenceError(
                "non-finite", self.steps, self.time, f"the frame's {', '.join(bad)} "
                f"{'is' if len(bad) == 1 else 'are'} not finite",
                hint="Check the scene's values; a smaller dt or more substeps if it ran for a while")

    @abc.abstractmethod
    def step(self) -> None:
        """Advance the whole scene by ``dt``, in the module docstring's order."""
