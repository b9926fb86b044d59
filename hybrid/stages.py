"""The coupled step's parts, each a stage in one list (the template is
:meth:`hybrid.simulation.SimulatorBase.advance_tissue`).

A step moves the riding vertices with their bones, advances the elastic
layer in ``substeps`` substeps, and sums what the tissue does to each bone.
Around the integrator's substep every stage has four hooks, called in the
list's order (the order the loads are summed in, so the sums are the same
to the bit whatever stages a scene has):

``begin(step)``       once, before the substeps: place what moves with a bone
``before(step, s)``   before substep ``s``: set the control's inputs
``after(step, s)``    after it: add the substep's loads on the bones
``end(step, fm)``     once, after them: its share of each body's resultant
                      ``fm (nbody, 6)`` (force, moment about the world origin)

The stages, in their order (``stages_of`` builds a simulator's list):

* :class:`FibreForce` (the ``hill`` muscle model): the fibre force at the
  substep's start on the path, its stiff parts implicit at the substep's
  end, its load on the riding vertices;
* :class:`RidingVertices` (always): the riding vertices' targets and the
  cells' reaction on them, the projected constraints' share;
* :class:`Pins` (pinned muscle ends): the anchors' targets and reactions;
* :class:`Tendons` (tendons): their loads on their bones' points;
* :class:`Wrapping` (the condyle cylinder): placed on its bone, its reaction;
* :class:`BoneContact` (the fat kept off the bones): the bones placed where
  the substep ends, the contact's reaction on them.

:class:`Step` carries one step's shared values (the points on the bodies,
their loads, the substep length).
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class Step:
    """One step's values that the stages share."""

    poses: tuple           # (rot, origin, omega, vel) the riding vertices move with
    x: np.ndarray          # (npoint, 3) the points on bodies: riding vertices, pins, tendons
    xv: np.ndarray         # their velocities
    load: np.ndarray       # (npoint, 3) the loads on them, summed over the substeps
    h: float               # the substep, s
    nkin: int              # riding vertices: the first nkin points


class Stage:
    """A part of the step; every hook does nothing unless the stage says."""

    def begin(self, step: Step) -> None:
        pass

    def before(self, step: Step, s: int) -> None:
        pass

    def after(self, step: Step, s: int) -> None:
        pass

    def end(self, step: Step, fm: np.ndarray) -> None:
        pass


class FibreForce(Stage):
    """The Hill-type fibre force (:meth:`hybrid.muscles.MuscleSet.fibre_forces`)."""

    def __init__(self, sim):
        self.sim = sim

    def begin(self, step):
        self.tendon = step.x[self.sim._tendon_at], step.xv[self.sim._tendon_at]
        # where the root moves, the paths' rates are measured in its frame
        _, origin, omega, vel = step.poses
        self.root = None if self.sim.root is None else (origin[0], omega[0], vel[0])

    def before(self, step, s):
        sim = self.sim
        tp, tv = self.tendon
        frame = None
        if self.root is not None:
            origin, omega, vel = self.root
            frame = (origin + (s * step.h) * vel, omega, vel)
        # at the substep's start (activation: the step's, advanced once per
        # step as it is recorded); its stiff parts implicit at the substep's
        # end, before the volume projection
        sim.control.vert_force = sim.sm.muscles.fibre_forces(sim.state, sim.time,
                                                             (tp + (s * step.h) * tv, tv), frame)
        sim.control.after_step = sim._fibre_implicit

    def after(self, step, s):
        sim = self.sim  # the integrators leave the kinematic vertices' out
        kin = sim.sm.cell.kin_vert
        if sim._kernels is not None:  # the same sums, in one call
            sim._kernels.add_rows(step.load, sim.control.vert_force, sim._fibre_extra, kin)
        else:
            step.load[:step.nkin] += sim.control.vert_force[kin] + sim._fibre_extra[kin]


class RidingVertices(Stage):
    """The vertices riding on the bones: their targets over each substep, the
    cells' reaction on them and the projected constraints' share of it."""

    def __init__(self, sim):
        self.sim = sim

    def begin(self, step):
        self.constraint = np.zeros((step.nkin, 3))

    def before(self, step, s):
        sim, n = self.sim, step.nkin
        ctrl, p, v = sim.control, step.x[:n], step.xv[:n]
        ctrl.kin_pos[:] = p + ((s + 1) * step.h) * v
        sim._load_pos[:] = sim.state.vert_pos
        ctrl.kin_vel[:] = v

    def after(self, step, s):
        st = self.sim.state
        step.load[:step.nkin] += st.kin_force
        if st.constraint_force is not None:
            self.constraint += st.constraint_force

    def end(self, step, fm):
        sim = self.sim
        sim._constraint_load = self.constraint / sim.substeps


class Pins(Stage):
    """Muscle ends pinned to their bones (:mod:`hybrid.muscles.pins`)."""

    def __init__(self, sim):
        self.sim = sim
        self.at = sim.sm.points.pins

    def begin(self, step):
        self.sim.control.anchor_vel = step.xv[self.at]

    def before(self, step, s):  # the targets at the substep's start, moving on
        self.sim.control.anchor_target = step.x[self.at] + (s * step.h) * step.xv[self.at]

    def after(self, step, s):
        step.load[self.at] += self.sim.state.anchor_force

    def end(self, step, fm):
        self.sim.last_pin_force = step.load[self.at].copy()
        self.sim.last_pin_point = step.x[self.at]


class Tendons(Stage):
    """The tendons' loads on the points of their bones."""

    def __init__(self, sim):
        self.sim = sim

    def after(self, step, s):
        step.load[self.sim._tendon_at] += self.sim.sm.muscles.last_tendon_loads


class Wrapping(Stage):
    """The condyle wrapping cylinder (:mod:`hybrid.skeleton.wrap`), fixed on its bone."""

    def __init__(self, sim, at):
        self.sim, self.at = sim, at  # at: a hybrid.build.contacts.WrapPlacement
        self.bodies = np.full(len(sim.wrapping.verts), at.body, np.int64)

    def begin(self, step):
        at = self.at
        if at.moves:  # the cylinder moves with its bone
            rot, origin, _, _ = step.poses
            r = rot[at.body]
            self.sim.wrapping.place(origin[at.body] + r @ at.point, r @ at.axis)
        self.reaction = np.zeros((len(self.sim.wrapping.verts), 3))

    def after(self, step, s):
        self.reaction += self.sim.state.contact_force

    def end(self, step, fm):
        sim = self.sim  # the candidates not in contact add zero
        if sim._kernels is not None:  # the same sums without gathering the points
            out = np.zeros_like(fm)
            sim._kernels.body_resultants_rows(self.bodies, sim.state.vert_pos, sim.wrapping.verts,
                                              self.reaction, float(sim.substeps), out)
            fm += out
            return
        fm += sim._resultants(self.bodies, sim.state.vert_pos[sim.wrapping.verts],
                              self.reaction / sim.substeps)


class BoneContact(Stage):
    """The fat kept off the bones (:class:`hybrid.elastic.contact.FieldContact`)."""

    def __init__(self, sim, field_body: np.ndarray):
        self.sim, self.field_body = sim, field_body

    def begin(self, step):
        self.loads = []  # per substep: (body, point, force)

    def before(self, step, s):  # the bones where the substep ends (its projection's pose)
        self.sim.bone_contact.place_ahead(step.poses, self.field_body, (s + 1) * step.h)

    def after(self, step, s):
        bc, sim = self.sim.bone_contact, self.sim
        if len(bc.pair_v):  # the bones' share of their contact
            self.loads.append((self.field_body[bc.pair_f], sim.state.vert_pos[bc.pair_v],
                               bc.reaction * (1.0 / (step.h * step.h * sim.substeps))))

    def end(self, step, fm):
        loads = self.loads
        self.sim._field_load = (None if not loads else loads[0] if len(loads) == 1
                                else tuple(np.concatenate(part) for part in zip(*loads)))
        if self.sim._field_load is not None:
            fm += self.sim._resultants(*self.sim._field_load)


def stages_of(sim) -> list:
    """The stages of ``sim``'s model (:class:`hybrid.build.SceneModel`), in
    their order (module docstring)."""
    sm = sim.sm
    out = [FibreForce(sim)] if sm.muscles.hill is not None else []
    out.append(RidingVertices(sim))
    if sm.pins is not None:
        out.append(Pins(sim))
    if sm.muscles.tendons is not None:
        out.append(Tendons(sim))
    if sm.wrapping is not None:
        out.append(Wrapping(sim, sm.wrap))
    if sm.bone_contact is not None:
        out.append(BoneContact(sim, sm.field_body))
    return out
