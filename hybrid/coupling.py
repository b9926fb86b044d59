"""The coupled simulator: bones in MuJoCo, muscles and fat in the elastic layer.

This module is the only place that touches both worlds. One step, always in
this order (see :mod:`hybrid.simulation` for the splitting and its accuracy):

1. read the bone poses and velocities from ``MjData`` and move every riding
   vertex with its bone;
2. advance the elastic layer (``substeps`` substeps);
3. turn the cells' reaction on the riding vertices into one force and torque
   per body and apply them through ``mj_applyFT`` into ``qfrc_applied``,
   which is zeroed first;
4. ``mj_step`` (split as ``mj_step1`` before step 1, so that the poses read
   are those of time t, and ``mj_step2`` after step 3; or, for kinematically
   driven joints, set the prescribed angles and velocities and ``mj_forward``).

The MuJoCo model keeps the scene's moving joints (``[joints]``) and welds the
others at 0.
"""

from __future__ import annotations


import math

import mujoco
import numpy as np

from .build import SceneModel
from .skeleton import build_spec, reduced
from .elastic.geometry import cross_rows
from .progress import log
from .simulation import SimulatorBase


class HybridSimulator(SimulatorBase):
    """MuJoCo skeleton + elastic tissue. ``model``/``data`` are MuJoCo's."""

    solver = "hybrid"

    def __init__(self, sm: SceneModel):
        _route_mujoco_warnings()
        super().__init__(sm)
        gravity = sm.cell.gravity
        spec = build_spec(sm.body_defs, sm.tissue.bone_meshes, gravity=gravity,
                          timestep=self.dt, moving_root=sm.root is not None)
        self.spec = reduced(spec, self.joint_names)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        self._bodies = np.array([self.model.body(n).id for n in sm.body_names])
        self._root_of = self.model.body_rootid[self._bodies]  # each body's tree's root
        # a moving root (a recorded pelvis): the mocap body it places, and its
        # motion at the time it was last placed (MuJoCo gives a mocap body no
        # velocity: body_poses adds it to every body's)
        self._mocap = int(self.model.body_mocapid[self._bodies[0]])
        self._root_now = None
        ids = [self.model.joint(n).id for n in self.joint_names]
        #: ``(njoint,)`` the moving joints' addresses in ``data.qpos`` and in
        #: ``data.qvel`` (and every dof array: ``qfrc_applied``, ``qfrc_bias``, ...)
        self.qpos_adr = np.array([self.model.jnt_qposadr[i] for i in ids], np.int64)
        self.dof_adr = np.array([self.model.jnt_dofadr[i] for i in ids], np.int64)
        self.data.qpos[self.qpos_adr] = self.initial_angles()
        self._place_root(0.0)
        mujoco.mj_forward(self.model, self.data)
        #: ``(njoint,)`` generalized force the tissues applied to each joint in the
        #: last step (MuJoCo's ``qfrc_applied``), N m
        self.joint_qfrc = np.zeros(len(ids))
        # MuJoCo's warning counts (a live view of the data's) and the bad-qacc one
        self._warnings = self.data.warning.number
        self._bad_qacc = int(self._warnings[mujoco.mjtWarning.mjWARN_BADQACC])
        self.settle()

    @property
    def angles(self) -> np.ndarray:
        return self.data.qpos[self.qpos_adr].copy()

    @property
    def velocities(self) -> np.ndarray:
        return self.data.qvel[self.dof_adr].copy()

    def _bones_state(self):
        import copy
        return copy.copy(self.data)  # every field: the derived ones a frame reads too

    def set_joint_state(self, angles, velocities) -> None:
        self._last_motion = None  # no extrapolation across the jump
        self.data.qpos[self.qpos_adr] = angles
        self.data.qvel[self.dof_adr] = velocities
        self._place_root(self.time)
        mujoco.mj_forward(self.model, self.data)

    def _place_root(self, t: float) -> None:
        """Put the moving root (if any) where its motion has it at ``t``."""
        state = self.root_state(t)
        self._root_now = state
        if state is None:
            return
        rot, origin, _, _ = state
        self.data.mocap_pos[self._mocap] = origin
        mujoco.mju_mat2Quat(self.data.mocap_quat[self._mocap], np.ascontiguousarray(rot).ravel())

    def _set_bones_state(self, bones) -> None:
        mujoco.mj_copyData(self.data, self.model, bones)
        self._place_root(self.time)

    def body_poses(self):
        d = self.data
        b = self._bodies
        # mj_objectVelocity (world frame, at each body's origin) for all at
        # once: cvel is at the subtree's centre of mass; the same numbers
        if self._kernels is not None:  # the same arithmetic in one call
            n = len(b)
            rot, origin = np.empty((n, 3, 3)), np.empty((n, 3))
            omega, vel = np.empty((n, 3)), np.empty((n, 3))
            self._kernels.body_motion(b, self._root_of, d.xmat, d.xpos, d.cvel, d.subtree_com,
                                      rot, origin, omega, vel)
        else:
            rot = d.xmat[b].reshape(-1, 3, 3)
            origin = d.xpos[b].copy()
            omega = d.cvel[b, :3].copy()
            vel = d.cvel[b, 3:] - cross_rows(origin - d.subtree_com[self._root_of], omega)
        if self._root_now is not None:  # the moving root's motion carries every body
            _, o, w, v = self._root_now
            omega += w
            vel += v + cross_rows(w, origin - o)
        return rot, origin, omega, vel

    def apply_tissue_forces(self, force_b: np.ndarray, moment_b: np.ndarray) -> None:
        """Step 3: each body's resultant (force, moment about the world origin,
        ``(nbody, 3)``) at the body's CoM into ``qfrc_applied``, and the
        joints' share of the tendon points' coupled motions."""
        m, d = self.model, self.data
        com = d.xipos[self._bodies]
        if self._kernels is not None:
            torque = np.empty_like(moment_b)
            self._kernels.com_torques(np.ascontiguousarray(moment_b), com,
                                      np.ascontiguousarray(force_b), torque)
        else:
            torque = moment_b - cross_rows(com, force_b)
        d.qfrc_applied[:] = 0.0
        for i, bid in enumerate(self._bodies):  # a handful of bodies
            mujoco.mj_applyFT(m, d, force_b[i], torque[i], com[i], int(bid), d.qfrc_applied)
        # the tendon points' loads through their own (coupled) motion
        d.qfrc_applied[self.dof_adr] += self._moving_torque
        self.joint_qfrc = d.qfrc_applied[self.dof_adr].copy()

    def _before_tissue(self, prescribed) -> None:
        if prescribed is None:
            # positions and velocities of time t (mj_step would integrate before
            # its kinematics could be read back, leaving them one step stale)
            mujoco.mj_step1(self.model, self.data)

    def _advance_bones(self, force_b, moment_b, prescribed) -> None:
        self.apply_tissue_forces(force_b, moment_b)  # step 3
        if prescribed is None:  # step 4: forces, constraint and Euler integration
            self.data.qfrc_applied[self.dof_adr] += self.last_external_torques
            mujoco.mj_step2(self.model, self.data)
        else:
            self.data.qpos[self.qpos_adr], self.data.qvel[self.dof_adr] = prescribed
            self.data.time = self.time + self.dt
            self._place_root(self.time + self.dt)
            mujoco.mj_forward(self.model, self.data)

    def _after_step(self) -> None:
        # MuJoCo resets an unstable state and only warns (as dm_control's
        # check_invalid_state does, turn that into the typed error)
        bad = int(self._warnings[mujoco.mjtWarning.mjWARN_BADQACC])
        if bad > self._bad_qacc or not math.isfinite(self.data.qpos[self.qpos_adr].sum()):
            from .elastic import DivergenceError
            said = f" ({_MUJOCO_SAID.pop()})" if _MUJOCO_SAID else ""
            _MUJOCO_SAID.clear()
            raise DivergenceError(
                "non-finite", self.steps, self.time,
                f"MuJoCo found a non-finite or huge acceleration of the joints "
                f"({', '.join(self.joint_names)}) and reset their state{said}",
                hint="The tissue's reaction on the bones is explicit (first-order splitting): "
                     "reduce dt, or make the tissue softer or the bones heavier")


#: MuJoCo's last unstable-state warning, kept for the typed error's message
_MUJOCO_SAID: list[str] = []


def _on_mujoco_warning(message: str) -> None:
    """MuJoCo's warnings: the unstable-state one becomes part of our typed
    error (see :meth:`HybridSimulator.step`); others go to stderr, never stdout."""
    if "QACC" in message:
        _MUJOCO_SAID[:] = [message.strip()]
    else:
        log.warning("MuJoCo: %s", message.strip())


def _route_mujoco_warnings() -> None:
    """Install :func:`_on_mujoco_warning` unless the user has a handler of their own."""
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_on_mujoco_warning)
