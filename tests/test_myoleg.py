"""MyoLeg as an anatomy source (hybrid.anatomy.myoleg): the frame, the bones
sliced on the phantom's grid, the muscles' paths."""

import numpy as np
import pytest

from hybrid.anatomy import myoleg as M

pytest.importorskip("myo_sim")


@pytest.fixture(scope="module")
def posed():
    return M.standing()


@pytest.fixture(scope="module")
def meshes(posed):
    return M.bone_meshes(*posed)


def test_the_frame_puts_the_knee_on_the_phantoms(posed):
    from hybrid.anatomy.phantom import LANDMARKS
    model, data = posed
    knee = M.to_phantom(data.body("tibia_r").xpos[None], model, data)[0]
    np.testing.assert_allclose(knee, LANDMARKS["knee"], atol=1e-12)
    hip = M.to_phantom(data.body("femur_r").xpos[None], model, data)[0]
    ankle = M.to_phantom(data.body("talus_r").xpos[None], model, data)[0]
    assert 0.35 < hip[2] - knee[2] < 0.45 and 0.35 < knee[2] - ankle[2] < 0.45
    # MyoLeg's knee axis, turned, is the phantom's (-x: flexion moves the foot back)
    axis = data.xaxis[model.joint("knee_angle_r").id] @ M.ROTATION.T
    assert axis[0] < -0.99


def test_the_toes_point_forward_and_the_fibula_lies_lateral(meshes):
    foot, fibula, tibia = meshes["foot"][0], meshes["fibula"][0], meshes["tibia"][0]
    assert foot[:, 1].max() > 0.15 > -foot[:, 1].min()  # y anterior
    assert fibula[:, 0].mean() > tibia[:, 0].mean()  # x lateral


def test_a_box_slices_to_its_area_closed_or_open():
    """A 40.5 x 30.5 mm box (its sides between pixel centres): each slice holds
    41 x 31 pixels; with one face missing (an open mesh) the rows left with an
    odd crossing count are decided by the winding number, the same pixels."""
    import trimesh
    box = trimesh.creation.box(extents=(0.0405, 0.0305, 0.05))
    v, f = np.asarray(box.vertices), np.asarray(box.faces)
    z = np.array([-0.02, 0.0, 0.013])
    grid = -0.05 + 0.001 * np.arange(101)
    closed = M.slice_bones(z, {"box": (v, f, np.zeros(len(f), int))}, grid, grid)["box"]
    assert np.all(closed.sum(axis=(1, 2)) == 41 * 31)
    side = np.flatnonzero(np.abs(box.face_normals[:, 0] - 1) < 1e-9)  # the +x face's two triangles
    keep = np.setdiff1d(np.arange(len(f)), side)
    seg = M.section_segments(v, f[keep], 0.0)
    _, odd = M.rasterize(seg, grid, grid)
    assert odd.any()
    opened = M.slice_bones(z, {"box": (v, f[keep], np.zeros(len(keep), int))}, grid,
                           grid)["box"]
    np.testing.assert_array_equal(opened, closed)


def test_closed_bones_keep_their_volume(meshes):
    """Every 5 mm, 1 mm pixels: the closed meshes' voxel volumes match their
    own within 1 % for the long bones (femur 349 cm^3, fibula 56) and 2 % for
    the patella (28 cm^3, 45 mm tall: nine slices, a midpoint rule's error)."""
    import trimesh
    z = np.arange(0.0, 1.1, 0.005) + 0.0025
    picked = {b: meshes[b] for b in ("femur", "patella", "fibula")}
    for bone, img in M.slice_bones(z, picked).items():
        v, f, _ = meshes[bone]
        mesh = trimesh.Trimesh(v, f, process=False)
        assert mesh.is_watertight
        tol = 0.02 if bone == "patella" else 0.01
        assert abs(img.sum() * 1e-9 * 5 / mesh.volume - 1) < tol, bone


def test_muscle_paths(posed):
    paths = M.muscle_paths(*posed)
    assert len(paths) == 40  # MyoLeg's right leg
    sm = paths["semimem_r"]
    assert sm[0, 2] > 0.52 > sm[-1, 2]  # from the pelvis across the knee to the tibia
    gas = paths["gasmed_r"]
    assert gas[0, 2] > 0.52 > gas[-1, 2] and gas[-1, 2] < 0.15  # femur to the heel


def test_bone_overlap_of_myolegs_own_slices_is_whole(meshes):
    """A label volume painted from MyoLeg's own slices (2 mm pixels, the knee
    region) overlaps MyoLeg's bones whole: Dice and volume to 0.5 % (MyoLeg's
    tibia and fibula meshes touch, and a voxel in both is painted once); the
    drawn phantom does not (its tibia is ~2.6 times MyoLeg's: README)."""
    from hybrid.anatomy.phantom import phantom_table
    from hybrid.anatomy.volume import LabelVolume
    table = phantom_table()
    grid = -0.125 + 0.002 * np.arange(126)
    zs = 0.40 + 0.005 * np.arange(40)
    names = [b.name for b in table.bones if b.name in M.BONE_GEOMS]
    sliced = M.slice_bones(zs, {n: meshes[n] for n in names}, grid, grid)
    labels = np.zeros((len(zs), len(grid), len(grid)), np.uint8)
    for b in table.bones:
        if b.name in sliced:
            labels[sliced[b.name] & (labels == 0)] = b.label
    vol = LabelVolume(labels, np.array([0.005, 0.002, 0.002]), np.array([-0.125, -0.125, 0.40]))
    got = M.bone_overlap(vol, table, meshes)
    for bone in ("femur", "tibia", "fibula"):
        ours, theirs = got[bone]["volume_cm3"]
        assert got[bone]["dice"] > 0.995 and abs(ours / theirs - 1) < 0.005, bone


def test_every_phantom_muscle_maps_to_myoleg_and_has_a_volume_target(posed):
    """The 28 muscles' MyoLeg parts exist (the pectineus has none); the
    architecture read from MuJoCo's actuators is Rajagopal's (REFERENCE_DATA:
    semimembranosus F0 2250 N, biceps femoris long head 1329 N) and gives
    V = F0 L_opt / 60 N/cm^2."""
    from hybrid.anatomy.phantom import phantom_table
    table = phantom_table()
    parts = M.muscle_parts(table)
    arch = M.architecture(posed[0])
    assert len(parts) == 28 and parts["pectineus"] == ()
    assert all(p in arch for ps in parts.values() for p in ps)
    assert sum(len(p) for p in parts.values()) == 37  # of MyoLeg's 40 (not: ehl, fhl, piri)
    f0, l0, lt = arch["semimem_r"]
    assert abs(f0 - 2250) < 1 and 0.10 < l0 < 0.14 and lt > 0.2
    assert abs(arch["bflh_r"][0] - 1329) < 1
    v = M.volume_targets(table, posed[0])
    assert "pectineus" not in v and len(v) == 27
    assert v["semimembranosus"] == pytest.approx(f0 * l0 / 6e5)
    assert v["gluteus_maximus"] == pytest.approx(sum(arch[p][0] * arch[p][1] for p in
                                                     ("glmax1_r", "glmax2_r", "glmax3_r")) / 6e5)


def test_the_drawn_phantoms_myoleg_architecture_is_myolegs(posed):
    """The F0, optimal and standing fibre lengths the multi-joint scenes'
    muscles carry are MyoLeg's, computed here from myo-sim's model."""
    from hybrid.anatomy.phantom import MYOLEG_ARCHITECTURE, phantom_table
    got = M.hill_architecture(phantom_table(), *posed)
    for name, want in MYOLEG_ARCHITECTURE.items():
        np.testing.assert_allclose(got[name], want, rtol=2e-3, err_msg=name)


def test_tendon_paths_are_myolegs_sites(posed):
    """The MyoLeg phantom's tendons: the quadriceps' over their patellar sites
    to the tibia, the triceps surae's one site on the calcaneus, the other
    ankle muscles' over their sites on the tibia to the foot; the
    gastrocnemii's heads round the cylinder behind the knee to the femur, the
    rectus femoris' and the three long hamstrings' from their free tops to
    the pelvis, the sartorius' and tensor fasciae latae's to the anterior
    iliac spine and crest; the hamstrings' from their free lower ends
    (BELLIES) over MyoLeg's sites, round its cylinders at the condyles; the
    tensor fasciae latae's iliotibial tract past the lateral condyle to the
    tibia. The knee-crossing paths' points on the knee's far side from the
    belly follow its coupled motions; the ankle muscles' stay fixed."""
    from hybrid.anatomy.phantom import TENDONS, phantom_table
    from hybrid.anatomy.table import TendonWrap
    paths, heads = M.tendon_paths(phantom_table(), *posed)
    assert set(paths) == set(TENDONS) | {n for n, b in M.BELLIES.items() if b[2]}
    hamstrings = ("biceps_femoris_long", "biceps_femoris_short", "semimembranosus",
                  "semitendinosus")
    assert set(heads) == {"gastrocnemius_medial", "gastrocnemius_lateral", "rectus_femoris",
                          "sartorius", "tensor_fasciae_latae", *hamstrings} - {
                              "biceps_femoris_short"}
    for name in ("rectus_femoris", "biceps_femoris_long", "semimembranosus", "semitendinosus"):
        (top,) = heads.pop(name)  # from the free top to the pelvis (AIIS, ischial tuberosity)
        assert top.bone == "hip_bone" and top.motion is None and top.point[2] > 0.85, name
    for name in ("sartorius", "tensor_fasciae_latae"):  # to the ASIS and the iliac crest
        top = heads.pop(name)
        assert top[-1].bone == "hip_bone" and top[-1].point[2] > 0.95, name
        assert all(e.motion is None for e in top), name
    *condyle, gerdy = paths["tensor_fasciae_latae"]  # the iliotibial tract
    assert all(p.bone == "femur" and p.motion is None for p in condyle)
    assert gerdy.bone == "tibia" and gerdy.motion == "knee_tibia" and gerdy.point[2] < 0.5
    for name, head in heads.items():  # round the cylinder behind the knee to the femur
        assert isinstance(head[0], TendonWrap) and head[0].bone == "tibia"
        assert head[0].motion is None  # on the belly's side
        assert head[-1].bone == "femur" and head[-1].point[2] > 0.52
        assert head[-1].motion == M.FEMUR_MOTION
    points = {m: [e for e in p if not isinstance(e, TendonWrap)] for m, p in paths.items()}
    for m in ("tibialis_anterior", "peroneus_longus", "tibialis_posterior"):
        # over the retinaculum or a malleolus (MyoLeg's sites on the tibia) to the foot
        assert points[m][0].bone == "tibia" and points[m][-1].bone == "foot", m
        assert all(p.point[2] < 0.2 and p.motion is None for p in points[m])
    for name in ("vastus_lateralis", "rectus_femoris"):
        *patella, tuberosity = points[name]
        assert len(patella) >= 2 and all(p.bone == "tibia" and p.motion == "knee_patella"
                                         and p.point[2] > 0.5 for p in patella)
        assert tuberosity.motion == "knee_tibia" and tuberosity.point[2] < 0.47
    (soleus,) = points["soleus"]
    assert soleus.bone == "foot" and soleus.point[1] < -0.04  # behind the ankle
    for name in hamstrings:
        assert all(p.bone == "tibia" and p.point[2] < 0.5 and p.motion == "knee_tibia"
                   for p in points[name])
    wraps = {m: [e for e in paths[m] if isinstance(e, TendonWrap)] for m in hamstrings}
    assert not wraps["biceps_femoris_long"]  # MyoLeg's long head wraps nothing
    for name in ("semimembranosus", "semitendinosus"):
        (w,) = wraps[name]  # the condyles' cylinder on the tibia, its side behind
        assert w.bone == "tibia" and 0.03 < w.radius < 0.05 and abs(w.centre[2] - 0.50) < 0.01
        assert w.side[1] < w.centre[1] - 0.03 and w.motion == "knee_tibia"


def test_coupled_motions_put_myolegs_points_on_our_hinge(posed):
    """Turned by the skeleton's hinged knee (``hybrid/data/leg.xml`` in MuJoCo), a
    point of MyoLeg's tibia or patella on its motion lands where MyoLeg's
    coupled knee puts it, and a femur point on ``knee_femur`` sits relative
    to our tibia where MyoLeg's femur sits relative to its tibia: < 0.02 mm
    at angles between the 5-degree samples, over 0-133 deg (MyoLeg's range
    0-120, its polynomials beyond)."""
    import mujoco

    from hybrid.anatomy import load_table
    from hybrid.muscles.motions import MovingPoints
    model, data = posed
    motions = load_table(M.myoleg_phantom_paths()[1]).coupled_motions
    assert set(motions) == {*M.KNEE_MOTIONS, M.FEMUR_MOTION}
    from hybrid import data as package
    leg = mujoco.MjModel.from_xml_path(str(package.path("leg.xml")))
    ld = mujoco.MjData(leg)
    tib = leg.body("tibia").id
    mujoco.mj_kinematics(leg, ld)
    r0, x0 = ld.xmat[tib].reshape(3, 3).copy(), ld.xpos[tib].copy()
    M.standing(model, data)
    origin = data.body(M.KNEE_BODY).xpos.copy()
    knee = np.asarray(M.LANDMARKS["knee"])

    def phantom(x):  # MyoLeg world -> phantom (the standing knee's shift)
        return (x - origin) @ M.ROTATION.T + knee

    bodies = {"knee_tibia": "tibia_r", "knee_patella": "patella_r", M.FEMUR_MOTION: "femur_r"}
    sites = {n: [s for s in range(model.nsite) if model.site_bodyid[s] == model.body(b).id][:8]
             for n, b in bodies.items()}
    rest = {n: phantom(data.site_xpos[s]) for n, s in sites.items()}
    points = {n: MovingPoints([(0, 0, np.radians(motions[n].angles_deg),
                                np.asarray(motions[n].affine))],
                              np.zeros(len(p), int), p, np.tile(x0, (len(p), 1)))
              for n, p in rest.items()}
    mt = model.body(M.KNEE_BODY).id
    rt0 = data.xmat[mt].reshape(3, 3).copy()
    for deg in (0.0, 12.5, 47.5, 88.0, 121.0, 133.0):
        q = np.radians(deg)
        M.set_coupled(model, data, M.KNEE_JOINT, q)
        mujoco.mj_kinematics(model, data)
        ld.qpos[leg.jnt_qposadr[leg.joint("knee").id]] = q
        mujoco.mj_kinematics(leg, ld)
        r = ld.xmat[tib].reshape(3, 3) @ r0.T  # our tibia's turn, and MyoLeg's
        x = ld.xpos[tib]
        rt = M.ROTATION @ data.xmat[mt].reshape(3, 3) @ rt0.T @ M.ROTATION.T
        xt = phantom(data.xpos[mt])
        for n, mp in points.items():
            local = mp.local(np.array([q]))[0]
            want = phantom(data.site_xpos[sites[n]])
            if n == M.FEMUR_MOTION:  # on the femur, which stays: in each tibia's frame
                got = (local + x0 - x) @ r + x0
                want = (want - xt) @ rt + knee
            else:
                got = x + local @ r.T
            np.testing.assert_allclose(got, want, atol=2e-5, err_msg=f"{n} at {deg} deg")
    M.standing(model, data)


def test_landmarks_are_myolegs(posed):
    assert M.landmarks(*posed) == M.LANDMARKS
    assert M.joint_axes(*posed) == M.AXES


@pytest.fixture(scope="module")
def shipped():
    from hybrid.anatomy import load_table, load_volume
    vol, tab = M.myoleg_phantom_paths()
    return load_volume(vol), load_table(tab)


@pytest.mark.slow
def test_the_shipped_myoleg_phantom_is_what_the_generator_makes(shipped):
    """Deterministic, and the committed files are its output (~45 s)."""
    vol, table = M.make_myoleg_phantom()
    np.testing.assert_array_equal(vol.labels, shipped[0].labels)
    np.testing.assert_allclose(vol.origin, shipped[0].origin)
    assert table.to_json() == shipped[1].to_json()  # tendons, architecture, mtu_top too


def test_myoleg_phantom_muscles_are_sized_to_their_targets(shipped, posed):
    """Every muscle MyoLeg has within 15 % of F0 L_opt / 60 N/cm^2 (the
    bound), on MyoLeg's own long bones and patella (Dice > 0.95: pixels peeled
    where a cross-section is not star-shaped, the femur's neck: 0.97); the
    pelvis and the foot lose more to that (Dice 0.81 and 0.69)."""
    vol, table = shipped
    targets = M.volume_targets(table, posed[0])
    voxel = float(np.prod(vol.spacing))
    for t in table.muscles:
        if t.name in targets:
            got = (vol.labels == t.label).sum() * voxel
            assert abs(got / targets[t.name] - 1) < 0.15, t.name
    overlap = M.bone_overlap(vol, table)
    assert all(overlap[b]["dice"] > 0.95 for b in ("femur", "tibia", "fibula", "patella"))
    assert overlap["hip_bone"]["dice"] > 0.75 and overlap["foot"]["dice"] > 0.6


def test_the_knee_scene_runs_on_it():
    from hybrid.scene import load_scene
    from hybrid.solvers import make_simulator
    sim = make_simulator(load_scene("knee_flexion").with_overrides(duration=0.15))
    for _ in range(150):
        sim.step()
    assert np.degrees(sim.angle) > 20  # the hamstrings flex it
    assert sim.sm.muscles.nmuscle == 28


def test_fleshy_origins_leave_the_belly_above_myolegs_origin_out_of_the_mtu(shipped):
    """The vasti and the ankle's muscles ride on their bones above MyoLeg's
    single origin sites: their musculotendon length counts from that site's
    height (``mtu_top``). At rest what it leaves out is the belly's path
    above that height, cut where a segment crosses it (the polyline's own
    geometry here); a rigid motion of the whole leg changes none of it; a
    muscle without one leaves nothing out; the results file's
    ``mtu_length`` is the belly and tendons less it."""
    from hybrid.scene import load_scene
    from hybrid.solvers import make_simulator
    table = shipped[1]
    tops = {t.name: t.mtu_top for t in table.muscles if t.mtu_top is not None}
    assert {"vastus_lateralis", "vastus_medialis", "vastus_intermedius",
            "biceps_femoris_short", "tibialis_anterior"} <= set(tops)
    assert abs(tops["vastus_lateralis"] - 0.739) < 1e-3  # MyoLeg's vaslat_r origin site
    sim = make_simulator(load_scene("knee_flexion").with_overrides(duration=0.01))
    m = sim.sm.muscles
    rest = sim.sm.cell.vert_rest
    out = m.fleshy_origin_lengths(rest)
    node = m.fibres.ring @ rest
    for name, top in tops.items():
        i = m.names.index(name)
        want = 0.0
        for a, b in zip(m.fibres.seg_a[m.fibres.seg_muscle == i],
                        m.fibres.seg_b[m.fibres.seg_muscle == i]):
            pa, pb = node[a], node[b]  # bottom and top of the segment
            if pa[2] >= top:
                want += np.linalg.norm(pb - pa)
            elif pb[2] > top:
                cut = pa + (top - pa[2]) / (pb[2] - pa[2]) * (pb - pa)
                want += np.linalg.norm(pb - cut)
        assert out[i] == pytest.approx(want, abs=1e-12), name
    assert out[m.names.index("vastus_lateralis")] > 0.1  # 13 cm of fleshy origin
    others = [i for i, n in enumerate(m.names) if n not in tops]
    assert np.all(out[others] == 0.0)
    c, s_ = np.cos(0.7), np.sin(0.7)
    turned = rest @ np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]]).T + [0.1, -0.2, 0.3]
    np.testing.assert_allclose(m.fleshy_origin_lengths(turned), out, atol=1e-12)
    sim.step()
    frame = sim.frame()
    length = frame["muscle"]["fibre_length"]
    np.testing.assert_allclose(frame["muscle"]["mtu_length"], length + m.tendon_rest_total
                               - m.fleshy_origin_lengths(sim.state.vert_pos), atol=1e-12)


def test_its_free_ends_need_the_hill_model():
    import dataclasses

    from hybrid.build import assemble
    from hybrid.scene import load_scene
    sc = load_scene("knee_flexion")
    paper = dataclasses.replace(sc, materials=dataclasses.replace(sc.materials,
                                                                  muscle_model="paper"))
    with pytest.raises(ValueError, match="ends free, on its tendon"):
        assemble(paper)


@pytest.mark.slow
def test_its_moment_arms_are_myolegs(tmp_path):
    """The knee swept 0-120 deg and the ankle -40-20 with no activation: the
    excursion moment arms of the hamstrings (their tendons from their
    junctions in the thigh over MyoLeg's sites and condyle cylinders), the
    gastrocnemii and the vasti (their paths' far sides on MyoLeg's coupled
    knee) within 1 cm of MyoLeg's at every angle (measured: 0.94 at most),
    the muscles crossing the ankle within 0.5 cm."""
    from hybrid.report.moment_arms import run_moment_arms, worst_differences
    rows = run_moment_arms("knee_flexion", tmp_path, joints=("knee", "ankle"))
    knee, ankle = worst_differences(rows, "knee"), worst_differences(rows, "ankle")
    for m in ("biceps_femoris_long", "biceps_femoris_short", "semimembranosus",
              "semitendinosus", "gastrocnemius_medial", "gastrocnemius_lateral",
              "vastus_lateralis", "vastus_medialis", "vastus_intermedius"):
        assert knee[m] < 1.0, (m, knee[m])
    assert len(ankle) == 9 and max(ankle.values()) < 0.5, ankle
    assert all(r["hybrid_cm"] > 0 for r in rows if r["joint"] == "knee"
               and r["muscle"].startswith("gastrocnemius_medial"))  # the heads flex the knee


def test_cylinder_wraps_give_myolegs_lengths(posed):
    """Every right-leg MyoLeg muscle path that wraps cylinders, rebuilt as
    :class:`~hybrid.muscles.tendons.Tendons` at each pose (its first site as
    the end node), has MuJoCo's length: the knee 0-120 deg, the hip -30-120
    and the ankle -40-30 (the other joints at 0, the knee's coupled
    coordinates consistent), most of the paths wrapped somewhere."""
    import mujoco

    from hybrid.muscles.tendons import Tendons
    model, data = posed
    checked = wrapped = 0
    for joint, degs in (("knee_angle_r", range(0, 121, 10)), ("hip_flexion_r", range(-30, 121, 15)),
                        ("ankle_angle_r", range(-40, 31, 10))):
        for q in np.radians(degs):
            M.set_coupled(model, data, M.KNEE_JOINT, q if joint == M.KNEE_JOINT else 0.0)
            data.qpos[model.jnt_qposadr[model.joint(joint).id]] = q
            mujoco.mj_forward(model, data)
            for a in range(model.nu):
                name = model.actuator(a).name
                elements = M._elements(model, name)
                if not name.endswith("_r") or any(
                        e[0] == "wrap" and model.geom_type[e[1]] != mujoco.mjtGeom.mjGEOM_CYLINDER
                        for e in elements) or all(e[0] == "site" for e in elements):
                    continue
                sites = [data.site_xpos[e[1]].copy() for e in elements if e[0] == "site"]
                wraps, nvia = [], 0
                for e in elements[1:]:
                    if e[0] == "site":
                        nvia += 1
                    else:
                        g = e[1]
                        wraps.append((0, nvia, 0, data.geom_xpos[g].copy(),
                                      data.geom_xmat[g].reshape(3, 3)[:, 2].copy(),
                                      model.geom_size[g, 0], data.site_xpos[e[2]].copy()))
                td = Tendons([0], [0], [0, nvia], [0] * nvia, np.array(sites[1:]),
                             sites[0][None], 1, wraps)
                t = model.actuator_trnid[a, 0]
                assert td.rest_length[0] == pytest.approx(data.ten_length[t], abs=1e-9), \
                    (joint, np.degrees(q), name)
                checked += 1
                wrapped += int(data.ten_wrapnum[t] > len(sites))
    M.standing(model, data)
    assert checked > 500 and wrapped > 250


@pytest.mark.slow
def test_paths_lengthen_as_their_moment_arms_say():
    """The knee swept passively 0-90 deg: every muscle with a tendon changes
    its path's length (belly and tendons, through the free ends and the
    wrapped cylinders) by minus its excursion arm integrated over the sweep,
    within 1 cm (measured: < 0.16 cm, the medial gastrocnemius 0.67): the
    moment arms the report compares are the paths' own."""
    from hybrid.report.moment_arms import sweep_scene
    from hybrid.solvers import make_simulator
    sim = make_simulator(sweep_scene("knee_flexion", 90.0, ramp_s=0.6))
    m = sim.sm.muscles

    def lengths():
        return m.path_lengths(sim.state.vert_pos, sim.tendon_points()[0])

    l0, theta = lengths(), [sim.angle]
    arms = [sim.frame(False)["muscle"]["excursion_arm"][:, 0]]
    for _ in range(int(round(sim.sm.scene.simulation.duration / sim.dt))):
        sim.step()
        theta.append(sim.angle)
        arms.append(sim.frame(False)["muscle"]["excursion_arm"][:, 0])
    assert np.degrees(theta[-1]) == pytest.approx(90.0, abs=0.5)
    want = -np.trapezoid(np.array(arms), np.array(theta), axis=0)
    got = lengths() - l0
    with_tendon = sorted(set(m.names[i] for i in m.tendons.muscle))
    for name in with_tendon:
        i = m.names.index(name)
        assert abs(got[i] - want[i]) < 0.01, (name, got[i], want[i])
    crossing = [n for n in with_tendon if abs(want[m.names.index(n)]) > 0.02]
    assert len(crossing) == 12  # hamstrings, quadriceps, gastrocnemii, sartorius, gracilis


def test_a_motion_on_a_joint_the_skeleton_lacks_is_refused():
    """The table's coupled motions map to the scene's moving joints (-1 for a
    skeleton joint the scene welds); a joint the skeleton lacks is refused
    naming the motion."""
    import dataclasses

    from hybrid.build import assemble
    from hybrid.build.joints import coupled_motions
    from hybrid.scene import load_scene
    from hybrid.skeleton import BONE_BODY as bone_body
    sm = assemble(load_scene("knee_flexion"))
    table = sm.tissue.table
    bidx = {n: i for i, n in enumerate(sm.body_names)}
    names, motions = coupled_motions(table, sm.body_defs, sm.hinges, bone_body, bidx)
    assert names == list(table.coupled_motions) and {m[1] for m in motions} == {0}
    welded = coupled_motions(table, sm.body_defs, [], bone_body, bidx)[1]
    assert {m[1] for m in welded} == {-1}
    elbow = dataclasses.replace(table.coupled_motions["knee_tibia"], joint="elbow")
    bad = dataclasses.replace(table, coupled_motions={"knee_tibia": elbow})
    with pytest.raises(ValueError, match="coupled_motions knee_tibia: joint 'elbow'"):
        coupled_motions(bad, sm.body_defs, sm.hinges, bone_body, bidx)
