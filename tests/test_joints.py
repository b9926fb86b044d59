"""Several joints: scenes that name them, the pure reference's tree of hinges
against MuJoCo, the multi-joint scenes' behaviour, per-joint results."""

import dataclasses

import h5py
import mujoco
import numpy as np
import pytest

from hybrid.coupling import HybridSimulator
from hybrid.pure import PureSimulator
from hybrid.results import open_results
from hybrid.rules import InvalidValue
from hybrid.run import run_scene
from hybrid.scene import load_scene, parse_scene


def leg_scene(joints: dict, **body):
    """A light leg (one muscle, no fat) moving ``joints``."""
    return parse_scene({"name": "legs", "anatomy": {"muscles": ["soleus"], "fat": False},
                        "body": body, "joints": joints, "simulation": {"duration": 0.01}})


def test_scene_joints_are_checked():
    sc = leg_scene({"ankle": {"damping": 0.5}, "hip": {"range_deg": [-10.0, 90.0]}})
    names = [n for n, _ in sc.moving_joints()]
    assert names == ["hip", "ankle"]  # the skeleton's order, parents first
    assert dict(sc.moving_joints())["ankle"].range_deg == (-50.0, 30.0)  # the default
    bad = [({"elbow": {}}, "[joints.elbow] names no joint of the phantom anatomy"),
           ({"knee": {"initial_deg": 150.0}}, "[joints.knee] initial_deg = 150 is outside"),
           ({"knee": {"drive": "kinematic"}, "ankle": {}}, "mixes kinematic and dynamic"),
           ({"knee": {"dampin": 1.0}}, "dampin")]
    for joints, message in bad:
        with pytest.raises(InvalidValue, match=message.replace("[", r"\[").replace("]", r"\]")):
            leg_scene(joints)
    for key, setting in (("knee_damping", "damping"), ("initial_hip_deg", "initial_deg"),
                         ("ankle_range_deg", "range_deg")):
        joint = key.replace("initial_", "").split("_")[0]
        with pytest.raises(InvalidValue, match=rf"\[body\] {key} is a joint's setting: give it "
                                               rf"as {setting} in \[joints.{joint}\]"):
            leg_scene({"knee": {}}, **{key: 1.0})
    with pytest.raises(InvalidValue, match=r"\[body\] drive_deg .* in \[joints.knee\]"):
        leg_scene({}, drive_deg=[[0.0, 0.0]])  # no joint in the key: the anatomy's main one
    with pytest.raises(InvalidValue, match="gravity_direction"):
        leg_scene({"knee": {}}, gravity_direction=[0.0, 0.0, 0.0])


def test_tree_dynamics_equal_mujocos():
    """The pure reference's own mass matrix, bias (velocity products and
    gravity) and soft limit forces of the hip-knee-ankle chain against
    MuJoCo's (``mj_fullM``, ``qfrc_bias``, ``qfrc_constraint``) at random
    states, two limits violated at once among them."""
    sc = leg_scene({"hip": {}, "knee": {"damping": 2.0}, "ankle": {}})
    h, p = HybridSimulator.from_scene(sc), PureSimulator.from_scene(sc)
    m, d = h.model, h.data
    rng = np.random.default_rng(3)
    full = np.zeros((m.nv, m.nv))
    for trial in range(6):
        q = rng.uniform(-0.4, 1.2, 3)
        if trial >= 4:  # hip and ankle past their limits
            q[[0, 2]] = [2.2, -0.95] if trial == 4 else [-0.6, 0.6]
        qd = rng.uniform(-5, 5, 3)
        h.set_joint_state(q, qd)
        p.set_joint_state(q, qd)
        mujoco.mj_fullM(m, d, full)
        poses = p.body_poses()
        mm = p.mass_matrix(poses)
        np.testing.assert_allclose(mm, full[np.ix_(h.dof_adr, h.dof_adr)], rtol=1e-9, atol=1e-12)
        bias = p.bias(poses)
        np.testing.assert_allclose(bias, d.qfrc_bias[h.dof_adr], rtol=1e-9, atol=1e-10)
        tau = -bias - np.array([j.damping for j in p.sm.hinges]) * qd
        minv = np.linalg.inv(mm)
        fc = p.limit_forces(minv @ tau, minv)
        np.testing.assert_allclose(fc, d.qfrc_constraint[h.dof_adr], rtol=1e-7, atol=1e-8)
        if trial >= 4:
            assert (fc != 0).sum() == 2
    np.testing.assert_allclose(p.invweight0, m.dof_invweight0[h.dof_adr], rtol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("name, steps", [("plantarflexion", 60), ("leg_swing", 100)])
def test_several_free_joints_coupled_equals_pure(name, steps):
    """Knee and ankle free (plantarflexion), hip, knee and ankle free
    (leg_swing, the condyle cylinder moving with the femur): MuJoCo's chain
    and the reference's agree to round-off, joint by joint (measured: 1e-16
    rad; 1e-8 allowed, far below any discretization error)."""
    sc = load_scene(name).with_overrides(duration=steps * 1e-3)
    h, p = HybridSimulator.from_scene(sc), PureSimulator.from_scene(sc)
    for _ in range(int(round(sc.simulation.duration / sc.simulation.dt))):
        h.step()
        p.step()
    assert (np.abs(h.angles) > 1e-3).all()  # every joint moved
    np.testing.assert_allclose(h.angles, p.angles, rtol=0, atol=1e-8)
    np.testing.assert_allclose(h.velocities, p.velocities, rtol=0, atol=1e-6)
    np.testing.assert_allclose(h.last_tissue_torques, h.joint_qfrc, rtol=1e-10, atol=1e-10)


def test_plantarflexion_scene():
    """The ankle plantarflexes; the gastrocnemii, crossing the knee, flex it
    (their knee torque positive) and the soleus, not crossing it, has no knee
    excursion arm; every joint's torque parts sum to what MuJoCo received."""
    sim = HybridSimulator.from_scene(load_scene("plantarflexion").with_overrides(duration=0.3))
    names = sim.sm.muscles.names
    gm, sol = names.index("gastrocnemius_medial"), names.index("soleus")
    knee_torque = []
    for i in range(300):
        sim.step()
        if i % 20 == 19:
            fr = sim.frame(with_positions=False)
            m = fr["muscle"]
            knee_torque.append(m["torque"][gm, 0])
            assert m["excursion_arm"][sol, 0] == 0.0
            assert m["excursion_arm"][sol, 1] < -0.03  # plantarflexor: 3-6 cm
            for j, name in enumerate(sim.joint_names):
                assert abs(fr["joints"][name]["unattributed_torque"]) < 1e-9
                assert fr["joints"][name]["tissue_torque"] == pytest.approx(
                    sim.joint_qfrc[j], rel=1e-10, abs=1e-10)
    assert np.degrees(sim.angles[1]) < -30.0
    assert max(knee_torque) > 1.0


def test_settling_too_fast_is_a_clear_error():
    from hybrid.elastic import DivergenceError
    with pytest.raises(DivergenceError, match=r"while settling the joints .* Lengthen "
                                              r"\[simulation\] settle \(now 0.02 s\)"):
        HybridSimulator.from_scene(load_scene("knee_extension").with_overrides(settle=0.02))


def test_knee_extension_scene():
    """Seated with the knee settled at 90 deg, the quadriceps extend it
    against gravity through their tendons."""
    sim = HybridSimulator.from_scene(load_scene("knee_extension").with_overrides(duration=0.3))
    assert sim.time == 0.0 and sim.angle == pytest.approx(np.radians(90.0), abs=1e-12)
    assert sim.velocity == 0.0
    names = sim.sm.muscles.names
    vl = names.index("vastus_lateralis")
    seen = []
    fat = sim.sm.cell_kind == "fat"
    worst = np.zeros(2)  # muscle cells', fat cells' largest volume change
    for i in range(300):
        sim.step()
        j = np.abs(sim.sm.cell.volumes(sim.state.vert_pos) / sim.sm.cell.cell_volume - 1)
        worst = np.maximum(worst, (j[~fat].max(), j[fat].max()))
        if i % 25 == 24:
            m = sim.frame(with_positions=False)["muscle"]
            seen.append((m["torque"][vl, 0], m["excursion_arm"][vl, 0], m["tension"][vl]))
    assert np.degrees(sim.angle) < 20.0
    # held at the stop by ~2.5 kN of quadriceps: every cell keeps its volume
    # (muscle within 3 %, fat within 5 %: the knee's bounds)
    assert worst[0] < 0.03 and worst[1] < 0.05, worst
    torque, arm, tension = np.array(seen).T
    assert (torque < 0).all() and (arm < -0.02).all()  # extending, 2-6 cm
    np.testing.assert_allclose(torque, arm * tension, rtol=0.15)


def test_results_per_joint_and_older_files_read(tmp_path):
    out = tmp_path / "pf.h5"
    run_scene(load_scene("plantarflexion").with_overrides(duration=0.02), out=out,
              progress=False)
    run = open_results(out)
    assert set(run.joints) == {"knee", "ankle"} and run.attrs["schema_version"] == 5
    assert "torque/ankle" in run.muscles and "excursion_arm/knee" in run.muscles
    assert run.joint_opensim_names["ankle"] == "ankle_angle_r"
    soleus = run.muscle("soleus")
    assert soleus["torque/ankle"][-1] < 0 and soleus.units["torque/ankle"] == "N m"
    # the same file laid out as version 4 (the knee alone, flat per-muscle series)
    old = tmp_path / "v4.h5"
    with h5py.File(out, "r") as src, h5py.File(old, "w") as dst:
        for k, v in src.attrs.items():
            dst.attrs[k] = v
        dst.attrs["schema_version"] = 4
        for name in ("time", "tissue", "bodies", "bones"):
            src.copy(name, dst)
        src.copy("joints/knee", dst, "joints/knee")
        for m in src["muscles"]:
            g = dst.create_group(f"muscles/{m}")
            g.attrs.update(dict(src[f"muscles/{m}"].attrs))
            for q, item in src[f"muscles/{m}"].items():
                if isinstance(item, h5py.Dataset):
                    g[q] = item[()]
                else:
                    g["knee_torque" if q == "torque" else q] = item["knee"][()]
    v4 = open_results(old)
    assert list(v4.joints) == ["knee"]
    np.testing.assert_array_equal(v4.muscles["torque/knee"]["gastrocnemius_medial"],
                                  run.muscles["torque/knee"]["gastrocnemius_medial"])


@pytest.mark.slow
def test_co_contraction_stiffness_rises_with_activation(tmp_path):
    """The pair holds the knee near 45 deg, and the pulse deflects it less
    when both are excited more (hybrid report stiffness)."""
    from hybrid.report.stiffness import run_stiffness
    rows = run_stiffness("co_contraction", tmp_path, levels=(0.5, 2.0), progress=False)
    low, high = rows
    assert abs(high["angle_before_deg"] - 45.0) < 5.0
    assert 0 < high["deflection_deg"] < low["deflection_deg"]
    assert high["stiffness_nm_per_rad"] > 1.5 * low["stiffness_nm_per_rad"] > 0
    assert "stiffness (N m/rad)" in (tmp_path / "stiffness.md").read_text()


def test_leg_swing_scene():
    """The kick: the hip flexes, the knee is held straight meanwhile, then the
    brake turns the hip back; all three joints move, nothing diverges."""
    sim = HybridSimulator.from_scene(load_scene("leg_swing").with_overrides(duration=0.45))
    hip, knee, ankle = [], [], []
    for _ in range(int(round(0.45 / sim.dt))):
        sim.step()
        q = np.degrees(sim.angles)
        hip.append(q[0]), knee.append(q[1]), ankle.append(q[2])
        if 0.15 < sim.time < 0.35:
            assert q[1] < 5.0  # straight
    assert sim.joint_names == ["hip", "knee", "ankle"]
    peak = int(np.argmax(hip))
    assert hip[peak] > 25.0 and 0.2 < (peak + 1) * sim.dt < 0.4
    assert hip[-1] < hip[peak] - 5.0  # braked and turned back
    assert np.ptp(ankle) > 5.0


@pytest.mark.slow
def test_an_external_torque_acts_alike_in_both_solvers():
    sc = load_scene("co_contraction").with_overrides(duration=0.05)
    (name, knee), = sc.joints
    sc = dataclasses.replace(sc, joints=((name, dataclasses.replace(
        knee, torque=((0.0, 20.0), (1.0, 20.0)))),))
    h, p = HybridSimulator.from_scene(sc), PureSimulator.from_scene(sc)
    q0 = h.angle
    for _ in range(50):
        h.step()
        p.step()
    assert h.frame(False)["joints"]["knee"]["external_torque"] == 20.0
    assert h.angle - q0 > 0.01  # pushed into flexion
    assert abs(h.angle - p.angle) < 1e-8
