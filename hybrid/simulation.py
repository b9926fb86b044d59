"""One protocol for both simulators, and what they share.

``Simulator`` is what tests, benchmarks and sweeps use: build one from a scene
(``HybridSimulator.from_scene`` — MuJoCo bones — or
``PureSimulator.from_scene`` — the project's own chain of hinges), call
``step()``, read ``time``, ``angles`` and ``velocities`` (one per moving
joint, in ``joint_names`` order; ``angle`` and ``velocity`` are the first
joint's) and ``frame()``.
:func:`hybrid.solvers.make_simulator` picks one by the scene's ``solver``.

The shared part, :class:`SimulatorBase`, owns the elastic side of every
step, in one fixed order:

1. the bone poses at ``t`` (from the subclass) move every riding vertex
   rigidly with its bone (positions and velocities; where the joints are
   free, with each bone's velocity extrapolated over the step, see below);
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

A wrapping cylinder on the proximal bone of the joint ``[body] wrap_joint``
(:mod:`hybrid.skeleton.wrap`) pushes free vertices out of the condyles in
step 3 (the integrator's ``contact``, its stiffness capped per vertex at what
the step that moves the vertex holds); it moves with that bone, and its
reaction goes to it. Tissue against tissue (:class:`hybrid.elastic.contact.TissueContact`:
the skin's vertices kept off the skin where they were apart at rest) is a
position constraint swept with the volume constraint in step 3; its reaction
on riding vertices goes to their bones with the cells'. With
``[materials] contact_bones`` the fat's free vertices are kept off the bones
too (:class:`hybrid.elastic.contact.FieldContact`, each bone's signed
distance field posed where the substep ends); its reaction goes to the bones
at the vertices.

This is a first-order (Lie) splitting: the bones see the tissue forces of the
step and the tissue sees the bones moving with a velocity known at the
step's start, so the coupling adds an O(dt) error on top of the integrators'
own first-order error; both simulators make the same splitting, and their
converged answer is the same. Which velocity matters: with the bones' start
velocity ``v_n`` the riding vertices lag the bones' own step (semi-implicit
Euler moves them with ``v_n+1``) by one step's velocity change, the free
tissue follows them one step late, and its inertial reaction on the bones
(``-m dv / h`` through the cells and the volume projection) is the last
step's: the limb starts as if lighter and runs ahead of the converged
answer (the knee 0.34 deg at 1 ms, first order). ``[simulation] riding_velocity =
"extrapolated"`` moves them with ``2 v_n - v_n-1`` instead, the bones'
velocity over the step to first order: the knee 0.16 deg at 1 ms, falling
faster than the step (0.03 deg at 0.5 ms over the first 0.15 s; a test),
but 0.63 at 2 ms, through the end stop's rebound, where the start velocity
gives 0.56 (docs/reports.md, "Which setting for what"). The default,
``"auto"``, does so with the explicit integrators and keeps the start
velocity with the implicit one, whose own lag that lead offsets (0.69
against 0.30 deg at 1 ms). Under kinematic drives (the bones' motion given, the tissue's reaction
not fed back) the start velocity is kept.
"""

from __future__ import annotations

import abc
import math

import numpy as np

import weakref

from .build import SceneModel
from .elastic import DivergenceError, make_control, make_state
from .elastic.geometry import (body_resultants, cross_rows, rigid_points,  # noqa: F401
                               rigid_velocities, rotation_about)
from .stages import Step, stages_of


#: the models that serve a simulator (one each: :class:`hybrid.build.SceneModel`)
_CLAIMED: "weakref.WeakSet[SceneModel]" = weakref.WeakSet()


class SimulatorBase(abc.ABC):
    """Elastic side of both simulators (see the module docstring)."""

    solver = "base"

    def __init__(self, sm: SceneModel):
        if sm in _CLAIMED:
            raise ValueError(f"the model of scene {sm.scene.name!r} already serves a simulator "
                             f"(its components keep that run's memory); build one model per "
                             f"simulator: hybrid.build.assemble(scene)")
        _CLAIMED.add(sm)
        self.sm = sm
        sim = sm.scene.simulation
        self.dt = sim.dt
        self.substeps = sim.substeps
        #: the model's parts a step uses (see :class:`hybrid.build.SceneModel`)
        self.integrator = sm.integrator
        self.tissue_contact, self.bone_contact = sm.tissue_contact, sm.bone_contact
        self.wrapping = sm.wrapping
        self._field_load = None  # the last step's bone-contact loads: (body, point, force)
        self._part_rows = None  # torque_parts' rows per joint, made on first use
        self._damp_bone = sm.scene.materials.damping_relative_to == "bone"
        self._extrapolate = (sim.riding_velocity == "extrapolated"
                             or (sim.riding_velocity == "auto" and sim.integrator != "implicit"))
        #: ``(steps, omega, vel)`` the bodies' velocities at the last step's start
        self._last_motion = None
        # the compiled kernels (the reference field, attached points, per-body
        # resultants), with the numba backend; None: their numpy references
        self._kernels = None
        if self.integrator.backend == "numba":
            from .elastic import kernels
            self._kernels = kernels
        self.state = make_state(sm.cell)
        self.control = make_control(sm.cell, self.state)
        if sm.pins is not None:  # pins at their rest points until the first step
            self.control.anchor_target = sm.pins.anchors.mean @ sm.cell.vert_rest
        self.integrator.warm_up(self.state, self.control)
        pts = sm.points
        self._kin_body, self._kin_local = pts.body[:pts.nkin], pts.local[:pts.nkin]
        #: the moving joints' names, and whether they follow kinematic drives
        #: (every one or none: the scene's check)
        self.joint_names = sm.joint_names
        self.kinematic = sm.first_joint.drive is not None
        self.last_pin_force = self.last_pin_point = None
        self.time = 0.0
        self.steps = 0
        #: ``(njoint,)`` the tissue's generalized force on each joint in the last step, N m
        self.last_tissue_torques = np.zeros(len(sm.hinges))
        #: while settling: ``t -> (angles, velocities)`` the joints follow,
        #: and ``t -> (blend, rate)`` the ramp from the rest pose
        self._prescribed = self._settle_blend = None
        #: the root's prescribed motion (a recorded pelvis), or None: fixed
        self.root = sm.root
        # the external torques' curves (None: no joint has one)
        self._external = ([np.asarray(h.torque, float).reshape(-1, 2) for h in sm.hinges]
                          if any(h.torque for h in sm.hinges) else None)
        self._no_external = np.zeros(len(sm.hinges))
        #: ``(njoint,)`` the external torques applied in the last step, N m
        self.last_external_torques = self._no_external
        # the points on the bodies (riding vertices, pins, tendons); the moving
        # ones' places in the body frames change with their joints' angles
        self._att_body, self._att_local = pts.body, pts.local.copy()
        self._tendon_at = pts.tendons
        self._att_load = np.zeros((len(self._att_body), 3))
        # tendon points that move on their bones as a joint turns (coupled
        # motions), and their generalized force through that motion in the
        # last step (N m per joint, part of the tissue's)
        self._moving, self._moving_at = pts.moving, pts.moving_at
        self._moving_torque = np.zeros(len(sm.hinges))
        self._moving_along = None
        # the last step's loads on the distal bones, kept to split its hinge
        # torque by tissue (:meth:`torque_parts`): where they acted (the start
        # of its last substep) and the projected constraints' share
        self._load_pos = self.state.vert_pos.copy()
        self._constraint_load = np.zeros((sm.cell.nkin, 3))
        #: the step's parts, in the order their loads are summed (:mod:`hybrid.stages`)
        self.stages = stages_of(self)

    @classmethod
    def from_scene(cls, scene):
        from .build import assemble
        return cls(assemble(scene))

    # -- the whole dynamic state (hybrid.simstate) -------------------------
    def get_state(self):
        """An independent copy of everything a step changes
        (:class:`hybrid.simstate.SimState`; it pickles)."""
        from .simstate import SimState, capture
        return SimState(self.solver, self.sm.scene.name, self.time, self.steps,
                        self._bones_state(), capture(self))

    def set_state(self, state) -> None:
        """Continue from ``state`` (taken from this simulator or one built from
        the same scene): the run goes on as it went from there, bit for bit."""
        from .simstate import SimState, restore
        if not isinstance(state, SimState):
            raise TypeError(f"set_state takes a SimState (from get_state), got "
                            f"{type(state).__name__}")
        if (state.solver, state.scene) != (self.solver, self.sm.scene.name):
            raise ValueError(f"a state of the {state.solver} solver on scene {state.scene!r} "
                             f"does not fit this {self.solver} simulator of "
                             f"{self.sm.scene.name!r}")
        try:
            restore(self, state.parts)
        except (AttributeError, IndexError, TypeError) as e:
            raise ValueError(f"the state does not fit this simulator (taken from one built "
                             f"from other settings): {e}") from None
        self._set_bones_state(state.bones)

    @abc.abstractmethod
    def _bones_state(self):
        """A copy of the bones' own state (what :meth:`get_state` keeps beside the parts)."""

    @abc.abstractmethod
    def _set_bones_state(self, bones) -> None:
        """Write :meth:`_bones_state`'s copy back."""

    # -- to be provided by the subclasses --------------------------------
    @abc.abstractmethod
    def body_poses(self):
        """``(R (nbody, 3, 3), origin (nbody, 3), omega (nbody, 3), v_origin (nbody, 3))``."""

    @property
    @abc.abstractmethod
    def angles(self) -> np.ndarray:
        """``(njoint,)`` joint angles, rad (``joint_names`` order; knee flexion positive)."""

    @property
    @abc.abstractmethod
    def velocities(self) -> np.ndarray:
        """``(njoint,)`` joint angular velocities, rad/s."""

    @property
    def angle(self) -> float:
        """The first moving joint's angle, rad."""
        return float(self.angles[0])

    @property
    def velocity(self) -> float:
        """The first moving joint's angular velocity, rad/s."""
        return float(self.velocities[0])

    @property
    def drive(self):
        """The first joint's kinematic drive, or None."""
        return self.sm.first_joint.drive

    @property
    def last_tissue_torque(self) -> float:
        """The tissue's torque on the first joint in the last step, N m."""
        return float(self.last_tissue_torques[0])

    def initial_angles(self) -> np.ndarray:
        """``(njoint,)`` the joints' angles at t = 0, rad."""
        return np.array([h.initial for h in self.sm.hinges])

    def drive_state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(angles, velocities)`` the kinematic drives prescribe at ``t``."""
        hs = self.sm.hinges
        return (np.array([h.drive.angle(t) for h in hs]),
                np.array([h.drive.velocity(t) for h in hs]))

    @abc.abstractmethod
    def set_joint_state(self, angles: np.ndarray, velocities: np.ndarray) -> None:
        """Put the joints at ``angles`` (rad) moving at ``velocities`` (rad/s)."""

    def external_torques(self, t: float) -> np.ndarray:
        """``(njoint,)`` the scenes' external joint torques at ``t`` (N m; a
        joint's curve piecewise linear, its end values held)."""
        return self._external_at(t) if self._external is not None else self._no_external

    def _external_at(self, t: float) -> np.ndarray:
        return np.array([np.interp(t, c[:, 0], c[:, 1]) if len(c) else 0.0
                         for c in self._external])

    def _start_moving(self) -> None:
        """At t = 0 a recorded motion's bones may already move (its first
        velocities: a walk does not start from rest): the free vertices get
        their segments' rigid motion too, so the tissue starts moving with
        its bones instead of being jerked by them (a leg carried rigidly
        stays undeformed)."""
        if not self.sm.scene.motion.file:
            return
        self.set_joint_state(*self.drive_state(0.0))
        _, origin, omega, vel = self.body_poses()
        free = self.sm.cell.free_vert
        self.state.vert_vel[free] += rigid_velocities(
            self.state.vert_pos[free], self.sm.vert_frame_body[free], vel, omega, origin)

    def root_state(self, t: float):
        """``(rot, origin, omega, vel)`` of the root body at ``t`` where a
        recorded motion moves it (:class:`hybrid.motion.RootMotion`; while
        settling, its rotations brought from 0 to their first values along
        the joints' ramp, its translation held), else None."""
        root = self.root
        if root is None:
            return None
        if self._settle_blend is None:
            return root.state(max(t, 0.0))
        b, rate = self._settle_blend(t)
        return root.pose(*root.settling(b, rate))

    def prescribed_state(self, t: float):
        """``(angles, velocities)`` at ``t`` where the joints follow a
        prescription (settling, or kinematic drives); None where they are free."""
        if self._prescribed is not None:
            return self._prescribed(t)
        return self.drive_state(t) if self.kinematic else None

    def settle(self) -> None:
        """Bring the joints from 0 (the anatomy's pose, where the tissue is at
        rest) to their initial angles before t = 0: driven along a smoothstep
        over 70 % of ``[simulation] settle`` s and held for the rest, the
        muscles' activation at its t = 0 value (its floor, or an activations
        file's first row; time runs from -settle to 0, activation dynamics
        start at t = 0). Without
        it a scene starting flexed would begin with its tissue torn from its
        bones. Nothing of it is recorded; ``time`` and ``steps`` start at 0
        after it, the joints at rest at their initial angles, or, where a
        recorded motion drives them, moving at its first velocities with the
        tissue carried along (:meth:`_start_moving`)."""
        q1 = self.initial_angles()
        total = self.sm.scene.simulation.settle
        turned = self.root is not None and self.root.turned_at_start
        if total > 0 and (np.any(q1) or turned):
            self._settle(q1, total)
        self._start_moving()

    def _settle(self, q1: np.ndarray, total: float) -> None:
        """:meth:`settle`'s ramp to ``q1`` over ``total`` s."""
        n = int(round(total / self.dt))
        ramp = 0.7 * n * self.dt

        def blend(t):  # the smoothstep from 0 to 1 and its rate
            x = min(1.0, max(0.0, (t + n * self.dt) / ramp))
            return x * x * (3 - 2 * x), 6 * x * (1 - x) / ramp

        def along(t):
            b, rate = blend(t)
            return q1 * b, q1 * rate
        self._prescribed = along
        self._settle_blend = blend
        self.time = -n * self.dt
        self.set_joint_state(*along(self.time))
        try:
            for _ in range(n):
                self.step()
        except DivergenceError as e:
            raise DivergenceError(
                e.reason, e.step, self.time, f"while settling the joints to their initial "
                f"angles {np.round(np.degrees(q1), 3).tolist()} deg before t = 0 (time runs "
                f"from -{total:g} s): {str(e).split(': ', 1)[-1]}", e.cells, e.verts,
                hint=f"Lengthen [simulation] settle (now {total:g} s) or start nearer 0") from None
        finally:
            self._prescribed = self._settle_blend = None
        self.time, self.steps = 0.0, 0
        self.set_joint_state(*(self.drive_state(0.0) if self.kinematic
                               else (q1, np.zeros_like(q1))))

    def joint_frames(self, poses=None) -> tuple[np.ndarray, np.ndarray]:
        """``(points (njoint, 3), axes (njoint, 3))``: each moving joint's axis
        now (world): its body's origin (the joint centre), its axis turned
        with the body."""
        rot, origin, _, _ = self.body_poses() if poses is None else poses
        hs = self.sm.hinges
        b = [h.body for h in hs]
        axes = np.einsum("nij,nj->ni", rot[b], np.array([h.axis for h in hs]))
        return origin[b].copy(), axes

    # -- the shared elastic part of a step ---------------------------------
    def attached_points(self, body: np.ndarray, local: np.ndarray, poses=None):
        """``(n, 3)`` world positions and velocities of points fixed on bodies
        (``poses``: a :meth:`body_poses` result, fetched if not given)."""
        rot, origin, omega, vel = self.body_poses() if poses is None else poses
        if self._kernels is None:
            return rigid_points(body, local, rot, origin, omega, vel)
        x, v = np.empty((len(body), 3)), np.empty((len(body), 3))
        c = np.ascontiguousarray
        self._kernels.rigid_points(body, c(local, float), c(rot), c(origin), c(omega), c(vel),
                                   x, v)
        return x, v

    def _place_moving(self, poses):
        """Put the tendon points on coupled motions where their joints' angles
        now say (on their bodies); ``(nmoving, 3)`` their world rates per
        radian of those joints, or None where none move."""
        if self._moving is None:
            return None
        local, rate = self._moving.local(self.angles)
        self._att_local[self._moving_at] = local
        return self._moving.turned(poses[0], self._att_body[self._moving_at], rate)

    def _add_moving_velocity(self, vel, index, along) -> None:
        """Add the moving points' own velocity (``along`` times their joints'
        rates) to ``vel[index]`` in place."""
        self._moving.add_velocity(vel, index, along, self.velocities)

    def tendon_points(self, poses=None):
        """``(points (npoint, 3), velocities (npoint, 3), own)``: the tendons'
        points now (world), coupled motions included; ``own``: per joint,
        ``(index, rate (k, 3))`` the points moving on their bodies with it
        and their world rates per radian (None where none move)."""
        poses = self.body_poses() if poses is None else poses
        along = self._place_moving(poses)
        at = self._tendon_at
        x, xv = self.attached_points(self._att_body[at], self._att_local[at], poses)
        if along is None:
            return x, xv, None
        self._add_moving_velocity(xv, self._moving.index, along)
        return x, xv, self._own_by_joint(along)

    def _own_by_joint(self, along):
        """Per joint ``(index into the tendon points, rate)`` of its moving points."""
        j = self._moving.joint
        return [(self._moving.index[j == k], along[j == k]) for k in range(len(self.sm.hinges))]

    def riding_vertices(self, poses=None) -> tuple[np.ndarray, np.ndarray]:
        """``(nkin, 3)`` positions and velocities of the riding vertices, from the bones."""
        return self.attached_points(self._kin_body, self._kin_local, poses)

    def advance_tissue(self, extrapolate: bool = False):
        """Steps 1-3 (``extrapolate``: see :meth:`_riding_motion`). Returns
        ``(force (nbody, 3) N, moment (nbody, 3) N m)``: the resultant of the
        tissue's loads on each body (riding vertices, pins, wrapping, the
        bones' contact), the moment about the world origin."""
        self._poses = self.body_poses()  # as they are (the bones' own dynamics reads them)
        poses = self._riding_motion(self._poses, extrapolate)
        # riding vertices, pin and tendon points: one set of points on bodies
        along = self._moving_along = self._place_moving(poses)
        x, xv = self.attached_points(self._att_body, self._att_local, poses)
        if along is not None:
            self._add_moving_velocity(xv, self._moving_at, along)
        nkin = self.sm.cell.nkin
        st, ctrl = self.state, self.control
        kin = self.sm.cell.kin_vert
        if self._kernels is not None:
            self._kernels.set_rows(st.vert_pos, st.vert_vel, kin, x, xv)
        else:
            st.vert_pos[kin] = x[:nkin]
            st.vert_vel[kin] = xv[:nkin]
        if self.integrator.damping and self._damp_bone:  # relative to each vertex's bone
            # at the step's start, as the free vertices' velocities are (not
            # the extrapolated motion the riding vertices follow over the step)
            _, origin, omega, vel = self._poses
            b = self.sm.vert_frame_body
            if self._kernels is not None:
                if ctrl.damping_vel is None:
                    ctrl.damping_vel = np.empty_like(st.vert_pos)
                self._kernels.rigid_velocities(st.vert_pos, b, vel, omega, origin,
                                               ctrl.damping_vel)
            else:
                ctrl.damping_vel = rigid_velocities(st.vert_pos, b, vel, omega, origin)
        # the loads on the attached points, summed over the substeps
        self._att_load[:] = 0.0
        step = Step(poses, x, xv, self._att_load, self.dt / self.substeps, nkin)
        # rest shapes for the step, once, at its start time (they change by a
        # factor c^(dt/1 ms) per step: the substeps share them)
        self.sm.muscles.apply_contraction(ctrl, self.time)
        for stage in self.stages:
            stage.begin(step)
        for s in range(self.substeps):
            for stage in self.stages:
                stage.before(step, s)
            self.integrator.step(st, ctrl)
            for stage in self.stages:
                stage.after(step, s)
        step.load /= self.substeps
        if along is not None:
            self._moving_torque = self._moving.joint_torques(step.load, along,
                                                             len(self.sm.hinges), self._moving_at)
        # per-body resultants over the attached points, then each stage's
        fm = self._resultants(self._att_body, x, step.load)
        for stage in self.stages:
            stage.end(step, fm)
        return fm[:, :3], fm[:, 3:]

    def _riding_motion(self, poses, extrapolate: bool):
        """``poses`` with the velocities the riding vertices move with over the
        step: where ``extrapolate`` (the joints free: their motion answers the
        tissue's reaction) and ``riding_velocity`` says so (``"extrapolated"``,
        or ``"auto"`` with an explicit integrator), each body's
        angular and linear velocity ``2 v_n - v_n-1`` from this step's and the
        last one's (the velocity MuJoCo's semi-implicit Euler gives the bones
        over the step, to first order; none before a second step); else the
        step's start velocities (kinematic drives: the bones' motion is given,
        the tissue's reaction does not feed back into it)."""
        rot, origin, omega, vel = poses
        last, self._last_motion = self._last_motion, (self.steps, omega.copy(), vel.copy())
        if (not (extrapolate and self._extrapolate) or last is None
                or last[0] != self.steps - 1):
            return poses
        return rot, origin, 2.0 * omega - last[1], 2.0 * vel - last[2]

    def _resultants(self, body, x, load) -> np.ndarray:
        """``(nbody, 6)`` each body's resultant force and moment about the world
        origin of ``load`` on its points ``x`` (compiled with numba)."""
        nbody = len(self.sm.body_names)
        if self._kernels is None:
            return body_resultants(body, x, load, nbody)
        out = np.zeros((nbody, 6))
        self._kernels.body_resultants(body, np.ascontiguousarray(x, float),
                                      np.ascontiguousarray(load, float), out)
        return out

    def _fibre_implicit(self, state) -> None:
        """``control.after_step`` of the Hill model: the fibre force's implicit
        correction; its forces kept for the bones' loads."""
        self._fibre_extra = self.sm.muscles.fibre_implicit(state, self.integrator.dt)

    def tissue_joint_torques(self, force_b, moment_b) -> np.ndarray:
        """``(njoint,)`` moment about each moving joint's axis of the tissue loads
        on the bodies it moves, N m: the generalized forces (from
        :meth:`advance_tissue`'s per-body resultants, at the poses it used)."""
        rot, origin = self._poses[0], self._poses[1]
        hs = self.sm.hinges
        out = np.empty(len(hs))
        for j, h in enumerate(hs):  # a handful of joints
            d = h.distal
            f, m = force_b[d].sum(axis=0).tolist(), moment_b[d].sum(axis=0).tolist()
            p, a = origin[h.body].tolist(), (rot[h.body] @ h.axis).tolist()
            # the moment about the pivot, m - p x f, along the axis (3-vectors: plain floats)
            mp = (m[0] - (p[1] * f[2] - p[2] * f[1]), m[1] - (p[2] * f[0] - p[0] * f[2]),
                  m[2] - (p[0] * f[1] - p[1] * f[0]))
            out[j] = mp[0] * a[0] + mp[1] * a[1] + mp[2] * a[2]
        return out

    def distal_rotation(self) -> np.ndarray:
        """The first joint's body's rotation (world)."""
        return self.body_poses()[0][self.sm.first_joint.body]

    # -- measurements -------------------------------------------------------
    def frame(self, with_positions: bool = True) -> dict:
        """Everything a results frame holds, at the current time: ``joints``
        (name -> ``angle``, ``velocity``, ``tissue_torque`` and its parts),
        ``muscle`` (:meth:`hybrid.muscles.MuscleSet.measure` and the levels and
        lengths), ``muscle_volume``, where a recorded motion moves the
        skeleton's root ``root`` (its coordinates by their OpenSim names ->
        ``(value, speed)``, rad or m and per s) and, ``with_positions``, the vertices and the body
        poses."""
        m = self.sm.muscles
        pins = self.sm.pins
        poses = self.body_poses()
        frames = self.joint_frames(poses)
        pin = None if pins is None or self.last_pin_force is None else (
            self.last_pin_force, self.last_pin_point, pins.muscle, pins.body, pins.end)
        tendon, _, own = self.tendon_points(poses)
        if own is not None:  # the rates now, and where the last loads acted
            own = list(zip(own, self._own_by_joint(self._moving_along)
                           if self._moving_along is not None else own))
        meas = m.measure(self.state, self.control, frames, pin, load_pos=self._load_pos,
                         tendon_points=tendon, tendon_own=own)
        excitation, activation = m.levels(self.time)
        length = meas["fibre_length"]
        if m.hill is not None:
            norm_length, norm_velocity = m.last_norm_length.copy(), m.last_norm_velocity.copy()
        else:
            norm_length, norm_velocity = length / m.rest_length, np.zeros(m.nmuscle)
        meas.update(excitation=excitation, activation=activation,
                    fibre_length_norm=norm_length, fibre_velocity_norm=norm_velocity,
                    mtu_length=m.mtu_lengths(self.state.vert_pos, length))
        fat, constraint = self.torque_parts(frames)
        q, qd, tt = self.angles, self.velocities, self.last_tissue_torques
        muscles_torque = meas["torque"].sum(axis=0)
        ext = self.last_external_torques
        joints = {name: {"angle": float(q[j]), "velocity": float(qd[j]),
                         "tissue_torque": float(tt[j]), "external_torque": float(ext[j]),
                         "fat_torque": float(fat[j]),
                         "constraint_torque": float(constraint[j]),
                         "unattributed_torque": float(tt[j] - muscles_torque[j] - fat[j]
                                                      - constraint[j])}
                  for j, name in enumerate(self.joint_names)}
        out = {"time": self.time, "joints": joints, "muscle": meas,
               "muscle_volume": m.volumes(self.state.vert_pos)}
        if self.root is not None:
            q, qd = self.root.coordinates(self.time)
            out["root"] = {n: {"value": float(a), "speed": float(b)}
                           for n, a, b in zip(self.root.names, q, qd)}
        if with_positions:
            out["vert_pos"] = self.state.vert_pos
            rot, origin, _, _ = poses
            out["body_rot"] = rot
            out["body_pos"] = origin
        self._check_finite(out)
        return out

    def torque_parts(self, frames=None) -> tuple[np.ndarray, np.ndarray]:
        """``(fat, constraints)``, each ``(njoint,)``: the parts of the last
        step's joint torques (N m) that the fat cells and the projected
        constraints (volume, tissue contact) put on the bodies each joint
        moves; the muscles' own (their cells and fibre force) are each
        muscle's ``torque``. With one substep and no stiff substeps (the Hill
        knee) the muscles' and these sum to ``tissue_torque`` to round-off;
        otherwise the loads are means over substeps that these, taken at the
        last one, approximate, and the frame's ``unattributed_torque`` says by
        how much (also any soft volume penalty's share, ``*_volume_ratio >
        0``, which is not split)."""
        points, axes = self.joint_frames() if frames is None else frames
        x = self._load_pos
        cm = self.sm.cell
        fs = self.sm.fat_slot_forces
        f = fs(x, self.state.cell_rot, self.control.slot_rest)
        if self._part_rows is None:  # per joint: the rows of the fat slots and riding vertices it moves
            fv, kin = cm.slot_vert[fs.slots], cm.kin_vert
            self._part_rows = []
            for moved in self.sm.vert_joint:
                on, kd = np.flatnonzero(moved[fv]), np.flatnonzero(moved[kin])
                self._part_rows.append((on, fv[on], kd, kin[kd]))
        nj = len(points)
        fat, cons = np.zeros(nj), np.zeros(nj)
        k = self._kernels
        for j, (on, verts, kd, kin_verts) in enumerate(self._part_rows):  # a handful of joints
            if k is not None:  # the same moments, summed compiled
                k.axial_moments(np.zeros(len(on), np.int64), x, verts, f, on, points[j],
                                axes[j], fat[j:j + 1])
                k.axial_moments(np.zeros(len(kd), np.int64), x, kin_verts,
                                self._constraint_load, kd, points[j], axes[j], cons[j:j + 1])
            else:
                fat[j] = np.sum(cross_rows(x[verts] - points[j], f[on]) @ axes[j])
                cons[j] = np.sum(cross_rows(x[kin_verts] - points[j], self._constraint_load[kd])
                                 @ axes[j])
            if self._field_load is not None:  # the bone contact's reaction
                fb, fx, ff = self._field_load
                on = self.sm.hinges[j].distal[fb]
                cons[j] += np.sum(cross_rows(fx[on] - points[j], ff[on]) @ axes[j])
        return fat, cons

    def _check_finite(self, frame: dict) -> None:
        """The typed error, naming the quantities, if any value of ``frame`` is
        not finite: no NaN is ever stored or drawn."""
        # one sum of everything (a NaN or an infinity anywhere makes it not
        # finite; finite values that overflow it only send it to the naming)
        total, tables = 0.0, [frame]
        while tables:
            for value in tables.pop().values():
                if isinstance(value, dict):
                    tables.append(value)
                elif isinstance(value, float):
                    total += value
                else:  # an array's own sum: half np.sum's cost
                    total += float(value.sum() if isinstance(value, np.ndarray)
                                   else np.sum(value))
        if math.isfinite(total):
            return
        flat = {}

        def walk(key, value):
            if isinstance(value, dict):
                for sub, v in value.items():
                    walk(f"{key}/{sub}", v)
            else:
                flat[key] = value
        for key, value in frame.items():
            walk(key, value)
        bad = [k for k, v in flat.items() if not np.isfinite(v).all()]
        if bad:
            raise DivergenceError(
                "non-finite", self.steps, self.time, f"the frame's {', '.join(bad)} "
                f"{'is' if len(bad) == 1 else 'are'} not finite",
                hint="Check the scene's values; a smaller dt or more substeps if it ran for a while")

    def step(self) -> None:
        """Advance the whole scene by ``dt``, in the module docstring's order:
        the one template both simulators follow (``_before_tissue`` ->
        the elastic side -> ``_advance_bones`` -> ``_after_step``)."""
        prescribed = self.prescribed_state(self.time + self.dt)
        self._before_tissue(prescribed)
        # the bones' velocities extrapolated over the step where they are free
        force_b, moment_b = self.advance_tissue(extrapolate=prescribed is None)  # steps 1-3
        self.last_tissue_torques = (self.tissue_joint_torques(force_b, moment_b)
                                    + self._moving_torque)
        if prescribed is None:
            self.last_external_torques = self.external_torques(self.time)
        self._advance_bones(force_b, moment_b, prescribed)  # step 4
        self.time += self.dt
        self.steps += 1
        self._after_step()

    def _before_tissue(self, prescribed) -> None:
        """Before the elastic side reads the bones (``prescribed``: the joints'
        state at the step's end where they follow one, else None)."""

    @abc.abstractmethod
    def _advance_bones(self, force_b, moment_b, prescribed) -> None:
        """Move the bones over the step: dynamics under the tissue's loads
        (``(nbody, 3)`` forces and moments about the world origin, N and N m),
        :attr:`last_tissue_torques` and :attr:`last_external_torques`, or to
        ``prescribed`` ``(angles, velocities)`` where it is given."""

    def _after_step(self) -> None:
        """After the step (the time advanced): checks."""
