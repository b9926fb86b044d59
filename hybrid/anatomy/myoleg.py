"""MyoLeg (``myo-sim``) as a source of anatomy: its right leg's bones and
muscle paths at the standing pose, in the phantom's frame, and the bones
sliced into label images the way the phantom is.

MyoLeg is MyoSuite's MuJoCo conversion of Rajagopal et al. 2016 (myo-sim,
Apache-2.0; REFERENCE_DATA.md). Its frame is z up with the right leg on -x
and the toes towards -y; the phantom's (:mod:`hybrid.anatomy.phantom`) is z
up, x lateral, y anterior, the knee at ``LANDMARKS["knee"]``. :func:`to_phantom`
turns one into the other: a half turn about z (x and y change sign; a proper
rotation, so meshes keep their orientation) and the shift that puts
MyoLeg's knee (the ``tibia_r`` body's origin, where its knee coordinate
turns) on the phantom's.

From it the default anatomy is generated (:func:`make_myoleg_phantom`,
shipped as ``hybrid/data/myoleg_labels.h5`` / ``myoleg_tissues.json``): the
bones (:func:`bone_meshes`, :func:`slice_bones`), each muscle's belly
painted round its path (:func:`muscle_paths`, as MuJoCo wraps it) and sized
to its architecture (:func:`volume_targets`, :func:`hill_architecture`),
its tendons MyoLeg's path past the belly (:func:`tendon_paths`,
:data:`BELLIES`), the fat and the skin; the skeleton takes its joint
centres and axes (:data:`LANDMARKS`, :data:`AXES`). ``myo-sim`` is the
``myoleg`` extra (the test extra installs it); only generating the files
and the moment-arm report need it, not running on them.
"""

from __future__ import annotations

import numpy as np

#: the phantom's bones and the MyoLeg geoms they are made of (its right leg)
BONE_GEOMS = {"hip_bone": ("pelvis_r",), "femur": ("femur_r",), "patella": ("patella_r",),
              "tibia": ("tibia_r",), "fibula": ("fibula_r",),
              "foot": ("talus_r", "foot_r", "bofoot_r")}
#: the phantom's muscles made of several MyoLeg muscles (Rajagopal splits them);
#: the others are one each, the tissue table's ``opensim`` names
#: (:data:`hybrid.anatomy.phantom.OPENSIM_NAMES`); the pectineus is not in MyoLeg
SPLIT_MUSCLES = {"adductor_magnus": ("addmagDist_r", "addmagIsch_r", "addmagMid_r",
                                     "addmagProx_r"),
                 "gluteus_maximus": ("glmax1_r", "glmax2_r", "glmax3_r"),
                 "gluteus_medius": ("glmed1_r", "glmed2_r", "glmed3_r"),
                 "gluteus_minimus": ("glmin1_r", "glmin2_r", "glmin3_r"),
                 "iliopsoas": ("iliacus_r", "psoas_r"),
                 "pectineus": ()}
#: the specific tension MyoLeg's bellies are sized by, Pa: 60 N/cm^2, Rajagopal
#: 2016's (REFERENCE_DATA.md); a muscle's volume target is F0 L_opt / this. (The
#: force a muscle without a tabulated F0 gets is another constant, PCSA times
#: :data:`hybrid.build.SPECIFIC_TENSION`, Arnold 2010's 61 N/cm^2.)
SIZING_SPECIFIC_TENSION = 6e5
#: MyoLeg's body whose origin is its knee, and its knee coordinate
KNEE_BODY, KNEE_JOINT = "tibia_r", "knee_angle_r"
#: the half turn about z from MyoLeg's frame to the phantom's
ROTATION = np.diag([-1.0, -1.0, 1.0])


def myoleg_model():
    """``(MjModel, MjData)`` of myo-sim's MyoLeg, or a clear error."""
    try:
        import myo_sim
    except ImportError:
        raise ValueError("MyoLeg needs myo-sim: pip install myo-sim "
                         "(the 'myoleg' extra)") from None
    import logging
    import warnings

    def quiet(record):  # myo-sim's own compile warns about a spec prefix (also via MuJoCo)
        return "empty prefix" not in record.getMessage()

    logger = logging.getLogger("hybrid")
    logger.addFilter(quiet)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return myo_sim.load("myolegs")
    finally:
        logger.removeFilter(quiet)


def set_coupled(model, data, joint: str, angle: float, reset: bool = True) -> None:
    """``qpos`` with ``joint`` at ``angle`` (rad), every joint-equality that
    follows it set by its polynomial (MuJoCo's ``y - y0 = sum_k c_k (x -
    x0)^k``), everything else at ``qpos0`` (``reset`` False: as it was, to
    pose several coordinates one after another)."""
    import mujoco
    if reset:
        data.qpos[:] = model.qpos0
    j = model.joint(joint).id
    adr = model.jnt_qposadr[j]
    data.qpos[adr] = angle
    x = angle - model.qpos0[adr]
    for e in range(model.neq):
        if model.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT and model.eq_obj2id[e] == j:
            dep = model.jnt_qposadr[model.eq_obj1id[e]]
            c = model.eq_data[e, :5]
            data.qpos[dep] = model.qpos0[dep] + sum(c[k] * x**k for k in range(5))


def pose(model, data, coordinates: dict) -> None:
    """Put MyoLeg at ``coordinates`` (name -> rad; the joints that follow
    each by their polynomials, every other coordinate at ``qpos0``) and
    compute its paths there: kinematics, tendon lengths, actuator lengths."""
    import mujoco
    data.qpos[:] = model.qpos0
    for name, q in coordinates.items():
        set_coupled(model, data, name, q, reset=False)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_tendon(model, data)
    mujoco.mj_transmission(model, data)


def normalised_fibre_length(model, data, parts, arch: dict) -> float:
    """MuJoCo's normalised fibre length ``(L - L_T) / L_0`` of a muscle made
    of the MyoLeg ``parts`` at the pose ``data`` holds (:func:`pose`), their
    F0-weighted mean (``arch``: :func:`architecture`)."""
    f0 = np.array([arch[p][0] for p in parts])
    norm = np.array([(data.actuator_length[model.actuator(p).id] - arch[p][2]) / arch[p][1]
                     for p in parts])
    return float(f0 @ norm / f0.sum())


def standing(model=None, data=None):
    """``(model, data)`` posed at the standing pose (every coordinate at
    ``qpos0``, the knee's coupled ones consistent), kinematics done."""
    import mujoco
    if model is None:
        model, data = myoleg_model()
    elif data is None:
        data = mujoco.MjData(model)
    set_coupled(model, data, KNEE_JOINT, 0.0)
    mujoco.mj_kinematics(model, data)
    return model, data


def to_phantom(points, model, data, knee=None) -> np.ndarray:
    """``(n, 3)`` MyoLeg world points (m) in the phantom's frame (module docstring)."""
    if knee is None:
        from .phantom import LANDMARKS
        knee = LANDMARKS["knee"]
    origin = data.body(KNEE_BODY).xpos
    return (np.asarray(points, float) - origin) @ ROTATION.T + np.asarray(knee, float)


def bone_meshes(model=None, data=None) -> dict:
    """``{bone: (vertices (n, 3) m, faces (f, 3), part (f,))}``: the phantom's
    bones from MyoLeg's meshes at the standing pose, in the phantom's frame (a
    bone made of several geoms, the foot, lists them one after the other;
    ``part`` numbers each face's geom: they overlap, so their insides are
    found one by one)."""
    model, data = standing(model, data)
    out = {}
    for bone, geoms in BONE_GEOMS.items():
        verts, faces, parts, base = [], [], [], 0
        for k, name in enumerate(geoms):
            g = model.geom(name).id
            mesh = model.geom_dataid[g]
            v0, nv = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
            f0, nf = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
            local = model.mesh_vert[v0:v0 + nv].astype(float)
            world = local @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
            verts.append(to_phantom(world, model, data))
            faces.append(model.mesh_face[f0:f0 + nf].astype(np.int64) + base)
            parts.append(np.full(nf, k))
            base += nv
        out[bone] = (np.concatenate(verts), np.concatenate(faces), np.concatenate(parts))
    return out


def save_bone_meshes(path, model=None, data=None) -> None:
    """Write :func:`bone_meshes` (vertices and faces; the parts merged: they
    are drawn, not sliced) to ``path`` (HDF5, ``/bones/<name>/vertices``,
    ``faces``): the meshes the phantom's pictures draw, where the physics
    uses the ones sliced from the labels (:mod:`hybrid.anatomy.build`).
    Deterministic: the same file for the same MyoLeg."""
    import h5py
    with h5py.File(path, "w", track_order=True) as f:
        f.attrs["source"] = ("MyoLeg's bone meshes (myo-sim, Apache-2.0) at the standing "
                             "pose, in the phantom's frame, m")
        for bone, (verts, faces, _) in bone_meshes(model, data).items():
            g = f.create_group(f"bones/{bone}")
            g.create_dataset("vertices", data=np.asarray(verts, float), track_times=False)
            g.create_dataset("faces", data=np.asarray(faces, np.int32), track_times=False)


def load_bone_meshes(path) -> dict:
    """``{bone: (vertices (n, 3) m, faces (f, 3))}`` of a :func:`save_bone_meshes` file."""
    import h5py
    with h5py.File(path, "r") as f:
        return {name: (g["vertices"][()], g["faces"][()].astype(np.int64))
                for name, g in f["bones"].items()}


def _elements(model, actuator: str) -> list:
    """A muscle actuator's tendon path in order: ``("site", id)`` and
    ``("wrap", geom id, side site id)`` entries."""
    import mujoco
    t = model.actuator_trnid[model.actuator(actuator).id, 0]
    out = []
    for w in range(model.tendon_adr[t], model.tendon_adr[t] + model.tendon_num[t]):
        if model.wrap_type[w] == mujoco.mjtWrap.mjWRAP_SITE:
            out.append(("site", int(model.wrap_objid[w])))
        else:
            out.append(("wrap", int(model.wrap_objid[w]), int(model.wrap_prm[w])))
    return out


def muscle_paths(model=None, data=None) -> dict:
    """``{MyoLeg muscle: (npoint, 3) m}``: each right-leg muscle's path at the
    standing pose in the phantom's frame, as MuJoCo computes it: its sites in
    order and, where it wraps a cylinder or sphere there, the tangent points
    (the gastrocnemii round the back of the knee)."""
    import mujoco
    model, data = standing(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_tendon(model, data)
    wrap = np.asarray(data.wrap_xpos).reshape(-1, 3)
    out = {}
    for a in range(model.nu):
        name = model.actuator(a).name
        if name.endswith("_r"):
            t = model.actuator_trnid[a, 0]
            adr, n = data.ten_wrapadr[t], data.ten_wrapnum[t]
            out[name] = to_phantom(wrap[adr:adr + n], model, data)
    return out


#: bellies on the MyoLeg-based phantom moved off the drawn phantom's extents,
#: ``(lowest z, highest z, free end)`` (m; None: the drawn belly's; the free
#: end, ``"insertion"``, ``"origin"`` or ``"both"``, a musculotendon junction
#: held by the tissue round it). Past a belly's ends, MyoLeg's path (its
#: sites and wrapping cylinders) is its tendon. The three long hamstrings'
#: upper ends free at 0.82 m, their origin tendons to the ischial tuberosity
#: (riding on the pelvis, their hip arms were 3-4.4 cm off MyoLeg's; now
#: 0.3-1.5). The hamstrings' lower ends 18 cm above the knee centre (lower, a
#: junction moving with the thigh bends the path there and the moment arms
#: fall away from MyoLeg's in deep flexion: at 0.60 m the long head's is
#: -1.6 cm at 120 deg against MyoLeg's 1.4); the short head's belly stands
#: over its MyoLeg origin (a single point on the femur at 0.71 m) to 0.80 m.
#: The sartorius' and gracilis' lower ends 6 cm above the knee centre, their
#: tendons MyoLeg's round the medial condyle to the pes anserinus (as
#: bellies across the knee, their knee arms were 4-4.5 cm off MyoLeg's; at
#: 0.62 m, the sartorius' belly, shorter and so thicker, pressed on the
#: rectus femoris and turned its hip arm at 90 deg). The vasti's lower ends
#: 10-12 cm above the knee centre, near MyoLeg's last femoral sites: their
#: tendons then leave at MyoLeg's angle into the patella (ending at the drawn
#: 0.57 m, 2 cm above the patella's sites, the tendon ran nearly
#: horizontally and the vastus lateralis' arm at full extension was 1.4 cm
#: short). The rectus femoris' upper end free at 0.90 m, its origin tendon
#: to MyoLeg's site on the pelvis (riding on the pelvis, its hip arm was 2.7
#: cm off at 90 deg). The gastrocnemii's upper ends below the back of the
#: knee, where MyoLeg's paths leave the cylinder they wrap there: their
#: heads are tendons from the femur round it. The bellies crossing the ankle end 8 cm above its
#: centre on the tibia or fibula (at the drawn 0.09-0.13 m, beside MyoLeg's
#: calcaneal site, the soleus' 1-cm tendon turned its moment arm's sign in
#: plantarflexion).
BELLIES = {"biceps_femoris_long": (0.70, 0.82, "both"),
           "biceps_femoris_short": (0.70, 0.80, "insertion"),
           "semimembranosus": (0.70, 0.82, "both"),
           "semitendinosus": (0.70, 0.82, "both"),
           "sartorius": (0.58, None, "both"),
           "gracilis": (0.58, None, "insertion"),
           "rectus_femoris": (None, 0.90, "origin"),
           "vastus_lateralis": (0.64, None, "insertion"),
           "vastus_medialis": (0.62, None, "insertion"),
           "tensor_fasciae_latae": (None, None, "both"),
           "gastrocnemius_medial": (0.20, 0.44, "origin"),
           "gastrocnemius_lateral": (0.20, 0.44, "origin"),
           **{m: (0.20, None, None) for m in (
               "soleus", "tibialis_anterior", "extensor_digitorum_longus", "peroneus_brevis",
               "tibialis_posterior", "flexor_digitorum_longus")}}


#: belly centres moved off MyoLeg's path, (x, y) m: its semimembranosus' and
#: semitendinosus' lines run ~1 cm apart through the back of the thigh, where
#: bellies centred on both split each other's pixels into slivers (the
#: semimembranosus' centroid jumped 4 cm between slices); the
#: semimembranosus lies deeper (anterior) and medial to the semitendinosus.
#: The semitendinosus moves 3 mm only: its 1.3-cm offset put its free lower
#: end off MyoLeg's line and its deep-flexion knee arm 1.1 cm off; the
#: semimembranosus' keeps the two apart (centroids move < 1 cm between slices)
CENTRE_OFFSETS = {"semimembranosus": (-0.010, 0.010), "semitendinosus": (-0.003, 0.0)}


#: bellies laid round MyoLeg's femur as the drawn phantom lays them round its
#: own (their drawn centres moved by the shift between the two femurs'
#: centroids at each height), not on MyoLeg's paths: the quadriceps' four
#: lines run within 3 cm of each other in front of the femur, and bellies
#: centred on them split each other (the vastus intermedius' centroids
#: jumped 11 cm sideways between slices and its path, straightening as the
#: knee bent, shortened where it should lengthen)
ROUND_THE_FEMUR = ("rectus_femoris", "vastus_lateralis", "vastus_medialis",
                   "vastus_intermedius")


def _bone_of_bodies(model) -> dict:
    """``{MyoLeg body: phantom bone}``, the patella's body as the tibia (as
    the drawn phantom's: MyoLeg's patella turns with the knee, ~1.1 times its
    angle about the knee centre)."""
    out = {}
    for bone, geoms in BONE_GEOMS.items():
        for g in geoms:
            out.setdefault(model.body(int(model.geom_bodyid[model.geom(g).id])).name,
                           bone)  # the tibia's body also carries the fibula
    out[model.body(int(model.geom_bodyid[model.geom("patella_r").id])).name] = "tibia"
    return out


#: the coupled motions of MyoLeg's knee the phantom's tendon points follow
#: (:func:`coupled_motions`): on its hinged tibia, MyoLeg's tibia's and its
#: patella's (a body of its own in MyoLeg, on the phantom's tibia here); on
#: its femur, the femur's as MyoLeg's tibia sees it
KNEE_MOTIONS = {"knee_tibia": KNEE_BODY, "knee_patella": "patella_r"}
FEMUR_MOTION = "knee_femur"
#: the knee angles the motions are sampled at, deg (MyoLeg's 0-120 range,
#: its polynomials beyond it, past the phantom's -5-135)
MOTION_ANGLES_DEG = tuple(range(-10, 145, 5))


def coupled_motions(model=None, data=None, angles_deg=MOTION_ANGLES_DEG) -> dict:
    """``{name: CoupledMotion}``: where the points of MyoLeg's tibia and
    patella (:data:`KNEE_MOTIONS`) go on the phantom's tibia as the knee
    turns, and its femur's on the phantom's femur (:data:`FEMUR_MOTION`).
    MyoLeg's tibia follows its knee coordinate with two translations and two
    further rotations (varus-valgus, axial) by its joint equalities, its
    patella on coordinates of its own; the phantom's knee is a hinge about
    MyoLeg's knee axis at the standing pose (:data:`AXES`, :data:`LANDMARKS`).
    So a point ``p`` (phantom frame, standing) of MyoLeg's body goes, at knee
    angle ``q``, to ``G(q) p`` (the body's motion relative to the femur,
    which stays put with the hip at 0) in the world, and to ``H(q)^-1 G(q)
    p`` on the phantom's tibia (``H(q)``: its hinge turned by ``q``): the
    motion's affine map at ``q``. A femur point sits relative to the
    phantom's tibia where it sits relative to MyoLeg's at ``H(q)
    G_tibia(q)^-1 p``, on the femur that stays put."""
    from scipy.spatial.transform import Rotation

    from .table import CoupledMotion
    model, data = standing(model, data)
    import mujoco
    axis = np.asarray(AXES["knee"], float)
    axis /= np.linalg.norm(axis)
    knee = np.asarray(LANDMARKS["knee"], float)

    origin = data.body(KNEE_BODY).xpos.copy()  # to_phantom's shift, at standing

    def poses(q):
        set_coupled(model, data, KNEE_JOINT, q)
        mujoco.mj_kinematics(model, data)
        return {n: (ROTATION @ data.body(b).xmat.reshape(3, 3) @ ROTATION.T,
                    ROTATION @ (data.body(b).xpos - origin) + knee)
                for n, b in KNEE_MOTIONS.items()}

    rest = poses(0.0)
    samples = {n: [] for n in (*KNEE_MOTIONS, FEMUR_MOTION)}
    for deg in angles_deg:
        q = np.radians(deg)
        rh = Rotation.from_rotvec(q * axis).as_matrix()
        th = knee - rh @ knee  # H(p) = rh p + th
        maps = {}
        for n, (r, x) in poses(q).items():
            r0, x0 = rest[n]
            rg = r @ r0.T  # G(p) = rg p + tg
            tg = x - rg @ x0
            maps[n] = (rh.T @ rg, rh.T @ (tg - th))  # H^-1 G
            if n == "knee_tibia":  # H G^-1
                maps[FEMUR_MOTION] = (rh @ rg.T, th - rh @ rg.T @ tg)
        for n, (a, b) in maps.items():
            samples[n].append(tuple(float(v) for v in np.round(np.concatenate(
                [a.ravel(), b]), 7)))
    standing(model, data)
    bones = _bone_of_bodies(model)
    return {n: CoupledMotion(bones["femur_r" if n == FEMUR_MOTION else KNEE_BODY], "knee",
                             tuple(float(d) for d in angles_deg), tuple(v))
            for n, v in samples.items()}


def tendon_paths(table, model=None, data=None) -> dict:
    """``({muscle: (entry, ...)}, {muscle: (entry, ...)})``: the tissue
    table's ``tendon`` and ``origin_tendon`` (via points ``(bone, (x, y,
    z))`` and :class:`~hybrid.anatomy.table.TendonWrap` cylinders, from the
    belly outward) in the phantom's frame, on the phantom's bones: MyoLeg's
    path past the belly's lower end's height (from the first of its segments
    between sites that spans it) for the muscles the drawn table gives a
    tendon (the quadriceps, the muscles crossing the ankle) and those whose
    lower end :data:`BELLIES` makes free; above its upper end's height for
    those whose upper end it makes free (the gastrocnemii's heads). A
    cylinder goes to one of a muscle's tendons only. On a path that crosses
    the knee (from the femur or pelvis to the tibia or patella) the points
    and cylinders on the knee's far side from the belly follow MyoLeg's
    coupled knee (:func:`coupled_motions`): a belly above the knee, the
    tibia's and the patella's (``knee_tibia``, ``knee_patella``, both on the
    phantom's tibia); a belly below it (the gastrocnemii), the femur's
    (``knee_femur``), as the belly rides on the hinged tibia. The ankle
    muscles' tibia points stay fixed on it, as their bellies ride on it. (A
    hinged tibia with the patella as one tibia point put the gastrocnemii's
    knee arms up to 1.8 cm and the vasti's up to 1.1 cm off MyoLeg's in deep
    flexion, the hamstrings' 0.9: exactly what MyoLeg gives with its tibia's
    coupled coordinates held at 0.)"""
    from . import phantom as P
    from .table import TendonPoint, TendonWrap
    model, data = standing(model, data)
    body_bone = _bone_of_bodies(model)
    parts = muscle_parts(table)
    keys = {m[0]: _belly_keys(m[0], m[-1]) for m in P.MUSCLES}

    def bone_of(body):
        return body_bone[model.body(int(body)).name]

    def r5(v):
        return tuple(float(x) for x in np.round(v, 5))

    motion_of = {model.body(b).id: n for n, b in KNEE_MOTIONS.items()}
    above = {model.body("pelvis").id, model.body("femur_r").id}

    def body_of(e):
        return int(model.site_bodyid[e[1]] if e[0] == "site" else model.geom_bodyid[e[1]])

    def entry(e, moves):
        body = body_of(e)
        motion = moves.get(body)
        if e[0] == "site":
            p = to_phantom(data.site_xpos[e[1]][None], model, data)[0]
            return TendonPoint(bone_of(body), r5(p), motion)
        g, side = e[1], e[2]
        centre = to_phantom(data.geom_xpos[g][None], model, data)[0]
        axis = ROTATION @ data.geom_xmat[g].reshape(3, 3)[:, 2]
        sp = to_phantom(data.site_xpos[side][None], model, data)[0]
        return TendonWrap(bone_of(body), r5(centre), float(round(model.geom_size[g, 0], 5)),
                          r5(axis), r5(sp), motion)

    insertion, origin = {}, {}
    for t in table.muscles:
        free = BELLIES.get(t.name, (None, None, None))[2]
        if not (t.tendon or free) or not parts.get(t.name):
            continue
        elements = _elements(model, parts[t.name][0])
        site_at = [i for i, e in enumerate(elements) if e[0] == "site"]
        z = [to_phantom(data.site_xpos[elements[i][1]][None], model, data)[0, 2]
             for i in site_at]

        def first_below(height):
            for k in range(1, len(z)):
                if z[k] < height:
                    return k
            raise ValueError(f"MyoLeg's {parts[t.name][0]} path does not pass below "
                             f"{height} m, where {t.name}'s belly ends")

        # crossing the knee: the points on the knee's far side from the belly
        # follow the knee's motions (the near side rides with the belly)
        bodies = [body_of(e) for e in elements]
        crossing = any(b in above for b in bodies) and any(b in motion_of for b in bodies)
        below = motion_of if crossing else {}
        taken = 0  # the elements an origin tendon has
        if free in ("origin", "both"):
            top = keys[t.name][-1][0]
            taken = site_at[first_below(top)]
            while taken and elements[taken - 1][0] == "wrap" and to_phantom(
                    data.geom_xpos[elements[taken - 1][1]][None], model, data)[0, 2] < top:
                taken -= 1  # a cylinder below the belly's top is the far tendon's
            if top < LANDMARKS["knee"][2]:  # a belly below the knee
                moves, below = ({model.body("femur_r").id: FEMUR_MOTION} if crossing else {}), {}
            else:
                moves = {}
            origin[t.name] = tuple(entry(e, moves) for e in reversed(elements[:taken]))
        if t.tendon or free in ("insertion", "both"):
            tail = elements[max(site_at[first_below(keys[t.name][0][0]) - 1] + 1, taken):]
            insertion[t.name] = tuple(entry(e, below) for e in tail)
    return insertion, origin


def section_segments(verts: np.ndarray, faces: np.ndarray, z: float) -> np.ndarray:
    """``(k, 2, 2)`` the segments (x, y) where the plane at height ``z`` cuts the
    triangles ``faces`` of ``verts`` (a closed mesh cuts into closed loops)."""
    tri = verts[faces]  # (f, 3, 3)
    above = tri[:, :, 2] > z
    n_above = above.sum(axis=1)
    cut = (n_above == 1) | (n_above == 2)
    tri, above = tri[cut], above[cut]
    # each cut triangle has one vertex alone on its side: the two edges from it cross
    lone = np.where(above.sum(axis=1) == 1, np.argmax(above, axis=1), np.argmin(above, axis=1))
    rows = np.arange(len(tri))
    a = tri[rows, lone]
    ends = []
    for k in (1, 2):
        b = tri[rows, (lone + k) % 3]
        t = (z - a[:, 2]) / (b[:, 2] - a[:, 2])
        ends.append(a[:, :2] + t[:, None] * (b[:, :2] - a[:, :2]))
    return np.stack(ends, axis=1)


def rasterize(segments: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(inside (len(ys), len(xs)) bool, odd (len(ys),) bool)``: the pixel
    centres ``(xs[j], ys[i])`` inside the loops ``segments`` (``(k, 2, 2)``, x
    and y, m) by the even-odd rule, and the rows crossed an odd number of
    times (a loop left open by a hole in the mesh: those rows' fill is not to
    be trusted)."""
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    inside = np.zeros((len(ys), len(xs)), bool)
    if not len(segments):
        return inside, np.zeros(len(ys), bool)
    (xa, ya), (xb, yb) = segments[:, 0].T, segments[:, 1].T
    # a segment crosses a row when the row lies in [min y, max y) (half-open: a
    # vertex on the row counts once)
    lo, hi = np.minimum(ya, yb), np.maximum(ya, yb)
    cross = (ys[:, None] >= lo[None]) & (ys[:, None] < hi[None])  # (ny, k)
    with np.errstate(invalid="ignore", divide="ignore"):
        xc = xa[None] + (ys[:, None] - ya[None]) * (xb - xa)[None] / (yb - ya)[None]
    left = np.where(cross, xc, np.inf)  # (ny, k)
    count = (left[:, None, :] < xs[None, :, None]).sum(axis=2)  # crossings left of each centre
    inside[:] = count % 2 == 1
    return inside, cross.sum(axis=1) % 2 == 1


def phantom_grid() -> np.ndarray:
    """The phantom's pixel centres along x (and y), m: ``-HALF .. HALF`` every ``PIXEL``."""
    from .phantom import HALF, PIXEL
    return -HALF + PIXEL * np.arange(int(round(2 * HALF / PIXEL)) + 1)


def slice_bones(z_values, meshes: dict | None = None, xs=None, ys=None) -> dict:
    """``{bone: (nz, len(ys), len(xs)) bool}``: the bones' cross-sections at the
    heights ``z_values`` (m) at the pixel centres ``xs`` x ``ys`` (m; the
    phantom's grid by default, :func:`phantom_grid`).

    Even-odd scanlines of each slice's section loops, geom by geom (a bone's
    geoms may overlap); where a hole in the mesh leaves a loop open (MyoLeg's
    pelvis and tibia are not closed), the rows it leaves with an odd crossing
    count are decided pixel by pixel by the mesh's generalized winding number
    instead (inside above 1/2)."""
    from ..elastic.geometry import winding_numbers
    xs = phantom_grid() if xs is None else np.asarray(xs, float)
    ys = phantom_grid() if ys is None else np.asarray(ys, float)
    meshes = bone_meshes() if meshes is None else meshes
    out = {}
    for bone, (v, f, part) in meshes.items():
        images = np.zeros((len(z_values), len(ys), len(xs)), bool)
        for k in np.unique(part):
            fk = f[part == k]
            tri = v[fk]
            for i, z in enumerate(z_values):
                seg = section_segments(v, fk, float(z))
                img, odd = rasterize(seg, xs, ys)
                if odd.any():
                    cols = np.flatnonzero((xs >= seg[..., 0].min()) & (xs <= seg[..., 0].max()))
                    rows = np.flatnonzero(odd)
                    img[rows] = False
                    rr, cc = np.meshgrid(rows, cols, indexing="ij")
                    pts = np.stack([xs[cc.ravel()], ys[rr.ravel()], np.full(rr.size, float(z))],
                                   axis=1)
                    img[rr.ravel(), cc.ravel()] = winding_numbers(pts, tri) > 0.5
                images[i] |= img
        out[bone] = images
    return out


def bone_overlap(volume, table, meshes: dict | None = None) -> dict:
    """How a label volume's bones compare with MyoLeg's, on the volume's own
    grid: ``{bone: {"volume_cm3": (the volume's, MyoLeg's), "dice": overlap,
    "z_m": ((lowest, highest slice), the same for MyoLeg)}}`` for each of the
    table's bones that MyoLeg has (:data:`BONE_GEOMS`)."""
    nz, ny, nx = volume.labels.shape
    zs = volume.origin[2] + volume.spacing[0] * np.arange(nz)
    ys = volume.origin[1] + volume.spacing[1] * np.arange(ny)
    xs = volume.origin[0] + volume.spacing[2] * np.arange(nx)
    meshes = bone_meshes() if meshes is None else meshes
    names = [b.name for b in table.bones if b.name in BONE_GEOMS]
    sliced = slice_bones(zs, {n: meshes[n] for n in names}, xs, ys)
    voxel = float(np.prod(volume.spacing)) * 1e6
    out = {}
    for b in table.bones:
        if b.name not in sliced:
            continue
        ours, theirs = volume.labels == b.label, sliced[b.name]
        span = [(float(zs[m.any(axis=(1, 2))].min()), float(zs[m.any(axis=(1, 2))].max()))
                if m.any() else None for m in (ours, theirs)]
        total = ours.sum() + theirs.sum()
        out[b.name] = {"volume_cm3": (float(ours.sum() * voxel), float(theirs.sum() * voxel)),
                       "dice": float(2 * (ours & theirs).sum() / total) if total else 0.0,
                       "z_m": tuple(span)}
    return out


def muscle_parts(table) -> dict:
    """``{muscle: (MyoLeg muscles...)}`` for every muscle of a tissue table:
    :data:`SPLIT_MUSCLES`, else its ``opensim`` name, else none."""
    return {t.name: SPLIT_MUSCLES.get(t.name, (t.opensim,) if t.opensim else ())
            for t in table.muscles}


def architecture(model=None) -> dict:
    """``{MyoLeg muscle: (F0 N, optimal fibre length m, tendon slack length m)}``
    of its right leg, from MuJoCo's muscle actuators (``gainprm[2]``; the
    lengths from its ``lengthrange`` over its operating ``range``, as MuJoCo
    computes them)."""
    if model is None:
        model, _ = myoleg_model()
    out = {}
    for a in range(model.nu):
        name = model.actuator(a).name
        if name.endswith("_r"):
            g, lr = model.actuator_gainprm[a], model.actuator_lengthrange[a]
            l0 = (lr[1] - lr[0]) / (g[1] - g[0])
            out[name] = (float(g[2]), float(l0), float(lr[0] - g[0] * l0))
    return out


def hill_architecture(table, model=None, data=None) -> dict:
    """``{muscle: (F0 N, optimal fibre length m, normalised fibre length at the
    standing pose)}`` of the table's muscles as MyoLeg has them: MuJoCo's
    muscle normalisation ``l = (L - L_T) / L_0`` (:func:`architecture`) at
    the standing pose; a muscle of several MyoLeg parts sums their F0 and
    takes the F0-weighted mean of the rest."""
    import mujoco
    model, data = standing(model, data)
    mujoco.mj_tendon(model, data)
    mujoco.mj_transmission(model, data)
    arch = architecture(model)
    out = {}
    for m, parts in muscle_parts(table).items():
        if not parts:
            continue
        f0 = np.array([arch[p][0] for p in parts])
        l_opt = np.array([arch[p][1] for p in parts])
        out[m] = (float(f0.sum()), float(f0 @ l_opt / f0.sum()),
                  normalised_fibre_length(model, data, parts, arch))
    return out


def force_curves(table, model=None) -> dict:
    """``{muscle: (lmin, lmax, fpmax, fvmax)}``: the table's muscles' MuJoCo
    curve parameters as MyoLeg has them (``gainprm[4]``, ``[5]``, ``[7]``,
    ``[8]``; a muscle of several MyoLeg parts the F0-weighted mean), for the
    tissue table's ``force_curves`` (:mod:`hybrid.muscles.hill`)."""
    if model is None:
        model, _ = myoleg_model()
    out = {}
    for m, parts in muscle_parts(table).items():
        if not parts:
            continue
        g = np.array([model.actuator_gainprm[model.actuator(p).id] for p in parts])
        w = g[:, 2] / g[:, 2].sum()
        out[m] = tuple(round(float(w @ g[:, k]), 4) for k in (4, 5, 7, 8))
    return out


def isometric_torques(table, muscles, coordinate: str, angles_rad, model=None, data=None,
                      step: float = 1e-4) -> dict:
    """``{muscle: ((nangle,) N m, (nangle,) normalised fibre length)}``:
    MyoLeg's isometric torque about
    ``coordinate`` of each of the table's ``muscles`` fully active (every
    one of its MyoLeg parts at activation 1), posed statically at each angle
    (the coordinates that follow it by their polynomials, the rest at
    ``qpos0``, no velocity): MuJoCo's muscle force (``actuator_force``, its
    own force-length curves) times the excursion moment arm ``-dL/dq`` of the
    part's path (central differences of ``step`` rad), summed over the parts.
    The normalised fibre length is :func:`normalised_fibre_length`'s.
    Muscles MyoLeg lacks are left out."""
    import mujoco
    if model is None:
        model, data = myoleg_model()
    elif data is None:
        data = mujoco.MjData(model)
    parts = muscle_parts(table)
    ids = {m: [model.actuator(p).id for p in parts.get(m, ())] for m in muscles}
    ids = {m: a for m, a in ids.items() if a}

    def lengths(q):
        pose(model, data, {coordinate: q})
        return data.actuator_length.copy()

    arch = architecture(model)
    out = {m: (np.zeros(len(angles_rad)), np.zeros(len(angles_rad))) for m in ids}
    for k, q in enumerate(angles_rad):
        arm = -(lengths(q + step) - lengths(q - step)) / (2 * step)
        set_coupled(model, data, coordinate, q)
        data.qvel[:] = 0.0
        data.act[:] = 0.0
        for a in (a for m in ids.values() for a in m):
            data.act[model.actuator_actadr[a]] = 1.0
        mujoco.mj_forward(model, data)
        for m, a in ids.items():
            out[m][0][k] = float(np.sum(-data.actuator_force[a] * arm[a]))
            out[m][1][k] = normalised_fibre_length(model, data, parts[m], arch)
    return out


def volume_targets(table, model=None, sigma: float = SIZING_SPECIFIC_TENSION) -> dict:
    """``{muscle: m^3}``: each of the table's muscles' volume from MyoLeg's
    architecture, ``V = sum over its parts of F0 L_opt / sigma`` (PCSA times
    optimal fibre length); muscles MyoLeg lacks are left out."""
    arch = architecture(model)
    return {m: sum(arch[p][0] * arch[p][1] for p in parts) / sigma
            for m, parts in muscle_parts(table).items() if parts}


def _centre_at(path: np.ndarray, z: float, above: bool = False):
    """``(x, y)`` where the polyline ``path`` crosses height ``z`` (its first
    segment that spans it), or None; ``above``: its highest point's where
    ``z`` is above it all."""
    for a, b in zip(path[:-1], path[1:]):
        lo, hi = min(a[2], b[2]), max(a[2], b[2])
        if lo <= z <= hi and hi > lo:
            t = (z - a[2]) / (b[2] - a[2])
            return a[:2] + t * (b[:2] - a[:2])
    if above and z > path[:, 2].max():
        return path[np.argmax(path[:, 2]), :2]
    return None


def _belly_keys(name: str, keys: list) -> list:
    """The drawn keyframes of a muscle, moved onto its :data:`BELLIES` range
    (scaled in z) where it has one."""
    if name not in BELLIES:
        return keys
    lo, hi, _ = BELLIES[name]
    if lo is None and hi is None:  # the drawn extents, only an end freed
        return keys
    z0, z1 = keys[0][0], keys[-1][0]
    lo, hi = z0 if lo is None else lo, z1 if hi is None else hi
    return [(lo + (k[0] - z0) * (hi - lo) / (z1 - z0), *k[1:]) for k in keys]


def _buildable(region: np.ndarray, order: int) -> np.ndarray:
    """The region as the tissue build will take it: the build's own clean-up
    (:func:`hybrid.anatomy.build.clean_region`) and the drawn phantom's star
    cut in turn until the clean-up changes nothing, then, while the build's
    ray polygon of ``order`` rays would not be simple, one pixel peeled off
    and again (a few times at most; what is peeled becomes another tissue's)."""
    from scipy import ndimage

    from .build import clean_region, region_centre
    from .phantom import _star_shaped
    from .polygon import polygon
    for _peel in range(6):
        for _ in range(10):
            cut = _star_shaped(region, samples=64)  # finer than the drawn phantom's 24
            cleaned = clean_region(cut)
            if np.array_equal(cleaned, region):
                break
            region = cleaned
        try:
            polygon(region, region_centre(region), order)
            return region
        except ValueError:
            thinner = ndimage.binary_erosion(region)
            if thinner.sum() < 4:
                return region
            region = thinner
    return region


#: MyoLeg's joint centres and foot ends at the standing pose in the phantom's
#: frame (m): the hip, knee and ankle are the femur's, tibia's and talus's body
#: origins, the heel and toe its foot meshes' most posterior and anterior
#: points (:func:`landmarks` recomputes them; a test keeps the two equal)
LANDMARKS = {"hip": (0.0013, -0.0003, 0.9244), "knee": (0.0, 0.0, 0.52),
             "ankle": (0.0, -0.0097, 0.12), "heel": (0.0016, -0.0682, 0.0844),
             "toe": (-0.0067, 0.1973, 0.0732)}


def landmarks(model=None, data=None) -> dict:
    """:data:`LANDMARKS` from myo-sim's model (m, rounded to 0.1 mm)."""
    model, data = standing(model, data)
    pick = {"hip": "femur_r", "knee": KNEE_BODY, "ankle": "talus_r"}
    out = {k: to_phantom(data.body(b).xpos[None], model, data)[0] for k, b in pick.items()}
    foot = bone_meshes(model, data)["foot"][0]
    out["heel"], out["toe"] = foot[foot[:, 1].argmin()], foot[foot[:, 1].argmax()]
    return {k: tuple(float(x) for x in np.round(v, 4)) for k, v in out.items()}


#: MyoLeg's hip flexion, knee and ankle axes at the standing pose, in the
#: phantom's frame (unit; positive rotation = its coordinate's positive
#: angle: the knee's is within 4 degrees of -x, the ankle's 12 degrees
#: oblique); :func:`joint_axes` recomputes them, a test keeps the two equal
AXES = {"hip": (1.0, 0.0008, 0.0), "knee": (-0.9975, -0.0007, -0.0707),
        "ankle": (0.9792, -0.1041, -0.1741)}
#: MyoLeg's coordinate of each of the phantom's hinges
COORDINATES = {"hip": "hip_flexion_r", "knee": KNEE_JOINT, "ankle": "ankle_angle_r"}


def joint_axes(model=None, data=None) -> dict:
    """:data:`AXES` from myo-sim's model (rounded to 1e-4)."""
    import mujoco
    model, data = standing(model, data)
    mujoco.mj_kinematics(model, data)
    return {k: tuple(float(x) for x in np.round(ROTATION @ data.xaxis[model.joint(j).id], 4))
            for k, j in COORDINATES.items()}


def myoleg_phantom_paths():
    """Paths of the shipped MyoLeg-based label volume and table
    (:mod:`hybrid.data`; :func:`make_myoleg_phantom` makes them, myo-sim needed)."""
    from .phantom import shipped_paths
    return shipped_paths("myoleg")


#: how far each painting moves a muscle's size towards its target (the exponent
#: of target / volume; 1/2 would be the whole way for a lone muscle, but
#: neighbours competing for pixels then overshoot each other)
GAIN = 0.35
#: the part of a muscle's ellipse (normalised radius) it keeps where its
#: neighbours would take it whole (:func:`make_myoleg_phantom`)
CORE = 0.3
#: the knee's fill (:func:`make_myoleg_phantom`), m from the knee centre: fat
#: wherever the overlap of the convex hulls of the slices at ``hulls`` (the
#: calf's and the thigh's) reaches, in the slices within ``band``. Without it
#: the limb at the joint line is the bones and 8 mm of fat (6.3 x 7.2 cm at
#: 0.545 m, its posterior skin 6 mm behind the knee axis: the bellies end
#: above the knee and tendons are not voxelized), and in deep flexion that
#: skin is dragged into the joint (26.9 mm inside the skin at 125 degrees;
#: with the fill 9.7 x 7.9 cm, 3 cm behind the axis, 6.3 mm)
KNEE_FILL = dict(hulls=(-0.10, 0.10), band=(-0.07, 0.08))


def _hull_mask(body: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """``body``'s convex hull, rasterized on the slice grid (with ``body``)."""
    from scipy.spatial import ConvexHull
    yy, xx = np.meshgrid(grid, grid, indexing="ij")
    pts = np.column_stack([xx[body], yy[body]])
    hull = pts[ConvexHull(pts).vertices]
    inside, _ = rasterize(np.stack([hull, np.roll(hull, -1, axis=0)], axis=1), grid, grid)
    return inside | body


def _fill_knee(labels: np.ndarray, zs: np.ndarray, grid: np.ndarray, fat_label: int) -> None:
    """:data:`KNEE_FILL` in place: fat in the knee's slices wherever the
    overlap of the calf's and the thigh's hulls reaches and nothing else is."""
    knee = LANDMARKS["knee"][2]
    below, above = (int(np.argmin(np.abs(zs - (knee + d)))) for d in KNEE_FILL["hulls"])
    overlap = _hull_mask(labels[below] > 0, grid) & _hull_mask(labels[above] > 0, grid)
    lo, hi = (knee + d for d in KNEE_FILL["band"])
    for k in np.flatnonzero((zs >= lo - 1e-9) & (zs <= hi + 1e-9)):
        labels[k][overlap & (labels[k] == 0)] = fat_label


def make_myoleg_phantom(rounds: int = 8, fat_thickness: float = 0.008, model=None, data=None):
    """``(LabelVolume, TissueTable)``: the drawn phantom's slices, tissues and
    belly extents (moved where :data:`BELLIES` says) with MyoLeg's anatomy
    where it has one (the default anatomy):

    * bones: MyoLeg's, sliced (:func:`slice_bones`);
    * muscles: each belly over the z range of its drawn keyframes (or its
      :data:`BELLIES` range), its cross-section the drawn ellipse's shape
      and taper, centred at each height on MyoLeg's path (the mean of its
      parts' paths; :data:`CENTRE_OFFSETS`; the quadriceps round the femur,
      :data:`ROUND_THE_FEMUR`), and scaled, over ``rounds`` paintings, to its
      volume target (:func:`volume_targets`; the pectineus, which MyoLeg
      lacks, keeps its drawn centre and size); each pixel to the muscle it
      is deepest in, never to a bone, each region made star-shaped as the
      drawn phantom's;
    * fat: ``fat_thickness`` round the convex hull of bone and muscle in each
      slice, and the knee's fill (:data:`KNEE_FILL`); the skin its outer edge;
    * the table: the tendons MyoLeg's paths past the bellies
      (:func:`tendon_paths`; free ends where :data:`BELLIES` makes them),
      every muscle's architecture MyoLeg's (:func:`hill_architecture`), and
      where a belly's upper end rides on its origin bone above MyoLeg's
      origin site its ``mtu_top`` (that site's height: the drawn extents
      are fleshy origins along the bone, MyoLeg's a point).

    Deterministic. The drawn phantom's painting (:mod:`hybrid.anatomy.phantom`)
    is reused; only the sources differ."""
    from scipy import ndimage

    from . import phantom as P
    from .volume import LabelVolume
    model, data = standing(model, data)
    table = P.phantom_table()
    zs = np.round(np.arange(P.Z0, P.Z1 + P.DZ / 2, P.DZ), 6)
    grid = phantom_grid()
    yy, xx = np.meshgrid(grid, grid, indexing="ij")
    meshes = bone_meshes(model, data)
    bones = slice_bones(zs, meshes, grid, grid)
    paths = muscle_paths(model, data)
    parts = muscle_parts(table)
    targets = volume_targets(table, model)
    voxel = float(P.DZ * P.PIXEL * P.PIXEL)
    scale = {m[0]: 1.0 for m in P.MUSCLES}
    orders = {t.label: t.order for t in table.tissues}
    disk = np.hypot(*np.mgrid[-8:9, -8:9]) * P.PIXEL <= fat_thickness
    belly_keys = {m[0]: _belly_keys(m[0], m[-1]) for m in P.MUSCLES}
    # MyoLeg's femur against the drawn one, per slice (None off the drawn femur)
    femur_shift = []
    for k, z in enumerate(zs):
        drawn, mask = P._interp(P.BONES["femur"], z), bones["femur"][k]
        femur_shift.append(None if drawn is None or not mask.any() else
                           np.array([xx[mask].mean(), yy[mask].mean()]) - drawn[:2])
    for round_ in range(rounds):
        labels = np.zeros((len(zs), len(grid), len(grid)), np.uint8)
        for k, z in enumerate(zs):
            sl = labels[k]
            final = round_ == rounds - 1  # the earlier paintings only size the muscles
            for t in table.bones:  # star-shaped too (the femur's neck and trochanter are not)
                mask = bones[t.name][k] & (sl == 0)
                if mask.any():
                    sl[_buildable(mask, t.order) if final else mask] = t.label
            best = np.full(sl.shape, 1.0)
            owner = np.zeros(sl.shape, np.uint8)
            depth = {}
            for i, (name, *_) in enumerate(P.MUSCLES):
                keys = belly_keys[name]
                e = P._interp(keys, z)
                if e is None:
                    continue
                if name in ROUND_THE_FEMUR:
                    if femur_shift[k] is not None:
                        e[:2] += femur_shift[k]
                else:
                    above = BELLIES.get(name, (0, 0, None))[2] in ("insertion", "both")
                    centres = [c for c in (_centre_at(paths[p], z, above) for p in parts[name])
                               if c is not None]
                    if centres:
                        e[:2] = np.mean(centres, axis=0) + CENTRE_OFFSETS.get(name, (0.0, 0.0))
                f = P._taper(keys, z) * scale[name]
                d = ((xx - e[0]) / (e[2] * f)) ** 2 + ((yy - e[1]) / (e[3] * f)) ** 2
                win = d <= best
                best[win] = d[win]
                owner[win] = 20 + i
                depth[20 + i] = d
            owner[sl > 0] = 0
            # a muscle its neighbours took whole keeps its core (where MyoLeg's
            # paths meet, the triceps surae's at the heel): slices stay contiguous
            for label, d in depth.items():
                if not (owner == label).any():
                    owner[(d <= CORE**2) & (sl == 0)] = label
            for label in np.unique(owner[owner > 0]):
                region = owner == label
                sl[_buildable(region, orders[label]) if final else P._star_region(region)] = label
            body = sl > 0
            if final and body.sum() >= 3:  # the fat only once: it sizes no muscle
                skin = ndimage.binary_dilation(_hull_mask(body, grid), structure=disk)
                sl[skin & (sl == 0)] = P.FAT_LABEL
        if round_ == rounds - 1:
            _fill_knee(labels, zs, grid, P.FAT_LABEL)
            break
        for t in table.muscles:
            if t.name in targets:
                have = (labels == t.label).sum() * voxel
                if have > 0:
                    scale[t.name] *= float((targets[t.name] / have) ** GAIN)
    import dataclasses
    tendons, heads = tendon_paths(table, model, data)  # MyoLeg's, not the drawn's
    free = {n: f[2] for n, f in BELLIES.items()}
    table = dataclasses.replace(table, tissues=tuple(
        dataclasses.replace(t, tendon=tendons.get(t.name), origin_tendon=heads.get(t.name),
                            insertion=None if free.get(t.name) in ("insertion", "both")
                            else t.insertion,
                            origin=None if free.get(t.name) in ("origin", "both") else t.origin)
        if t.name in tendons or t.name in heads else t for t in table.tissues),
        coupled_motions=coupled_motions(model, data))
    # fleshy origins: a belly whose upper end rides on its origin bone above
    # MyoLeg's (single) origin site there counts its musculotendon length from
    # that site's height (the vasti on the femur's shaft, 8-13 cm; the ankle's
    # muscles on the tibia and fibula, 0.3-6 cm)
    tops = {t.name: round(float(paths[parts[t.name][0]][0, 2]), 4) for t in table.muscles
            if t.origin and len(parts.get(t.name, ())) == 1
            and paths[parts[t.name][0]][0, 2] < belly_keys[t.name][-1][0]}
    table = dataclasses.replace(table, tissues=tuple(
        dataclasses.replace(t, mtu_top=tops[t.name]) if t.name in tops else t
        for t in table.tissues))
    # every muscle's architecture MyoLeg's (F0, optimal fibre length, the
    # normalised fibre length at the standing pose): its hamstrings' optimal
    # lengths (0.12 m the long head's and the semimembranosus') are longer
    # than Ward 2009's the drawn phantom takes (0.098, 0.069)
    arch = hill_architecture(table, model, data)
    curves = force_curves(table, model)  # its muscle curves, for force_curves = "myoleg"
    table = dataclasses.replace(table, tissues=tuple(
        dataclasses.replace(t, max_isometric_force=round(arch[t.name][0], 2),
                            optimal_fibre_length=round(arch[t.name][1], 4),
                            rest_fibre_length_norm=round(arch[t.name][2], 3), pcsa=None,
                            force_curves=curves[t.name])
        if t.name in arch else t for t in table.tissues))
    # from the first slice with tissue (MyoLeg's heel is above the drawn foot's sole)
    k0 = int(np.flatnonzero(labels.any(axis=(1, 2)))[0])
    volume = LabelVolume(labels[k0:], np.array([P.DZ, P.PIXEL, P.PIXEL]),
                         np.array([grid[0], grid[0], zs[k0]]))
    return volume, table
