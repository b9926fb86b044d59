"""From a scene to its :class:`~hybrid.build.model.SceneModel`, builder by builder."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..elastic import max_frequency
from ..elastic.forces import SlotForces
from ..motion import MotionDrive, RootMotion
from ..scene import Scene
from . import contacts, joints, layer, muscles, points, tissue
from .excitations import active_muscles
from .model import SceneModel

GRAVITY = 9.81  # m/s^2


def assemble(scene: Scene) -> SceneModel:
    """Build the :class:`~hybrid.build.model.SceneModel` of ``scene`` (the
    package docstring lists the steps). ValueError, naming the scene and
    the setting, for a scene its anatomy cannot give, and (``[simulation]
    check_dt``) for a time step its integrator cannot hold."""
    src, tm = tissue.tissues(scene)
    moving = scene.moving_joints()
    cells, chosen = tissue.select_cells(tm, scene)
    excitations, active = active_muscles(scene, tm.table, chosen)
    k, rho, kvol, info = tissue.materials(tm, scene, cells, chosen, active)

    # which vertices ride on which bone
    vert_bone = tm.vert_bone
    if scene.anatomy.fat_inner == "bone" and scene.anatomy.fat:
        vert_bone = tissue.fat_on_bones(tm, vert_bone)
    for name, _ in moving:
        vert_bone = tissue.release_near_joint(tm, vert_bone, src.joint_landmark(name)[2],
                                              scene.anatomy.joint_release)
    pin_faces, vert_bone = muscles.pin_faces(tm, scene, chosen, vert_bone)
    tm_ride = dataclasses.replace(tm, vert_bone=vert_bone)
    down = np.asarray(scene.body.gravity_direction, float)
    gravity = GRAVITY * down / np.linalg.norm(down) if scene.body.gravity else np.zeros(3)
    cm, vert_index, cell_index = tm_ride.to_cell_model(k, rho, gravity, cells, kvol)

    # bodies and the soft tissue's share of the segment masses
    skeleton = src.skeleton(tm, cm.vert_rest, cm.free_vert, cm.vert_mass, moving, scene.body)
    body_defs, body_of_bone = skeleton.body_defs, skeleton.body_of_bone
    info.update(skeleton.info)
    bone_names = [b.name for b in tm.table.bones]
    body_names = [d.name for d in body_defs]
    body_origin = np.array([d.origin for d in body_defs], float)
    bidx = {n: i for i, n in enumerate(body_names)}
    vert_body = np.array([bidx[body_of_bone[bone_names[v]]] if v >= 0 else -1
                          for v in vert_bone[vert_index]], np.int64)
    vert_local = np.where(vert_body[:, None] >= 0,
                          cm.vert_rest - body_origin[np.maximum(vert_body, 0)], 0.0)
    # the body whose rigid motion each vertex's damping is relative to: its own
    # for riding vertices, its segment's for free ones
    vert_frame_body = np.where(vert_body >= 0, vert_body,
                               np.array([bidx[n] for n in skeleton.frame_body], np.int64))
    motion = scene.recorded_motion()
    drives = ({name: MotionDrive(motion.time, q) for name, q in scene.motion_angles().items()}
              if motion is not None else None)
    hinges = joints.hinges(body_defs, dict(moving), drives)
    root = (RootMotion(motion, src.root_coordinates, src.root_offset[motion.convention],
                       body_origin[0]) if scene.moves_root() else None)

    # muscles
    pins = muscles.pins(pin_faces, tm, cm, vert_index, cell_index, chosen, body_of_bone, bidx,
                        body_origin)
    motion_names, motions = joints.coupled_motions(tm.table, body_defs, hinges, body_of_bone,
                                                   bidx)
    muscle_set, f_max = muscles.muscle_set(
        scene, tm, cm, cell_index, chosen, active, excitations, vert_body, hinges,
        joints.muscle_bodies(tm.table, chosen, body_of_bone, bidx), vert_frame_body,
        motion_names, motions, body_of_bone, bidx)
    if f_max is not None:
        info["max_isometric_force_n"] = f_max
    cell_kind = np.array([tm.table.tissues[i].kind for i in tm.cell_tissue[cell_index]])

    # contacts and the elastic layer's step
    sim, mat = scene.simulation, scene.materials
    h = sim.dt / sim.substeps
    skin = contacts.tissue_contact(cm, cell_kind, mat, h, sim.backend)
    bone, field_body = contacts.bone_contact(
        cm, cell_kind, mat, h, sim.backend,
        lambda: contacts.obstacles(body_defs, body_names, tm.bone_meshes, mat,
                                   scene.joint_or_main(mat.contact_capsule_joint)), body_origin)
    swept = [c for c in (skin, bone) if c is not None]
    volume = layer.volume_constraint(cm, cell_kind, mat, sim.backend, swept or None)
    cap, stiff = layer.contact_cap(cm, sim)
    wrapping, wrap = contacts.wrap_cylinder(cm, body_defs, body_names, body_origin, hinges,
                                            scene.body, scene.joint_or_main(scene.body.wrap_joint),
                                            cap, sim.backend, root is not None)
    integrator = layer.integrator(cm, scene, pins, volume, wrapping, stiff)

    vert_joint = points.joint_vertices(vert_body, hinges)
    fat_slots = np.flatnonzero((cell_kind[cm.slot_cell] == "fat")
                               & vert_joint.any(axis=0)[cm.slot_vert])
    info.update(ncell=cm.ncell, nvert=cm.nvert, nkin=cm.nkin,
                elastic_mass_kg=float(cm.vert_mass[cm.free_vert].sum()),
                hinge_inertia_kgm2=hinges[0].inertia_axis, distal_mass_kg=hinges[0].mass,
                joints={j.name: {"inertia_kgm2": j.inertia_axis, "distal_mass_kg": j.mass}
                        for j in hinges},
                max_frequency_rad_s=max_frequency(cm, cm.nvert < 20000,
                                                   None if pins is None else pins.anchors),
                active_muscles=list(active))
    sm = SceneModel(
        scene=scene, tissue=tm_ride, cell=cm, vert_index=vert_index, cell_index=cell_index,
        body_names=body_names, body_defs=body_defs, body_origin=body_origin,
        vert_body=vert_body, vert_local=vert_local, vert_frame_body=vert_frame_body,
        hinges=hinges, muscles=muscle_set, pins=pins, cell_kind=cell_kind,
        points=points.body_points(cm, vert_body, vert_local, pins, muscle_set.tendons, motions,
                                  body_origin, integrator.backend),
        vert_joint=vert_joint, tissue_contact=skin, bone_contact=bone, field_body=field_body,
        wrapping=wrapping, wrap=wrap, integrator=integrator,
        fat_slot_forces=SlotForces(cm, fat_slots, integrator.backend), info=info, root=root)
    if sim.check_dt:
        layer.check_time_step(sm)
    return sm
