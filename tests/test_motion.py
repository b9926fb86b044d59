"""Recorded kinematics as the drive (hybrid.motion, --motion, [motion])."""

import subprocess
import sys

import numpy as np
import pytest

from hybrid.rules import InvalidValue
from hybrid.scene import load_scene, parse_scene
from hybrid.solvers import make_simulator

T = np.arange(0.0, 0.3001, 0.01)


def knee_deg(t):
    return 40.0 + 30.0 * np.sin(2 * np.pi * 2 * t)


def hip_deg(t):
    return 10.0 * np.sin(2 * np.pi * t)


def write_mot(path, columns: dict, degrees=True, time=T):
    """An OpenSim Storage file of ``columns`` (name -> values) over ``time``."""
    lines = ["Coordinates", "version=1", f"nRows={len(time)}", f"nColumns={len(columns) + 1}",
             f"inDegrees={'yes' if degrees else 'no'}", "endheader",
             "\t".join(["time", *columns])]
    lines += ["\t".join(f"{v:.10f}" for v in row)
              for row in zip(time, *columns.values())]
    path.write_text("\n".join(lines) + "\n")
    return path


def sine_file(tmp_path, **kw):
    return write_mot(tmp_path / "sine.mot", {"hip_flexion_r": hip_deg(T),
                                             "knee_angle_r": knee_deg(T),
                                             "pelvis_tx": 0.5 * T}, **kw)


def follow(scene):
    """The simulator's angles and velocities (deg, deg/s) after each step."""
    sim = make_simulator(scene)
    t, q, qd = [], [], []
    for _ in range(int(round(scene.simulation.duration / sim.dt))):
        sim.step()
        t.append(sim.time)
        q.append(np.degrees(sim.angles))
        qd.append(np.degrees(sim.velocities))
    return sim, np.array(t), np.array(q), np.array(qd)


def test_a_recorded_motion_is_followed_with_its_splines_velocities(tmp_path):
    sc = load_scene("single_muscle").with_motion(sine_file(tmp_path))
    assert sc.simulation.duration == pytest.approx(0.3)  # the file's time range
    sim, t, q, qd = follow(sc)
    assert sim.joint_names == ["knee"] and sim.kinematic  # the one hinge the anatomy has
    np.testing.assert_allclose(q[:, 0], knee_deg(t), atol=1e-3)
    inside = t < T[-1] - 1e-9  # past the last sample the angle is held
    np.testing.assert_allclose(qd[inside, 0], (30.0 * 4 * np.pi * np.cos(4 * np.pi * t))[inside],
                               atol=0.5)  # deg/s of a 377 deg/s amplitude: the spline's ends
    # the leg: every joint the file names moves, in the skeleton's order
    leg = load_scene("knee_flexion").with_motion(sine_file(tmp_path)).with_overrides(
        duration=0.05)
    assert [n for n, _ in leg.moving_joints()] == ["hip", "knee"]
    assert dict(leg.moving_joints())["knee"].initial_deg == pytest.approx(40.0)


def test_units_and_conventions(tmp_path):
    base = load_scene("single_muscle")
    deg = base.with_motion(sine_file(tmp_path)).motion_angles()["knee"]
    rad = write_mot(tmp_path / "rad.mot", {"knee_angle_r": np.radians(knee_deg(T))},
                    degrees=False)
    np.testing.assert_allclose(base.with_motion(rad).motion_angles()["knee"], deg, rtol=0,
                               atol=1e-10)  # the file's ten decimals
    csv = tmp_path / "m.csv"  # a CSV is in degrees
    csv.write_text("time,knee_angle_r\n" + "".join(f"{a},{b}\n" for a, b in
                                                     zip(T, knee_deg(T))))
    np.testing.assert_allclose(base.with_motion(csv).motion_angles()["knee"], deg, rtol=0,
                               atol=1e-11)  # the .mot's ten decimals of a degree
    neg = write_mot(tmp_path / "g.mot", {"knee_angle_r": -knee_deg(T)})  # gait2392: flexion < 0
    np.testing.assert_allclose(base.with_motion(neg, "gait2392").motion_angles()["knee"], deg,
                               rtol=1e-12)
    with pytest.raises(ValueError, match=r"knee_angle_r = -40.000 deg at 0 s is outside "
                                         r"the knee's range \[-5, 135\].*limit -5.*convention"):
        base.with_motion(neg)  # read as Rajagopal's: refused at the first bad sample


def test_bad_motions_are_refused_in_one_line(tmp_path):
    base = load_scene("single_muscle")
    only_pelvis = write_mot(tmp_path / "p.mot", {"pelvis_tx": T})
    with pytest.raises(ValueError, match="no column names a coordinate of this anatomy's joints "
                                         r"\(knee_angle_r\); its columns: pelvis_tx"):
        base.with_motion(only_pelvis)
    back = write_mot(tmp_path / "b.mot", {"knee_angle_r": knee_deg(T)},
                     time=np.array([0.0, 0.1, 0.1, *T[3:]]))
    with pytest.raises(ValueError, match=r"times must increase; row 3 \(0.1 s\)"):
        base.with_motion(back)
    nan = sine_file(tmp_path)
    nan.write_text(nan.read_text().replace("40.0000000000", "nan", 1))
    with pytest.raises(ValueError, match="knee_angle_r is not finite"):
        base.with_motion(nan)
    with pytest.raises(ValueError, match="does not exist"):
        base.with_motion(tmp_path / "none.mot")
    hip_only = write_mot(tmp_path / "h.mot", {"hip_flexion_r": hip_deg(T)})
    with pytest.raises(InvalidValue, match=r"the motion drives hip kinematically, and "
                                           r"\[joints.knee\] is dynamic"):
        load_scene("co_contraction").with_motion(hip_only)


def test_a_scene_file_names_its_motion_relative_to_itself(tmp_path):
    sine_file(tmp_path)
    data = {"name": "walks", "anatomy": {"source": "phantom", "muscles": ["semitendinosus"],
                                         "fat": False},
            "motion": {"file": "sine.mot"}}
    sc = parse_scene(data, str(tmp_path / "w.toml"), base_dir=tmp_path)
    assert sc.simulation.duration == pytest.approx(0.3) and sc.motion.file.endswith("sine.mot")
    data["simulation"] = {"duration": 0.1}  # given: kept
    assert parse_scene(data, "w.toml", base_dir=tmp_path).simulation.duration == 0.1
    data["motion"] = {"file": "missing.mot"}
    with pytest.raises(InvalidValue, match=r"w.toml: .*missing.mot does not exist"):
        parse_scene(data, "w.toml", base_dir=tmp_path)
    data["motion"] = {"file": "sine.mot", "convention": "opensim"}
    with pytest.raises(InvalidValue, match="convention must be one of 'rajagopal', 'gait2392'"):
        parse_scene(data, "w.toml", base_dir=tmp_path)


def test_the_command_line_takes_a_motion(tmp_path):
    def cli(*args):
        return subprocess.run([sys.executable, "-m", "hybrid", "simulate", "single_muscle",
                               "--quiet", *args], capture_output=True, text=True, timeout=300)
    path = sine_file(tmp_path)
    r = cli("--motion", str(path), "--duration", "0.02")
    assert r.returncode == 0, r.stderr
    assert "0.020 s simulated" in r.stdout
    r = cli("--motion-convention", "gait2392")
    assert r.returncode == 2 and "--motion-convention needs --motion FILE" in r.stderr
    r = cli("--motion", str(path), "--out", str(path))
    assert r.returncode == 2 and "is the --motion being read" in r.stderr


def write_controls(path, columns: dict, time=T):
    lines = ["controls", "version=1", f"nRows={len(time)}", f"nColumns={len(columns) + 1}",
             "inDegrees=no", "endheader", "\t".join(["time", *columns])]
    lines += ["\t".join(f"{v:.10f}" for v in row) for row in zip(time, *columns.values())]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_controls_by_the_fields_names(tmp_path):
    """Gait10dof18musc's lumped names drive each of their muscles, gait2392's
    split muscles drive ours with their mean; reserves, residuals and the
    left leg are left out with one line; a name we cannot map is refused."""
    from hybrid.build import assemble
    u = 0.2 + 0.3 * T
    path = write_controls(tmp_path / "c.sto", {
        "hamstrings_r": u, "vasti_r": 0.5 * u, "glut_max1_r": u, "glut_max2_r": 0.5 * u,
        "hamstrings_l": u, "FX": 100 * u, "knee_angle_r_reserve": u, "quad_fem_r": u})
    import logging

    from hybrid.progress import log
    notes = []  # the package's logger (the command line may have stopped its propagation)

    class Keep(logging.Handler):
        def emit(self, record):
            notes.append(record.getMessage())
    keep = Keep(logging.WARNING)
    log.addHandler(keep)
    try:
        ex = assemble(load_scene("knee_flexion").with_excitations(path)).muscles.excitations
    finally:
        log.removeHandler(keep)
    got = dict(zip(ex.names, ex.values.T))
    tol = dict(rtol=0, atol=1e-10)  # the file's ten decimals
    for m in ("semimembranosus", "semitendinosus", "biceps_femoris_long"):
        np.testing.assert_allclose(got[m], u, **tol)
    for m in ("vastus_lateralis", "vastus_medialis", "vastus_intermedius"):
        np.testing.assert_allclose(got[m], 0.5 * u, **tol)
    np.testing.assert_allclose(got["gluteus_maximus"], 0.75 * u, **tol)
    assert len(got) == 7
    note, = [n for n in notes if "left out" in n]
    assert ("actuators (2: FX, knee_angle_r_reserve)" in note and "the left leg (1: "
            "hamstrings_l)" in note and "no counterpart here (1: quad_fem_r)" in note)
    bad = write_controls(tmp_path / "b.sto", {"hamstrings_r": u, "hamstrung_r": u})
    with pytest.raises(ValueError, match=r"column 'hamstrung_r' names no muscle.*gait10dof18musc "
                                         r"names: bifemsh_r, gastroc_r, glut_max_r"):
        assemble(load_scene("knee_flexion").with_excitations(bad))
    narrow = write_controls(tmp_path / "n.sto", {"vasti_r": u})
    with pytest.raises(ValueError, match=r"'vasti_r' \(gait10dof18musc\) drives "
                                         r"'vastus_lateralis', which is not one of the scene's"):
        assemble(load_scene("single_muscle").with_excitations(narrow))


def test_controls_share_the_motions_time_base(tmp_path):
    """An IK file starting at 0.5 s and a controls file over the same times:
    the run's t = 0 is 0.5 s in both."""
    from hybrid.build import assemble
    late = T + 0.5
    motion = write_mot(tmp_path / "m.mot", {"knee_angle_r": knee_deg(T)}, time=late)
    controls = write_controls(tmp_path / "c.sto", {"semiten_r": 0.1 + T}, time=late)
    sc = load_scene("knee_flexion").with_motion(motion).with_excitations(controls)
    ex = assemble(sc).muscles.excitations
    np.testing.assert_allclose(ex.times, T, atol=1e-12)


@pytest.mark.slow
def test_gait_report_writes_lengths_beside_myolegs_and_the_tissues_health(tmp_path):
    """``hybrid report gait`` on a synthetic hip-and-knee motion: the files
    and their columns; the hamstrings' musculotendon lengths follow MyoLeg's
    (shape and size: their moment arms do); the tissue stays whole."""
    pytest.importorskip("myo_sim")
    from hybrid.report.gait import run_gait
    t = np.arange(0.0, 0.4001, 0.01)
    motion = write_mot(tmp_path / "m.mot", {"hip_flexion_r": 20 * np.sin(2 * np.pi * t / 0.4),
                                            "knee_angle_r": 30 - 30 * np.cos(2 * np.pi * t / 0.4)},
                       time=t)
    s = run_gait(motion, tmp_path / "gait", every=20, progress=False)
    out = tmp_path / "gait"
    assert {p.name for p in out.iterdir()} >= {"gait.csv", "health.csv", "gait.md", "gait.png"}
    header = (out / "gait.csv").read_text().splitlines()[0]
    assert header == ("time,muscle,hybrid_mtu_m,myoleg_mtu_m,hybrid_fibre_norm,myoleg_fibre_norm,"
                      "activation")
    assert s["frames"] == 21
    for m in ("semitendinosus", "biceps_femoris_long"):
        r = s["muscles"][m]
        assert r["rms_cm"] < 1.0 and r["correlation"] > 0.95, (m, r)
        assert r["fibre_norm_max_diff"] < 0.1, (m, r)  # measured 0.058 each
    h = s["health"]
    assert h["inverted_cells"] == 0 and h["muscle_volume_change"] < 0.01
    # the crease report's probes, per frame: none at rest, finite depths after
    health = (out / "health.csv").read_text().splitlines()
    assert health[0].endswith("skin_in_skin_mm,skin_in_muscle_mm,skin_in_bone_mm")
    assert health[1].endswith(",0.0,0.0,0.0")  # the first frame: the rest pose
    assert all(0.0 <= h[f"{k}_mm"] < 100.0 for k in ("skin_in_skin", "skin_in_muscle",
                                                       "skin_in_bone"))
    assert "| semitendinosus |" in (out / "gait.md").read_text()


@pytest.mark.slow
def test_pulling_bellies_on_one_tendon_read_myolegs_fibre_lengths(tmp_path):
    """The walk scene's calf and vasti pulling (excited at 0.3) through a
    knee-and-ankle swing: the soleus' and the vasti's normalised fibre
    lengths, their bellies hung on one tendon and slack at rest, follow
    MyoLeg's within 0.05 from the first pull on (measured 0.003 and 0.015:
    they count from the straight line between the belly's ends,
    ``taut_slack``; from the slack rest path the soleus read 0.40 short
    through a walk, the vastus medialis 0.16). The first frame, before the
    pull, reads long by the slack."""
    import csv
    pytest.importorskip("myo_sim")
    from hybrid.report.gait import run_gait
    t = np.arange(0.0, 0.4001, 0.01)
    motion = write_mot(tmp_path / "m.mot", {"knee_angle_r": 20 - 20 * np.cos(2 * np.pi * t / 0.4),
                                            "ankle_angle_r": 10 * np.sin(2 * np.pi * t / 0.4)},
                       time=t)
    controls = write_controls(tmp_path / "c.sto", {n: 0.3 + 0 * t for n in (
        "soleus_r", "vasmed_r", "vaslat_r", "vasint_r")}, time=t)
    run_gait(motion, tmp_path / "gait", excitations=controls, scene="walk", every=20,
             progress=False)
    rows = list(csv.DictReader(open(tmp_path / "gait" / "gait.csv")))
    for m in ("soleus", "vastus_medialis", "vastus_lateralis", "vastus_intermedius"):
        mine = [r for r in rows if r["muscle"] == m]
        first, pulled = mine[0], mine[1:]
        assert float(first["hybrid_fibre_norm"]) > float(first["myoleg_fibre_norm"]) + 0.05, m
        assert len(pulled) == 20 and all(float(r["activation"]) > 0.25 for r in pulled), m
        worst = max(abs(float(r["hybrid_fibre_norm"]) - float(r["myoleg_fibre_norm"]))
                    for r in pulled)
        assert worst < 0.05, (m, worst)


def pelvis_file(tmp_path, time=np.arange(0.0, 0.2001, 0.01)):
    """A walk-like motion: the pelvis tilting, moving forward and bouncing,
    the hip and knee swinging (Gait10dof18musc's columns, gait2392's signs)."""
    w = 2 * np.pi / 0.4
    return write_mot(tmp_path / "walk.mot", {
        "pelvis_tilt": 8.0 + 4.0 * np.sin(w * time), "pelvis_tx": 0.6 + 1.3 * time,
        "pelvis_ty": 0.95 + 0.02 * np.sin(2 * w * time),
        "hip_flexion_r": 10.0 * np.sin(w * time), "knee_angle_r": -20.0 - 10.0 * np.sin(w * time),
        "lumbar_extension": -20.0 + 0 * time}, time=time)


def test_the_pelvis_carries_the_leg(tmp_path):
    """The root follows the file's pelvis: OpenSim's ground (X forward, Y up,
    Z right) turned into ours (x right, y forward, z up), the tilt about the
    right axis, the hip's centre offset from the pelvis origin as in
    gait2392; the bodies' velocities are the derivatives of their poses, and
    the riding vertices ride."""
    from hybrid.elastic.geometry import rotation_about
    from hybrid.skeleton.leg import ROOT_IN_PELVIS
    path = pelvis_file(tmp_path)
    sc = load_scene("knee_flexion").with_motion(path, "gait2392")
    assert sc.moves_root() and [n for n, _ in sc.moving_joints()] == ["hip", "knee"]
    sim = make_simulator(sc)
    hip0 = sim.sm.body_origin[0].copy()
    offset = np.array(ROOT_IN_PELVIS["gait2392"])  # (the hip in the pelvis, our axes)
    x = np.array([1.0, 0.0, 0.0])
    w = 2 * np.pi / 0.4

    def expected(t):  # the hip bone's rotation and origin, from the file's own formulas
        rot = rotation_about(x, np.radians(8.0 + 4.0 * np.sin(w * t)))
        shift = np.array([0.0, 1.3 * t, 0.02 * np.sin(2 * w * t)])
        rot0 = rotation_about(x, np.radians(8.0))
        return rot, hip0 + shift + rot @ offset - rot0 @ offset

    rot, origin, _, _ = sim.body_poses()  # t = 0: turned by the first tilt while settling
    np.testing.assert_allclose(rot[0], expected(0.0)[0], atol=1e-12)
    np.testing.assert_allclose(origin[0], hip0, atol=1e-12)
    prev = None
    for i in range(150):
        sim.step()
        poses = sim.body_poses()
        if i % 30 == 29:
            rot_e, origin_e = expected(sim.time)
            np.testing.assert_allclose(poses[0][0], rot_e, atol=1e-6)  # the spline of 10-ms samples
            np.testing.assert_allclose(poses[1][0], origin_e, atol=2e-5)
            assert np.degrees(sim.angles[1]) == pytest.approx(20.0 + 10.0 * np.sin(w * sim.time),
                                                              abs=1e-3)
            # every body's velocity: the central difference of its poses
            _, o1, om1, v1 = poses
            sim.step()
            _, o2, _, _ = sim.body_poses()
            np.testing.assert_allclose((o2 - prev[1]) / (2 * sim.dt), v1, atol=5e-4)  # of ~1.5 m/s
            poses = sim.body_poses()
            # the riding vertices sit on their bodies
            cm, pts = sim.sm.cell, sim.sm.points
            r, o = poses[0], poses[1]
            local = pts.local[:pts.nkin]
            body = pts.body[:pts.nkin]
            want = o[body] + np.einsum("nij,nj->ni", r[body], local)
            np.testing.assert_allclose(sim.state.vert_pos[cm.kin_vert], want, atol=1e-4)
        prev = poses
    assert sim.body_poses()[1][0][1] > hip0[1] + 0.15  # it walked forward (1.3 m/s x 0.15 s)
    m = sim.sm.muscles
    change = m.volumes(sim.state.vert_pos) / m.volumes(sim.sm.cell.vert_rest) - 1
    assert np.abs(change).max() < 0.01  # every muscle keeps its volume through it


def test_a_moving_pelvis_needs_driven_joints_and_the_coupled_solver(tmp_path):
    path = pelvis_file(tmp_path)
    with pytest.raises(InvalidValue, match=r"solver = 'pure' keeps the skeleton's root fixed"):
        load_scene("knee_flexion").with_overrides(solver="pure").with_motion(path, "gait2392")
    only = write_mot(tmp_path / "p.mot", {"pelvis_tx": 0.5 * T})
    with pytest.raises(InvalidValue, match=r"moves the pelvis, and \[joints.knee\] is dynamic"):
        load_scene("knee_flexion").with_motion(only)
    # no root coordinate in the anatomy (single_muscle): the pelvis is left out
    assert not load_scene("single_muscle").with_motion(sine_file(tmp_path)).moves_root()


@pytest.mark.slow
def test_the_shipped_walk_scene_walks(tmp_path):
    """``walk``: the development trial's right leg, its pelvis moving: the
    results file's root body goes forward with the trial's pelvis, the
    tissue keeps its volumes, and the video follows it."""
    from hybrid.results import open_results
    from hybrid.run import run_scene
    sc = load_scene("walk")
    assert sc.simulation.duration == pytest.approx(2.5) and sc.moves_root()
    s = run_scene(sc.with_overrides(duration=0.4), out=tmp_path / "w.h5", progress=False,
                  handle_signals=False)
    assert not s["error"] and s["frames"] == 41
    run = open_results(tmp_path / "w.h5")
    from hybrid.elastic.geometry import rotation_about
    from hybrid.skeleton.leg import ROOT_IN_PELVIS
    first, last = run.body_poses(0), run.body_poses(run.nframe - 1)
    moved = last["hip_bone"][0] - first["hip_bone"][0]  # (position, rotation) per body
    q = sc.recorded_motion().angles  # a treadmill trial: the pelvis bobs, tilts, sways
    k = 24  # 0.4 s at the file's 60 Hz
    h = np.array(ROOT_IN_PELVIS["gait2392"])
    x = np.array([1.0, 0.0, 0.0])
    turn = rotation_about(x, q["pelvis_tilt"][k]) @ h - rotation_about(x, q["pelvis_tilt"][0]) @ h
    want = np.array([0.0, q["pelvis_tx"][k] - q["pelvis_tx"][0],
                     q["pelvis_ty"][k] - q["pelvis_ty"][0]]) + turn
    np.testing.assert_allclose(moved, want, atol=1e-6)
    assert np.abs(want).max() > 0.01
    np.testing.assert_allclose(last["hip_bone"][1], rotation_about(x, q["pelvis_tilt"][k]),
                               atol=1e-9)
    volumes = run.muscles["volume"].columns
    assert len(volumes) == 28
    assert max(np.abs(v / v[0] - 1).max() for v in volumes.values()) < 0.01


def test_a_leg_carried_at_constant_velocity_is_not_deformed_by_it(tmp_path):
    """Galilean invariance of the moving root: the pelvis going forward at
    1.3 m/s from the first sample on (the tissue starts moving with its
    bones) while hip and knee flex leaves the tissue as it is when the
    pelvis stays: every vertex where the standing run has it, shifted by the
    pelvis' travel (the fibres' implicit step, the tendons, the wrapping
    cylinder and the contacts all see only relative motion)."""
    time = np.arange(0.0, 0.1001, 0.01)
    still = {"hip_flexion_r": 200 * time**2, "knee_angle_r": 600 * time**2}  # deg
    moving = dict(still, pelvis_tx=0.6 + 1.3 * time)
    runs = []
    for name, cols in (("still", still), ("moving", moving)):
        sc = load_scene("knee_flexion").with_motion(write_mot(tmp_path / f"{name}.mot", cols,
                                                              time=time))
        sim = make_simulator(sc)
        for _ in range(100):
            sim.step()
        runs.append(sim.state.vert_pos.copy())
    travel = np.array([0.0, 1.3 * 0.1, 0.0])
    assert np.abs(runs[1] - travel - runs[0]).max() < 1e-9
    assert np.abs(runs[0] - make_simulator(load_scene("knee_flexion")).state.vert_pos).max() > 1e-4


def test_the_results_and_the_opensim_motion_carry_the_pelvis(tmp_path):
    """A run whose pelvis moves records its coordinates per frame (the file's
    values, by their OpenSim names) and exports them into the ``.mot`` beside
    the joints' angles: rotations in degrees, translations in metres, as the
    gait lab's own file; a run with a fixed root has none."""
    from hybrid.export import export_opensim
    from hybrid.motion import read_motion
    from hybrid.results import open_results
    from hybrid.run import run_scene
    path = pelvis_file(tmp_path)
    sc = load_scene("knee_flexion").with_motion(path, "gait2392").with_overrides(duration=0.05)
    run_scene(sc, out=tmp_path / "p.h5", progress=False, handle_signals=False)
    run = open_results(tmp_path / "p.h5")
    assert run.root_kinds == {"pelvis_tilt": "rotation", "pelvis_tx": "translation",
                              "pelvis_ty": "translation"}
    w = 2 * np.pi / 0.4  # pelvis_file's motion
    t = run.time
    np.testing.assert_allclose(np.degrees(run.root["pelvis_tilt"]), 8.0 + 4.0 * np.sin(w * t),
                               atol=2e-3)  # its spline through 10-ms samples
    np.testing.assert_allclose(run.root["pelvis_tx"], 0.6 + 1.3 * t, atol=1e-9)
    np.testing.assert_allclose(run.root_speed["pelvis_tx"], 1.3, atol=1e-9)  # the spline's rate
    np.testing.assert_allclose(np.degrees(run.root_speed["pelvis_tilt"]),
                               4.0 * w * np.cos(w * t), atol=0.05)
    export_opensim(run, tmp_path / "osim")
    states = (tmp_path / "osim" / "p_states.sto").read_text()
    assert "/jointset/ground_pelvis/pelvis_tx/value" in states  # Rajagopal's pelvis joint
    assert "/jointset/ground_pelvis/pelvis_tilt/speed" in states
    back = read_motion(tmp_path / "osim" / "p.mot")  # degrees, as its header says
    for name in ("pelvis_tilt", "pelvis_tx", "pelvis_ty"):
        np.testing.assert_allclose(back.angles[name], run.root[name], atol=1e-7)
    np.testing.assert_allclose(np.degrees(back.angles["knee_angle_r"]),
                               run.joints["knee"]["angle_deg"], atol=1e-6)
    run_scene(load_scene("knee_flexion").with_overrides(duration=0.01), out=tmp_path / "f.h5",
              progress=False, handle_signals=False)
    assert open_results(tmp_path / "f.h5").root == {}


@pytest.mark.slow
def test_a_running_motion_keeps_the_tissue_whole(tmp_path):
    """Not tuned to the one trial: a running-like motion (a 0.7-s stride,
    the knee to 110 deg and the hip to 50, the pelvis going forward at 3.5 m/s
    and bouncing 5 cm) on the walk scene: it runs through, every muscle
    within 1 % of its volume, every fat cell's J in [0.85, 1.2] (the issue's
    bounds; measured 0.02 % and [0.990, 1.012]), the joints on the file's
    angles."""
    stride = 0.7
    t = np.arange(0.0, 1.4001, 1 / 120)
    w = 2 * np.pi / stride
    knee = 60 - 50 * np.cos(w * t + 0.6)
    path = write_mot(tmp_path / "run.mot", {
        "pelvis_tilt": 8 + 3 * np.sin(2 * w * t), "pelvis_tx": 3.5 * t,
        "pelvis_ty": 1.0 + 0.05 * np.sin(2 * w * t), "hip_flexion_r": 15 + 35 * np.sin(w * t),
        "knee_angle_r": -knee, "ankle_angle_r": 15 * np.sin(w * t - 1.0)}, time=t)
    assert knee.max() > 105 and (15 + 35 * np.sin(w * t)).max() > 45
    sc = load_scene("walk").with_motion(path, "gait2392")
    sim = make_simulator(sc)
    m, cm, kinds = sim.sm.muscles, sim.sm.cell, sim.sm.cell_kind
    v0 = m.volumes(cm.vert_rest)
    worst, fat = 0.0, [np.inf, -np.inf]
    for i in range(int(round(sc.simulation.duration / sim.dt))):
        sim.step()
        if i % 20 == 19:
            worst = max(worst, np.abs(m.volumes(sim.state.vert_pos) / v0 - 1).max())
            j = (cm.volumes(sim.state.vert_pos) / cm.cell_volume)[kinds == "fat"]
            fat = [min(fat[0], j.min()), max(fat[1], j.max())]
            k = sim.joint_names.index("knee")
            want = np.interp(sim.time, t, knee)  # between 1/120-s samples: spline ~ line
            assert abs(np.degrees(sim.angles[k]) - want) < 0.1  # the bound
    assert worst < 0.01 and 0.85 <= fat[0] and fat[1] <= 1.2, (worst, fat)
