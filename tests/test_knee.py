"""Muscle-driven knee flexion: coupled (MuJoCo) against the pure reference."""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from hybrid.build import assemble
from hybrid.coupling import HybridSimulator
from hybrid.muscles import Activation, Contraction
from hybrid.pure import PureSimulator
from hybrid.results import ResultsWriter, open_file
from hybrid.scene import load_scene, parse_scene
from hybrid.simulation import rotation_about
from hybrid.skeleton import segment


def scene(name, **sim):
    return load_scene(name).with_overrides(**sim)


def replace(sc, section, **kw):
    return dataclasses.replace(sc, **{section: dataclasses.replace(getattr(sc, section), **kw)})


def run_both(sc, steps):
    h, p = HybridSimulator.from_scene(sc), PureSimulator.from_scene(sc)
    for _ in range(steps):
        h.step()
        p.step()
    return h, p


@pytest.mark.parametrize("name, steps", [("single_muscle", 300), ("knee_flexion", 40)])
def test_coupled_equals_pure_reference_at_the_same_dt(name, steps):
    """Both take the same splitting and integrators; MuJoCo's Euler step, its
    composite inertia and gravity differ from the reference's only in the
    order of floating-point operations, so the two agree to round-off (1e-9
    rad, far below any discretization error) while the limit is not touched."""
    h, p = run_both(scene(name), steps)
    assert h.angle > 1e-3  # it moved
    assert abs(h.angle - p.angle) < 1e-9
    th = h.frame(False)["muscle"]["tension"]
    tp = p.frame(False)["muscle"]["tension"]
    np.testing.assert_allclose(th, tp, rtol=1e-7, atol=1e-9)


@pytest.mark.slow
def test_coupled_converges_at_first_order_to_a_fine_reference():
    """Lie splitting and semi-implicit Euler are both first order: halving dt
    halves the difference to a fine reference (pure solver, dt/16)."""
    base = scene("single_muscle")
    duration = 0.2
    ref = PureSimulator.from_scene(base.with_overrides(dt=1 / 64_000, substeps=1))
    for _ in range(int(round(duration * 64_000))):
        ref.step()
    errors = []
    for dt in (1 / 4000, 1 / 8000, 1 / 16000):
        sim = HybridSimulator.from_scene(base.with_overrides(dt=dt, substeps=1))
        for _ in range(int(round(duration / dt))):
            sim.step()
        errors.append(abs(sim.angle - ref.angle))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 0.7) & (orders < 1.4)), (errors, orders)


def test_reported_knee_torque_is_what_mujoco_received():
    sim = HybridSimulator.from_scene(scene("knee_flexion"))
    for _ in range(30):
        sim.step()
        assert sim.last_tissue_torque == pytest.approx(sim.joint_qfrc[0], rel=1e-10, abs=1e-12)
    assert abs(sim.joint_qfrc[0]) > 0.1


def test_muscle_fat_and_constraint_torques_sum_to_what_mujoco_received():
    """Each muscle's knee torque (its cells' forces and its fibre force on the
    distal bones' riding vertices), the fat's and the projected constraints'
    sum to the hinge torque MuJoCo received, to round-off, through the
    flexion (0.35 s, frames every 10 ms); each part is there (not one
    carrying all); and the results file keeps them (test_formats)."""
    from hybrid.coupling import HybridSimulator as H
    sim = H.from_scene(scene("knee_flexion").with_overrides(duration=0.35))
    seen = []
    for i in range(350):
        sim.step()
        if i % 10 == 9:
            fr = sim.frame(with_positions=False)
            knee = fr["joints"]["knee"]
            torque = fr["muscle"]["torque"][:, 0]
            parts = torque.sum() + knee["fat_torque"] + knee["constraint_torque"]
            assert parts == pytest.approx(knee["tissue_torque"], rel=1e-9, abs=1e-9)
            assert knee["tissue_torque"] == pytest.approx(sim.joint_qfrc[0], rel=1e-10, abs=1e-12)
            seen.append((abs(torque).max(), abs(knee["fat_torque"]),
                         abs(knee["constraint_torque"])))
    assert (np.array(seen).max(axis=0) > 0.5).all()  # N m: every part acts at some time


def test_at_rest_without_activation_or_gravity_nothing_moves():
    sc = replace(replace(scene("knee_flexion"), "activation", muscles="none"), "body",
                 gravity=False)
    sim = HybridSimulator.from_scene(sc)
    for _ in range(20):
        sim.step()
    assert abs(sim.angle) < 1e-12
    assert np.abs(sim.state.vert_pos - sim.sm.cell.vert_rest).max() < 1e-10


@pytest.mark.parametrize("cls", [HybridSimulator, PureSimulator])
def test_riding_vertices_stay_on_their_bones(cls):
    sim = cls.from_scene(scene("single_muscle"))
    for _ in range(int(round(0.2 / sim.dt))):
        sim.step()
    assert sim.angle > 0.1
    if cls is HybridSimulator:  # mj_step2 integrated after the poses were read
        import mujoco
        mujoco.mj_kinematics(sim.model, sim.data)
    sm = sim.sm
    kin = sm.cell.kin_vert
    body = sm.vert_body[kin]
    distal = sm.first_joint.distal[body]
    rest = sm.cell.vert_rest[kin]
    r = rotation_about(sm.first_joint.axis, sim.angle)
    expect = np.where(distal[:, None], sm.first_joint.point + (rest - sm.first_joint.point) @ r.T, rest)
    p, _ = sim.riding_vertices()
    np.testing.assert_allclose(p, expect, atol=1e-12)


def test_joint_limit_holds_and_both_solvers_share_the_limit_law():
    """A strong contraction drives the hinge into a 30 degree limit. The soft
    limit (time constant 5 ms) lets it in by a little at impact: we allow 2
    degrees. MuJoCo's constraint and the reference's re-implementation of its
    law agree to 1e-6 rad through the impact."""
    sc = scene("single_muscle", duration=0.4).with_joint("knee", range_deg=(-5.0, 30.0))
    h, p = HybridSimulator.from_scene(sc), PureSimulator.from_scene(sc)
    worst, diff = -np.inf, 0.0
    for _ in range(int(round(0.4 / h.dt))):
        h.step()
        p.step()
        worst = max(worst, h.angle)
        diff = max(diff, abs(h.angle - p.angle))
    assert worst > np.radians(29.0)  # it reached the limit
    assert worst < np.radians(32.0)
    assert diff < 1e-6


def test_contracting_muscle_keeps_its_volume_within_the_stated_bound():
    """Bound: 15 % (measured ~11 % on single_muscle with the default volume
    term; without it the isometric muscle swells by ~25 %)."""
    sim = HybridSimulator.from_scene(scene("single_muscle"))
    v0 = sim.sm.muscles.volumes(sim.state.vert_pos)[0]
    worst = 0.0
    for i in range(500):
        sim.step()
        if i % 20 == 0:
            worst = max(worst, abs(sim.sm.muscles.volumes(sim.state.vert_pos)[0] / v0 - 1))
    assert worst < 0.15


@pytest.mark.slow
def test_scenes_build_only_what_they_need():
    single = assemble(scene("single_muscle"))
    assert "fat" not in set(single.cell_kind)
    sleeve = assemble(scene("fat_sleeve"))
    assert set(sleeve.cell_kind) == {"fat"} and sleeve.muscles.nmuscle == 0
    code = ("import sys; from hybrid.run import run_scene; from hybrid.scene import load_scene; "
            "run_scene(load_scene('single_muscle').with_overrides(duration=0.01), progress=False); "
            "print(any(m.startswith('hybrid.render') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_kinematic_drive_follows_its_profile():
    sc = scene("fat_sleeve", duration=0.3)
    sim = HybridSimulator.from_scene(sc)
    for _ in range(int(round(0.3 / sim.dt))):
        sim.step()
    assert sim.angle == pytest.approx(sim.drive.angle(0.3), abs=1e-12)


@pytest.mark.parametrize("data, message", [
    ({"simulation": {"integrator": "rk4"}}, "integrator must be one of"),
    ({"simulation": {"dtt": 0.1}}, r"\[simulation\]: unknown keys \['dtt'\]"),
    ({"simulation": {"integrator": "implicit", "stiff_substeps": 4}},
     "stiff_substeps > 1 \\(multirate\\) needs integrator = 'symplectic'"),
    ({"simulation": {"backend": "cuda"}}, "backend must be one of 'auto', 'numpy', 'numba'"),
    ({"bogus": {}}, r"unknown section\(s\) \['bogus'\]"),
    ({"anatomy": {"muscles": ["biceps_femoris_long", "nope"]}}, r"unknown muscle\(s\) \['nope'\]"),
    ({"activation": {"muscles": ["gracilis"]}, "anatomy": {"muscles": ["semitendinosus"]}},
     "not in the scene's muscles"),
    ({"anatomy": {"muscle_ends": "pin"}}, r"\[anatomy\] muscle_ends = 'pin' needs muscle_model"),
    ({"materials": {"volume_constraint": "bones"}}, "volume_constraint must be one of"),
    ({"materials": {"volume_iterations": 0}}, "volume_iterations must be"),
])
def test_bad_scene_files_are_clear(data, message):
    with pytest.raises(ValueError, match=message):
        assemble(parse_scene({"name": "t", **data}, "t.toml"))


def test_unknown_scene_name():
    with pytest.raises(ValueError, match="unknown scene 'nope'.*knee_flexion"):
        load_scene("nope")


def test_explicit_step_past_the_limit_is_refused_at_build():
    with pytest.raises(ValueError, match="past what the symplectic integrator can hold"):
        assemble_check(scene("knee_flexion_paper_model", substeps=1, stiff_substeps=1))
    with pytest.raises(ValueError, match="forward Euler is unstable"):
        assemble_check(replace(scene("paper_parameters", integrator="paper"), "materials",
                               damping=0.0))


@pytest.mark.slow
def test_multirate_step_past_either_part_is_refused_at_build():
    with pytest.raises(ValueError, match=r"stiff part \(154 cells, 2 stiff substeps\)"):
        HybridSimulator.from_scene(scene("knee_flexion_paper_model", stiff_substeps=2))
    # a longer step moves more cells into the stiff part (those past it on their own)
    sim = HybridSimulator.from_scene(scene("knee_flexion_paper_model", dt=0.004, stiff_substeps=40))
    w_soft, w_stiff = sim.integrator.frequencies()
    assert sim.integrator.stiff.sum() > 154 and w_soft * 0.004 < 2 and w_stiff * 1e-4 < 2


@pytest.mark.slow
def test_multirate_knee_follows_the_uniformly_substepped_knee():
    """Subcycling only the 58 hamstring cells (the paper-model scene) against
    subcycling all cells: both are first-order schemes at dt = 1 ms, the
    multirate one adds only the O(dt) error of holding the soft forces over a
    step; over the first 0.3 s (0 to ~50 deg) they agree within 0.5 deg."""
    steps = 300
    a = HybridSimulator.from_scene(scene("knee_flexion_paper_model"))
    b = HybridSimulator.from_scene(scene("knee_flexion_paper_model", substeps=6, stiff_substeps=1))
    assert a.integrator.stiff.sum() == 154  # the 58 hamstring cells and their ring
    for _ in range(steps):
        a.step()
        b.step()
    assert np.degrees(a.angle) > 30
    assert abs(np.degrees(a.angle - b.angle)) < 0.5
    ta, tb = (s.frame(False)["muscle"]["tension"] for s in (a, b))
    assert np.abs(ta - tb).max() < 0.05 * ta.max()


@pytest.mark.slow
def test_numpy_and_numba_backends_run_the_same_knee():
    from hybrid.elastic.kernels import available
    if not available():
        pytest.skip("numba is not installed")
    sims = [HybridSimulator.from_scene(scene("knee_flexion", backend=b))
            for b in ("numpy", "numba")]
    for _ in range(60):
        for s in sims:
            s.step()
    assert sims[0].integrator.backend == "numpy" and sims[1].integrator.backend == "numba"
    assert abs(sims[0].angle - sims[1].angle) < 1e-9
    np.testing.assert_allclose(sims[1].state.vert_pos, sims[0].state.vert_pos, rtol=0,
                               atol=1e-10)


def assemble_check(sc):
    from hybrid.build import check_time_step
    check_time_step(assemble(sc))


def test_results_file_streams_and_survives_an_error(tmp_path):
    sim = HybridSimulator.from_scene(scene("single_muscle"))
    w = ResultsWriter(tmp_path / "r.h5", sim)
    for _ in range(3):
        sim.step()
        w.append(sim.frame())
    w.close(0.1, sim.steps, error="stopped on purpose")
    with open_file(tmp_path / "r.h5") as f:
        assert f["time"].shape == (3,) and f["tissue/vert_pos"].shape[0] == 3
        assert not f.attrs["complete"] and "purpose" in f.attrs["error"]
        assert f["muscles/muscle/tension"].shape == (3,)
        assert f["joints/knee/angle"][-1] == pytest.approx(sim.angle)


def test_contraction_schedule_is_closed_form():
    act = Activation(start=0.1, ramp=0.05, hold=0.2, release=0.1)
    con = Contraction(c=0.998, period=1e-3, floor=0.7)
    assert con.factor(act, 0.05) == 1.0
    # A(t) at 0.2 s: 0.025 (ramp) + 0.05 (hold so far)
    assert con.factor(act, 0.2) == pytest.approx(0.998 ** 75)
    assert con.factor(act, 0.34) == pytest.approx(0.7)  # 0.998^215 = 0.65: the floor
    assert con.factor(act, 0.4) == pytest.approx(1 - 0.3 * 0.5)  # halfway through release
    assert con.factor(act, 1.0) == 1.0


def test_de_leva_thigh_inertia_matches_reference_data():
    thigh = segment("thigh", (0, 0, 0.4222), (0, 0, 0), body_mass=75.0)
    assert thigh.mass == pytest.approx(0.1416 * 75)
    sag = thigh.inertia[0, 0]  # about the medial-lateral axis through the CoM
    assert sag == pytest.approx(0.205, rel=0.02)  # REFERENCE_DATA: ~0.205 kg m^2


def test_shipped_mjcf_model_loads_and_matches_the_scene():
    import mujoco
    from hybrid import data
    path = data.path("leg.xml")
    m = mujoco.MjModel.from_xml_path(str(path))
    assert [m.joint(i).name for i in range(m.njnt)] == ["hip", "knee", "ankle"]
    # the file stores 6 significant digits
    np.testing.assert_allclose(m.jnt_range[m.joint("knee").id], np.radians([-5.0, 135.0]),
                               atol=1e-5)
    sm = assemble(scene("knee_flexion"))
    tibia = next(d for d in sm.body_defs if d.name == "tibia")
    assert m.body("tibia").mass[0] == pytest.approx(tibia.inertia.mass, rel=1e-5)
    # a hinge about -x through the knee centre: flexion moves the foot backwards
    d = mujoco.MjData(m)
    d.qpos[m.joint("knee").qposadr[0]] = np.radians(90)
    mujoco.mj_kinematics(m, d)
    assert d.xpos[m.body("foot").id][1] < -0.3


def test_runs_are_deterministic_bit_for_bit(tmp_path):
    from hybrid.run import run_scene
    import h5py
    sc = scene("single_muscle", duration=0.05)
    for name in ("a", "b"):
        run_scene(sc, out=tmp_path / f"{name}.h5", progress=False)
    with h5py.File(tmp_path / "a.h5") as a, h5py.File(tmp_path / "b.h5") as b:
        for key in ("tissue/vert_pos", "joints/knee/angle", "muscles/muscle/tension"):
            assert np.array_equal(a[key][()], b[key][()])


@pytest.mark.slow
def test_multirate_knee_is_deterministic_bit_for_bit():
    runs = []
    for _ in range(2):
        sim = HybridSimulator.from_scene(scene("knee_flexion_paper_model"))
        for _ in range(50):
            sim.step()
        runs.append((sim.state.vert_pos.copy(), sim.angle, sim.state.anchor_force.copy()))
    assert np.array_equal(runs[0][0], runs[1][0]) and runs[0][1] == runs[1][1]
    assert np.array_equal(runs[0][2], runs[1][2])


@pytest.mark.slow
def test_default_scene_flexes_past_90_degrees_within_a_second_and_holds():
    """The paper's experiment, as shipped (Hill-type hamstrings, symplectic,
    dt 1 ms): the knee passes 90 deg at ~0.2 s, swings on to the 135 deg
    end stop (its soft limit holds it) and settles to ~85 deg, where the
    hamstrings, shortened past their force-length range, hold it against
    gravity."""
    sim = HybridSimulator.from_scene(scene("knee_flexion"))
    crossed, peak = None, 0.0
    for _ in range(1200):
        sim.step()
        deg = np.degrees(sim.angle)
        peak = max(peak, deg)
        if crossed is None and deg >= 90:
            crossed = sim.time
    assert crossed is not None and crossed < 0.6
    assert peak < 135 + 2  # the soft limit's allowance
    assert 80 < np.degrees(sim.angle) < 110


@pytest.mark.slow
def test_multirate_knee_at_2_ms_runs_the_whole_scene():
    """Regression: with a stiff-cell threshold of 2 an adductor cell sat at 1.97
    of its limit in the soft part and the run diverged at 0.47 s (large
    flexion); the threshold's margin (1.5) moves it to the stiff part."""
    sim = HybridSimulator.from_scene(scene("knee_flexion_paper_model", dt=2e-3, stiff_substeps=12))
    for _ in range(750):  # 1.5 s
        sim.step()
    assert 80 < np.degrees(sim.angle) < 110


@pytest.mark.slow
def test_fat_volume_term_keeps_the_fat_from_inverting():
    """Flexing to the end stop (0.5 s), the fat with no volume term has cells
    turned inside out (J <= 0); with fat_volume_ratio = 10 none, and the
    smallest fat volume ratio stays positive."""
    import dataclasses
    sc = load_scene("knee_flexion_paper_model")
    worst = {}
    for ratio in (0.0, 10.0):
        s = dataclasses.replace(sc, materials=dataclasses.replace(sc.materials,
                                                                  fat_volume_ratio=ratio))
        sim = HybridSimulator.from_scene(s.with_overrides(duration=0.5))
        cm = sim.sm.cell
        fat = np.flatnonzero(sim.sm.cell_kind == "fat")
        assert (cm.cell_kvol[fat] > 0).all() == (ratio > 0)
        v0 = cm.volumes(cm.vert_rest)[fat]
        jmin = np.inf
        for i in range(500):
            sim.step()
            if i % 10 == 9:
                jmin = min(jmin, (cm.volumes(sim.state.vert_pos)[fat] / v0).min())
        assert np.degrees(sim.angle) > 110
        worst[ratio] = jmin
    assert worst[0.0] < 0.0 < worst[10.0]


def test_attachment_forces_and_the_insertion_line_of_action():
    """The pins' forces on the bones per muscle end, and the insertion force's
    moment arm about the knee axis, recomputed here from the pins' loads;
    zero where the ends are not pinned."""
    from hybrid.elastic.geometry import cross_rows
    from hybrid.report.isometric import hold_scene
    sim = HybridSimulator.from_scene(hold_scene("knee_flexion_paper_model", 30.0, 0.2, 0.1))
    for _ in range(300):
        sim.step()
    fr = sim.frame(with_positions=False)["muscle"]
    pins, m = sim.sm.pins, sim.sm.muscles
    f, p = sim.last_pin_force, sim.last_pin_point
    axis = sim.distal_rotation() @ sim.sm.first_joint.axis
    for i in m.active:
        (o,) = np.flatnonzero((pins.muscle == i) & (pins.end == pins.ORIGIN))
        (n,) = np.flatnonzero((pins.muscle == i) & (pins.end == pins.INSERTION))
        assert fr["force_at_origin"][i] == pytest.approx(np.linalg.norm(f[o]), rel=1e-12)
        assert fr["force_at_insertion"][i] == pytest.approx(np.linalg.norm(f[n]), rel=1e-12)
        moment = cross_rows(p[n:n + 1] - sim.sm.first_joint.point, f[n:n + 1])[0] @ axis
        arm = fr["insertion_arm"][i, 0]
        assert arm * fr["force_at_insertion"][i] == pytest.approx(moment, rel=1e-9)
        assert fr["force_at_origin"][i] > 50 and 0.01 < arm < 0.08
    rigid = replace(replace(load_scene("single_muscle").with_overrides(duration=0.01), "anatomy",
                            muscle_ends="rigid"), "materials", muscle_model="paper")
    sim = HybridSimulator.from_scene(rigid)
    sim.step()
    fr = sim.frame(with_positions=False)["muscle"]
    assert not fr["force_at_origin"].any() and not fr["insertion_arm"].any()


def test_stepping_holds_no_more_memory_as_it_goes():
    """No step keeps what it allocates (a history appended to, a cache that
    grows): over 1,000 steps of the knee after warm-up the memory Python
    traces grows by less than 16 KB (the step's arrays are replaced, not
    kept; tracemalloc's own snapshots are a few hundred bytes)."""
    import gc
    import tracemalloc
    sim = HybridSimulator(assemble(load_scene("knee_flexion")))
    for _ in range(50):
        sim.step()
    tracemalloc.start()
    try:
        for _ in range(200):
            sim.step()
        gc.collect()
        before = tracemalloc.get_traced_memory()[0]
        for _ in range(1000):
            sim.step()
        gc.collect()
        growth = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert growth < 16 * 1024, growth
