"""From a scene to everything both simulators share (the static side).

:func:`assemble` builds, from a :class:`hybrid.scene.Scene`: the tissue model
(phantom or synthetic), the elastic cell model with only the components the
scene asks for (no fat cells in a scene without fat), stiffness and masses
(see :mod:`hybrid.scene` for the presets), the skeleton's bodies with the soft
tissue's mass taken off the bones, which vertices ride on which body, the
hinge, and the muscles. Nothing here steps time.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .anatomy import BuildSettings, TissueModel, source
from .anatomy import tissue as T
from .elastic import CellModel, max_frequency
from .muscles import Activation, Contraction, Excitations, MuscleSet
from .muscles.fibres import HillParameters
from .muscles.hill import ActivationDynamics
from .scene import Scene
from .skeleton import combine

SPECIFIC_TENSION = 61e4  # Pa (61 N/cm^2, Arnold 2010): F0 = PCSA x this where no F0 is tabulated
GRAVITY = 9.81  # m/s^2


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


@dataclasses.dataclass(frozen=True, eq=False)
class Hinge:
    """One moving hinge of a scene. World frame at the reference pose (q = 0).

    Attributes:
        name: the joint's name. body: index of the body it moves (its child);
            parent: of that body's parent.
        point: ``(3,)`` a point on the axis, m. axis: ``(3,)`` unit axis.
        range_rad: ``(2,)`` limits. damping: N m s/rad.
        initial: rad, the angle at t = 0 (the drive's, when driven).
        drive: the prescribed angle (:class:`KinematicDrive`), or None (dynamic).
        torque: ``((t s, N m), ...)`` an external torque's points (empty: none).
        distal: ``(nbody,)`` bool, bodies the hinge moves (its body and below).
        opensim: the OpenSim coordinate's name (exports).
        mass: kg, com: ``(3,)`` m, inertia_axis: kg m^2 about the axis — of
            the distal bodies together, at the reference pose.
    """

    name: str
    body: int
    parent: int
    point: np.ndarray
    axis: np.ndarray
    range_rad: np.ndarray
    damping: float
    initial: float
    drive: KinematicDrive | None
    torque: tuple
    distal: np.ndarray
    opensim: str
    mass: float
    com: np.ndarray
    inertia_axis: float


@dataclasses.dataclass(eq=False)
class SceneModel:
    """Static description of a scene, shared by the coupled and the pure solver.

    Attributes:
        scene: the scene settings.
        tissue: the tissue model it was built from.
        cell: the elastic layer's model.
        vert_index / cell_index: ``(nvert,)`` / ``(ncell,)`` tissue-model index of
            each cell-model vertex / cell.
        body_names: ``(nbody,)`` bodies in MJCF order (parents first).
        body_defs: the skeleton (see :mod:`hybrid.skeleton.mjcf`).
        body_origin: ``(nbody, 3)`` body frame origins at the reference pose, m.
        vert_body: ``(nvert,)`` body index of each riding (kinematic) vertex, -1 free.
        vert_local: ``(nvert, 3)`` riding vertices in their body's frame, m.
        vert_frame_body: ``(nvert,)`` the body whose rigid motion a vertex's
            tissue damping is relative to (riding: its body; free: its
            segment's, thigh / shank / foot by height).
        hinges: the moving joints, parents first (``hinge``: the first, the
            one that single-joint reports and a simulator's ``angle`` mean).
        muscles: the muscles (may be empty).
        pins: pinned muscle ends (:mod:`hybrid.muscles.pins`) or None.
        cell_kind: ``(ncell,)`` "muscle" or "fat".
        info: build figures for the record (moduli, masses, step limits).
    """

    scene: Scene
    tissue: TissueModel
    cell: CellModel
    vert_index: np.ndarray
    cell_index: np.ndarray
    body_names: list
    body_defs: list
    body_origin: np.ndarray
    vert_body: np.ndarray
    vert_local: np.ndarray
    vert_frame_body: np.ndarray
    hinges: list
    muscles: MuscleSet
    pins: object
    cell_kind: np.ndarray
    info: dict

    @property
    def hinge(self) -> Hinge:
        """The scene's first moving joint."""
        return self.hinges[0]

    @property
    def joint_names(self) -> list:
        return [h.name for h in self.hinges]


def _tissues(scene: Scene):
    """``(anatomy source, tissue model)`` of a scene (:mod:`hybrid.anatomy.sources`)."""
    a = scene.anatomy
    src = source(a.source)
    settings = BuildSettings(slice_step=a.slice_step, fat_rays=a.fat_rays,
                             merge_distance=a.merge_distance)
    return src, src.tissues(settings)


def _choose(selection, every_word: str, every: list, scene: Scene, what: str) -> list:
    """A muscle selection: ``every_word`` (all of ``every``), "none", or names."""
    if selection == every_word:
        return list(every)
    if selection == "none":
        return []
    unknown = [m for m in selection if m not in every]
    if unknown:
        raise ValueError(f"scene {scene.name!r}: {what} {unknown}; the choice is "
                         f"{', '.join(every) or 'none'}")
    return list(selection)


def _select_cells(tm: TissueModel, scene: Scene) -> np.ndarray:
    a = scene.anatomy
    chosen = _choose(a.muscles, "all", [m.name for m in tm.table.muscles], scene,
                     "[anatomy] muscles: unknown muscle(s)")
    cells = [tm.tissue_cells(m) for m in chosen]
    if a.fat:
        if tm.table.fat is None:
            raise ValueError(f"scene {scene.name!r}: [anatomy] fat = true, but the anatomy has "
                             f"no fat; set fat = false")
        cells.append(tm.kind_cells("fat"))
    if not cells:
        raise ValueError(f"scene {scene.name!r}: [anatomy] muscles and fat select neither "
                         f"muscles nor fat: nothing to simulate")
    return np.sort(np.concatenate(cells)), chosen


def _cell_heights(tm: TissueModel, cells) -> np.ndarray:
    h = np.empty(len(cells))
    for i, c in enumerate(cells):
        v = tm.vert_pos[tm.cell_verts[c]]
        n = len(v) // 2
        h[i] = np.linalg.norm(v[n:].mean(0) - v[:n].mean(0))
    return h


def _materials(tm, scene, cells, chosen, active):
    """Per-cell stiffness (N/m) and density (kg/m^3) or node mass; info for the record."""
    mat = scene.materials
    kinds = np.array([tm.table.tissues[i].kind for i in tm.cell_tissue[cells]])
    names = np.array([tm.table.tissues[i].name for i in tm.cell_tissue[cells]])
    n = np.array([len(tm.cell_verts[c]) for c in cells])
    vol = tm.cell_volumes()[cells]
    info = {}
    if mat.preset == "paper":
        k = np.where(kinds == "fat", mat.paper_fat_k, mat.paper_muscle_k)
        mass = mat.paper_node_mass * n
        return k, mass / vol, np.zeros(len(cells)), info
    h = _cell_heights(tm, cells)
    is_active = np.isin(names, active)
    e_active = mat.active_modulus_pa
    if mat.muscle_model == "hill":  # the fibre force is not in the cells
        e_active = mat.passive_modulus_pa
    elif e_active == "calibrate" and len(active):
        f = scene.activation.floor
        total_f, total_a = 0.0, 0.0
        for m in active:
            sel = names == m
            area = vol[sel].sum() / h[sel].sum()  # mean cross-section, m^2
            total_a += area
            t = tm.table.get(m)  # eq. (4) is calibrated on PCSA x specific tension
            total_f += SPECIFIC_TENSION * (t.pcsa if t.pcsa else area)
        e_active = total_f / (total_a * (1.0 - f)) if f < 1 else mat.passive_modulus_pa
        info["max_isometric_force_n"] = total_f
    elif e_active == "calibrate":
        e_active = mat.passive_modulus_pa
    info["active_modulus_pa"] = float(e_active)
    modulus = np.where(kinds == "fat", mat.fat_modulus_pa,
                       np.where(is_active, e_active, mat.passive_modulus_pa))
    # a prism's end face holds n/2 vertices: k = 2 E A / ((n/2) h) with A = V / h
    k = 4.0 * modulus * vol / (n * h**2)
    rho = np.where(kinds == "fat", mat.fat_density, mat.muscle_density)
    ratio = np.where(kinds == "muscle", mat.muscle_volume_ratio, mat.fat_volume_ratio)
    kvol = np.where(ratio > 0, ratio * k / _grad_norm2(tm, cells), 0.0)
    return k, rho, kvol, info


def hill_parameters(tm: TissueModel, chosen, active, cm, cell_index, rest_length):
    """:class:`~hybrid.muscles.fibres.HillParameters` of the scene's muscles: the
    active ones get F0 (the table's, else its PCSA, else its mean cross-section,
    times :data:`SPECIFIC_TENSION`), the optimal fibre length (the table's,
    else the belly's rest length) and the normalised length at rest (the
    table's, else 1); the passive ones none (F0 = 0)."""
    n = len(chosen)
    f0, l_opt = np.zeros(n), np.array(rest_length, float)
    norm_rest = np.ones(n)
    cells = np.arange(cm.ncell)
    for i, name in enumerate(chosen):
        if name not in active:
            continue
        t = tm.table.get(name)
        mine = cells[cell_muscle_of(cm, tm, cell_index, name)]
        area = cm.cell_volume[mine].sum() / max(rest_length[i], 1e-9)
        f0[i] = t.max_isometric_force or SPECIFIC_TENSION * (t.pcsa or area)
        if t.optimal_fibre_length:
            l_opt[i] = t.optimal_fibre_length
        if t.rest_fibre_length_norm:
            norm_rest[i] = t.rest_fibre_length_norm
    return HillParameters(f0=f0, l_opt=l_opt, l_rest=np.array(rest_length, float),
                          norm_rest=norm_rest)


def cell_muscle_of(cm, tm, cell_index, name) -> np.ndarray:
    """``(ncell,)`` bool: cells of muscle ``name``."""
    ti = [t.name for t in tm.table.tissues].index(name)
    return tm.cell_tissue[cell_index] == ti


def _grad_norm2(tm: TissueModel, cells) -> np.ndarray:
    """``(len(cells),)`` ``sum_i |dV/dx_i|^2`` of each cell at rest, m^4."""
    from .elastic.geometry import local_boundary_triangles
    out = np.empty(len(cells))
    for i, c in enumerate(cells):  # build time only
        p = tm.vert_pos[tm.cell_verts[c]]
        tri = local_boundary_triangles(len(p))
        a, b, cc = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
        g = np.zeros_like(p)
        np.add.at(g, tri[:, 0], np.cross(b, cc))
        np.add.at(g, tri[:, 1], np.cross(cc, a))
        np.add.at(g, tri[:, 2], np.cross(a, b))
        out[i] = float((g / 6.0) ** 2 @ np.ones(3) @ np.ones(len(p)))
    return out


def _fat_on_bones(tm: TissueModel, vert_bone: np.ndarray) -> np.ndarray:
    """Every inner (non-skin) fat vertex rides on the nearest bone of its slice."""
    out = vert_bone.copy()
    fat_verts = np.unique(np.concatenate([tm.cell_verts[c] for c in tm.kind_cells("fat")]))
    inner = fat_verts[(tm.vert_class[fat_verts] & T.SKIN) == 0]
    bones = [b.name for b in tm.table.bones]
    for v in inner[out[inner] < 0]:  # build time only
        s = int(np.argmin(np.abs(tm.slice_z - tm.vert_pos[v, 2])))
        best, dist = -1, np.inf
        for bi, b in enumerate(bones):
            poly = tm.slice_polygons[s].get(b)
            if poly is not None:
                d = np.linalg.norm(poly.mean(0) - tm.vert_pos[v, :2])
                if d < dist:
                    best, dist = bi, d
        out[v] = best
    return out


def _release_near_joint(tm: TissueModel, vert_bone: np.ndarray, z_joint: float,
                        band: float) -> np.ndarray:
    """Vertices shared with a bone within ``band`` (m) of the hinge's level stop
    riding on it (muscle origins and insertions keep riding).

    A cell that crosses the joint line with vertices tied to the bones on both
    sides would brace the joint like a splint: the paper's own artifact
    ("inner fat and some muscle points are tied rigidly to bone", the skin
    sinking behind the knee). Releasing them lets the tissue over the joint
    slide and fold.
    """
    out = vert_bone.copy()
    near = np.abs(tm.vert_pos[:, 2] - z_joint) < band
    keep = (tm.vert_class & T.MUSCLE_END) > 0
    out[near & ~keep] = -1
    return out


def _muscle_of(table, chosen, scene: Scene, where: str):
    """A function: a label (our name, OpenSim's, or ``/forceset/NAME/excitation``
    or ``.../activation``) -> the scene's muscle, or a clear error."""
    by_name = {t.name: t.name for t in table.muscles}
    by_name.update({t.opensim: t.name for t in table.muscles if t.opensim})

    def muscle(label: str) -> str:
        key = label
        parts = label.strip("/").split("/")
        if len(parts) == 3 and parts[0] == "forceset" and parts[2] in ("activation",
                                                                       "excitation"):
            key = parts[1]
        if key not in by_name or by_name[key] not in chosen:
            raise ValueError(f"{where} {label!r} names no muscle of the scene; "
                             f"muscles: {', '.join(chosen)}")
        return by_name[key]
    return muscle


def inline_excitations(table, chosen, scene: Scene) -> Excitations:
    """The scene's ``[excitations]`` curves, by the scene's muscle names."""
    muscle = _muscle_of(table, chosen, scene, f"scene {scene.name!r}: [excitations]")
    curves = {}
    for label, curve in scene.excitations:
        name = muscle(label)
        if name in curves:
            raise ValueError(f"scene {scene.name!r}: [excitations] names {name!r} twice")
        curves[name] = curve
    return Excitations.from_curves(curves, f"scene {scene.name!r}: [excitations]")


def load_excitations(path, table, chosen, scene: Scene) -> Excitations:
    """Per-muscle excitation curves from a ``.sto``/``.mot``/``.csv`` file.

    A column names a muscle by its name in the tissue table or its OpenSim
    name (``bflh_r``), optionally as OpenSim's state label
    ``/forceset/NAME/activation`` or ``/forceset/NAME/excitation``; every
    column must name one of the scene's muscles, each muscle at most once.
    The muscles named become the active ones. Columns that are all
    ``.../activation`` labels are activations, which the muscles follow as
    they are (no activation dynamics); a file may not mix the two.
    """
    from .formats.storage import read_table
    where = f"scene {scene.name!r}: [activation] excitations {path}"
    if scene.activation.muscles != "contractile":
        raise ValueError(f"scene {scene.name!r}: give either [activation] muscles or "
                         f"excitations (the file names the active muscles)")
    try:
        time, cols, _ = read_table(path)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None
    muscle = _muscle_of(table, chosen, scene, f"{where}: column")
    names, values = [], []
    for label, v in cols.items():
        name = muscle(label)
        if name in names:
            raise ValueError(f"{where}: muscle {name!r} has two columns")
        names.append(name)
        values.append(v)
    if not names:
        raise ValueError(f"{where}: no muscle columns")
    kinds = {label.strip("/").split("/")[-1] == "activation" for label in cols}
    if len(kinds) > 1:
        raise ValueError(f"{where}: mixes activation and excitation columns; give one kind "
                         f"(activations are followed as they are, excitations through the "
                         f"activation dynamics)")
    return Excitations(time, np.stack(values, axis=1), names, where, activations=kinds.pop())


def assemble(scene: Scene) -> SceneModel:
    """Build the :class:`SceneModel` of a scene (see the module docstring)."""
    src, tm = _tissues(scene)
    joints = scene.moving_joints()
    cells, chosen = _select_cells(tm, scene)
    act = scene.activation
    excitations = None
    if act.excitations or scene.excitations:
        excitations = (load_excitations(act.excitations, tm.table, chosen, scene)
                       if act.excitations else inline_excitations(tm.table, chosen, scene))
        active = excitations.names
    elif act.muscles == "contractile":
        active = [m.name for m in tm.table.muscles if m.contractile and m.name in chosen]
    else:
        active = _choose(act.muscles, "contractile", chosen, scene,
                         "[activation] muscles not in the scene's muscles:")
    k, rho, kvol, info = _materials(tm, scene, cells, chosen, active)
    vert_bone = tm.vert_bone
    if scene.anatomy.fat_inner == "bone" and scene.anatomy.fat:
        vert_bone = _fat_on_bones(tm, vert_bone)
    for name, _ in joints:
        vert_bone = _release_near_joint(tm, vert_bone, src.joint_landmark(name)[2],
                                        scene.anatomy.joint_release)
    pin_faces = []  # (muscle name, tissue-model face vertex ids, bone name, end)
    ends = scene.anatomy.muscle_ends
    if ends == "auto":
        ends = "rigid" if scene.materials.muscle_model == "hill" else "pin"
    if scene.materials.muscle_model != "hill":
        free = [n for n in chosen if None in (tm.table.get(n).origin, tm.table.get(n).insertion)]
        if free:
            raise ValueError(f"scene {scene.name!r}: muscle {free[0]!r} ends free, on its "
                             f"tendon, which the paper's muscle model does not carry; use "
                             f"[materials] muscle_model = 'hill', or leave the muscle out")
    if ends == "pin":
        for name in chosen:
            t = tm.table.get(name)
            mc = tm.tissue_cells(name)
            lo, hi = tm.cell_verts[mc[0]], tm.cell_verts[mc[-1]]
            for face, bone, end in ((lo[:len(lo) // 2], t.insertion, 1),
                                    (hi[len(hi) // 2:], t.origin, 0)):
                pin_faces.append((name, face, bone, end))
                vert_bone = vert_bone.copy()
                vert_bone[face] = -1
    tm_ride = dataclasses.replace(tm, vert_bone=vert_bone)
    down = np.asarray(scene.body.gravity_direction, float)
    gravity = GRAVITY * down / np.linalg.norm(down) if scene.body.gravity else np.zeros(3)
    cm, vert_index, cell_index = tm_ride.to_cell_model(k, rho, gravity, cells, kvol)

    # bodies and the soft tissue's share of the segment masses
    skeleton = src.skeleton(tm, cm.vert_rest, cm.free_vert, cm.vert_mass, joints, scene.body)
    body_defs, body_of_bone, frame_body_name = (skeleton.body_defs, skeleton.body_of_bone,
                                                skeleton.frame_body)
    info.update(skeleton.info)
    bone_names = [b.name for b in tm.table.bones]
    body_names = [d.name for d in body_defs]
    body_origin = np.array([d.origin for d in body_defs], float)
    bidx = {n: i for i, n in enumerate(body_names)}
    vb_tm = vert_bone[vert_index]
    vert_body = np.array([bidx[body_of_bone[bone_names[v]]] if v >= 0 else -1 for v in vb_tm],
                         np.int64)
    vert_local = np.where(vert_body[:, None] >= 0,
                          cm.vert_rest - body_origin[np.maximum(vert_body, 0)], 0.0)
    # the body whose rigid motion each vertex's damping is relative to: its own
    # for riding vertices, its segment's for free ones
    vert_frame_body = np.where(vert_body >= 0, vert_body,
                               np.array([bidx[n] for n in frame_body_name], np.int64))

    hinges = _hinges(body_defs, dict(joints))
    # pins: tissue-model ids -> cell-model ids
    pins = None
    if pin_faces:
        from .muscles.pins import Pins
        inv = np.full(tm.nvert, -1, np.int64)
        inv[vert_index] = np.arange(len(vert_index))
        faces = [inv[f] for _, f, _, _ in pin_faces]
        pbody = np.array([bidx[body_of_bone[b]] for _, _, b, _ in pin_faces], np.int64)
        centre = np.array([cm.vert_rest[f].mean(axis=0) for f in faces])
        # k_pin = n k / 2 with k the end cell's: per vertex, half the cell's stiffness
        kpin = []
        for (name, _, _, _), f in zip(pin_faces, faces):
            own = np.flatnonzero(np.isin(cm.slot_vert, f)
                                 & (cell_muscle_of(cm, tm, cell_index, name)[cm.slot_cell]))
            kpin.append(0.5 * len(f) * cm.slot_k[own].max())
        pins = Pins(faces, pbody, centre - body_origin[pbody], np.array(kpin),
                    np.array([chosen.index(n) for n, _, _, _ in pin_faces]), cm.nvert,
                    end=np.array([e for _, _, _, e in pin_faces]))

    # muscles
    cell_tissue_names = [tm.table.tissues[i].name for i in tm.cell_tissue[cell_index]]
    cell_muscle = np.array([chosen.index(n) if n in chosen else -1 for n in cell_tissue_names],
                           np.int64)
    schedule = Activation(act.start, act.ramp, act.hold, act.release)
    hill = None
    if scene.materials.muscle_model == "hill":
        from .muscles.fibres import FibrePaths
        rest = FibrePaths(cm, cell_muscle, len(chosen)).lengths(cm.vert_rest)
        hill = hill_parameters(tm, chosen, active, cm, cell_index, rest)
        if excitations is None and len(active):  # the schedule is every active muscle's
            times, level = schedule.points()
            excitations = Excitations(times, np.tile(level[:, None], (1, len(active))),
                                      list(active), f"scene {scene.name!r}: [activation]")
        info["max_isometric_force_n"] = float(hill.f0.sum())
    motion_names, motions = _coupled_motions(tm.table, body_defs, hinges, body_of_bone, bidx)
    tendons = [(i, [(bidx[body_of_bone[p[0]]], *p[1:-1],
                     motion_names.index(p[-1]) if p[-1] is not None else -1) for p in path], end)
               for i, n in enumerate(chosen)
               for path, end in ((tm.table.get(n).tendon, "insertion"),
                                 (tm.table.get(n).origin_tendon, "origin"))
               if path and scene.materials.muscle_model == "hill"]  # the paper's have none
    muscles = MuscleSet(cm, chosen, cell_muscle, tm.cell_axis[cell_index], active, vert_body,
                        hinges, _muscle_bodies(tm.table, chosen, body_of_bone, bidx), schedule,
                        Contraction(act.c, act.period, act.floor), excitations,
                        ActivationDynamics(act.tau_act, act.tau_deact), hill,
                        scene.simulation.backend, tendons, vert_frame_body, motions)
    kinds = np.array([tm.table.tissues[i].kind for i in tm.cell_tissue[cell_index]])
    info.update(ncell=cm.ncell, nvert=cm.nvert, nkin=cm.nkin,
                elastic_mass_kg=float(cm.vert_mass[cm.free_vert].sum()),
                hinge_inertia_kgm2=hinges[0].inertia_axis, distal_mass_kg=hinges[0].mass,
                joints={h.name: {"inertia_kgm2": h.inertia_axis, "distal_mass_kg": h.mass}
                        for h in hinges},
                max_frequency_rad_s=max_frequency(cm, cm.nvert < 20000,
                                                   None if pins is None else pins.anchors),
                active_muscles=list(active))
    return SceneModel(scene=scene, tissue=tm_ride, cell=cm, vert_index=vert_index,
                      cell_index=cell_index, body_names=body_names, body_defs=body_defs,
                      body_origin=body_origin, vert_body=vert_body, vert_local=vert_local,
                      vert_frame_body=vert_frame_body,
                      hinges=hinges, muscles=muscles, pins=pins, cell_kind=kinds, info=info)


def _coupled_motions(table, body_defs: list, hinges: list, body_of_bone: dict, bidx: dict):
    """``(names, [(body, joint, angles (rad), affine), ...])``: the table's
    coupled motions for :class:`~hybrid.muscles.motions.MovingPoints`, each
    joint as its index among the moving ``hinges`` (-1: a skeleton joint the
    scene welds). ValueError for a joint the skeleton does not have."""
    joints = {d.joint.name for d in body_defs if d.joint is not None}
    moving = [h.name for h in hinges]
    names, out = [], []
    for name, m in table.coupled_motions.items():
        if m.joint not in joints:
            raise ValueError(f"tissue table: coupled_motions {name}: joint {m.joint!r} is not "
                             f"the skeleton's (joints: {', '.join(sorted(joints))})")
        names.append(name)
        out.append((bidx[body_of_bone[m.bone]], moving.index(m.joint) if m.joint in moving else -1,
                    np.radians(m.angles_deg), np.asarray(m.affine, float)))
    return names, out


def _hinges(body_defs: list, settings: dict) -> list[Hinge]:
    """The moving joints (``settings``: name -> :class:`~hybrid.scene.JointSettings`),
    in the skeleton's order, each with the bodies below it."""
    names = [d.name for d in body_defs]
    out = []
    for i, d in enumerate(body_defs):
        if d.joint is None or d.joint.name not in settings:
            continue
        distal = np.zeros(len(body_defs), bool)
        for k, e in enumerate(body_defs):
            distal[k] = k == i or (e.parent is not None and distal[names.index(e.parent)])
        whole = combine([e.inertia for e, dd in zip(body_defs, distal)
                         if dd and e.inertia is not None])
        j, js = d.joint, settings[d.joint.name]
        axis = np.asarray(j.axis, float) / np.linalg.norm(j.axis)
        point = np.asarray(d.origin, float)
        drive = KinematicDrive(js.drive_deg) if js.drive == "kinematic" else None
        out.append(Hinge(name=j.name, body=i, parent=names.index(d.parent), point=point,
                         axis=axis, range_rad=np.radians(j.range_deg), damping=j.damping,
                         initial=drive.angle(0.0) if drive else float(np.radians(js.initial_deg)),
                         drive=drive, torque=tuple(js.torque), distal=distal,
                         opensim=j.opensim or j.name,
                         mass=whole.mass, com=whole.com,
                         inertia_axis=whole.about_axis(point, axis)))
    return out


def _muscle_bodies(table, chosen, body_of_bone: dict, bidx: dict) -> np.ndarray:
    """``(nmuscle, 2)`` body index of each muscle's origin and insertion bone
    (its tendons' last ones where it has tendons; -1 where the table names none)."""
    out = np.full((len(chosen), 2), -1, np.int64)
    for i, name in enumerate(chosen):
        t = table.get(name)
        for k, bone in enumerate((t.origin_attachment, t.attachment)):
            if bone and body_of_bone.get(bone) in bidx:
                out[i, k] = bidx[body_of_bone[bone]]
    return out


def check_time_step(sm: SceneModel, integrator=None) -> None:
    """Refuse a time step the chosen integrator cannot hold (linear analysis,
    the exact highest mode of the model; for a multirate symplectic step, of
    its soft and its stiff part)."""
    sim = sm.scene.simulation
    if sim.integrator == "implicit":
        return
    damping = sm.scene.materials.damping
    sub_dt = sim.dt / sim.substeps
    parts = getattr(integrator, "frequencies", None)
    if parts is not None:
        w_soft, w_stiff = parts()
        h = sub_dt / integrator.stiff_substeps
        for w, step, what, fix in (
                (w_soft, sub_dt, f"its soft part ({integrator.soft_part.cells.size} cells)",
                 "more substeps"),
                (w_stiff, h, f"its stiff part ({integrator.stiff.sum()} cells, "
                 f"{integrator.stiff_substeps} stiff substeps)", "more stiff_substeps")):
            if w * step >= 2.0:
                raise ValueError(
                    f"scene {sm.scene.name!r}: dt = {sim.dt:g} s is past what the multirate "
                    f"symplectic step holds for {what}: highest mode {w:.0f} rad/s, stable step "
                    f"{2.0 / w:.3g} s, step taken {step:.3g} s. Use {fix}, or the implicit "
                    f"integrator")
        return
    w = sm.info["max_frequency_rad_s"]
    if w == 0:
        return
    limit = 2.0 / w if sim.integrator == "symplectic" else damping / w**2
    if sub_dt > limit:
        why = (f"its stable step is {limit:.3g} s" if limit > 0 else
               "forward Euler is unstable at every step without damping")
        raise ValueError(
            f"scene {sm.scene.name!r}: dt = {sim.dt:g} s in {sim.substeps} substep(s) is past "
            f"what the {sim.integrator} integrator can hold for this model (highest elastic mode "
            f"{w:.0f} rad/s; {why}). Use integrator = 'implicit' or 'symplectic' with dt <= "
            f"{2.0 / w:.3g} s, more substeps, or stiff_substeps (multirate)")
