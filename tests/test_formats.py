"""The field's formats and tools: OpenSim files, animated glTF, Dask sweeps,
labelled results, progress and logs."""

from __future__ import annotations

import csv
import json
import logging

import numpy as np
import pytest

from hybrid.cli import main
from hybrid.export import export_opensim
from hybrid.formats.storage import read_table, write_storage
from hybrid.results import open_results
from hybrid.scene import load_scene

from conftest import short_run


@pytest.fixture(scope="module")
def knee_run(tmp_path_factory):
    """A short knee_flexion run (the hamstrings, 28 muscles, fat)."""
    return short_run(tmp_path_factory, "knee_flexion", 0.2, stem="knee")


# -- labelled results ----------------------------------------------------------
def test_open_results_gives_labelled_arrays(knee_run):
    run = open_results(knee_run)
    assert run.complete and run.nframe == 41 and run.time[-1] == pytest.approx(0.2)
    knee = run.joints["knee"]
    assert np.allclose(knee["angle_deg"], np.degrees(knee["angle"]))
    assert knee.units["angle_deg"] == "deg" and len(knee) == run.nframe
    tension = run.muscles["tension"]
    assert set(tension) == set(run.muscle_names) and len(run.muscle_names) == 28
    st = run.muscle("semitendinosus")
    assert st["tension"][-1] > 10 and st["excitation"][-1] == 1.0
    assert run.muscles["excitation"]["gracilis"].max() == 0.0  # passive
    assert run.positions(-1).shape == run.positions(0).shape
    assert set(run.body_poses(0)) >= {"femur", "tibia"}
    # the hinge torque's parts, in the file, summing to it
    parts = (sum(run.muscles["torque/knee"][m] for m in run.muscle_names) + knee["fat_torque"]
             + knee["constraint_torque"])
    np.testing.assert_allclose(parts, knee["tissue_torque"], rtol=0, atol=1e-9)
    assert np.abs(knee["unattributed_torque"]).max() < 1e-9 and knee.units["fat_torque"] == "N m"
    with pytest.raises(KeyError, match="no muscle 'nope'"):
        run.muscle("nope")
    with pytest.raises(IndexError, match="outside the run"):
        run.positions(run.nframe)


def test_fibre_length_shortens_while_contracting(knee_run):
    run = open_results(knee_run)
    L = run.muscles["fibre_length"]["semitendinosus"]
    assert L[0] == pytest.approx(run.rest_length["semitendinosus"], rel=1e-3)
    assert L[-1] < 0.97 * L[0]


# -- OpenSim files -------------------------------------------------------------
def _load_with_opensim_or_parser(path):
    """Labels and data through the opensim package where it installs, else our parser."""
    try:
        import opensim
    except ImportError:
        t, cols, header = read_table(path)
        return list(cols), np.column_stack(list(cols.values())), t, header
    table = opensim.TimeSeriesTable(str(path))
    labels = list(table.getColumnLabels())
    data = table.getMatrix().to_numpy()
    t = np.array(table.getIndependentColumn())
    header = {k: table.getTableMetaDataAsString(k) for k in table.getTableMetaDataKeys()}
    return labels, data, t, header


def test_opensim_export_loads_with_opensim_names_and_degrees(knee_run, tmp_path):
    paths = export_opensim(knee_run, tmp_path)
    names = sorted(p.name for p in paths)
    assert names == ["knee.mot", "knee_MuscleAnalysis_FiberLength.sto",
                     "knee_MuscleAnalysis_Length.sto",
                     "knee_MuscleAnalysis_MomentArm_knee_angle_r.sto",
                     "knee_MuscleAnalysis_NormFiberVelocity.sto",
                     "knee_MuscleAnalysis_NormalizedFiberLength.sto",
                     "knee_MuscleAnalysis_TendonForce.sto", "knee_controls.sto", "knee_states.sto"]
    run = open_results(knee_run)
    labels, data, t, header = _load_with_opensim_or_parser(tmp_path / "knee.mot")
    assert labels == ["knee_angle_r"] and header["inDegrees"] == "yes"
    assert np.allclose(t, run.time)
    assert np.allclose(data[:, 0], run.joints["knee"]["angle_deg"], atol=1e-6)
    labels, data, _, _ = _load_with_opensim_or_parser(tmp_path / "knee_controls.sto")
    assert "semiten_r" in labels and "bflh_r" in labels
    assert "pectineus" not in labels  # no OpenSim name: not in Rajagopal's model
    assert np.allclose(data[:, labels.index("semiten_r")],
                       run.muscles["excitation"]["semitendinosus"])
    labels, data, _, header = _load_with_opensim_or_parser(tmp_path / "knee_states.sto")
    assert "/forceset/semimem_r/activation" in labels
    assert not any("=" in k for k in header)  # the comment line is no metadata key
    # OpenSim's fibre length state, m: the Hill model's normalised length x optimal length
    fl = data[:, labels.index("/forceset/semimem_r/fiber_length")]
    l_opt = run.optimal_fibre_length["semimembranosus"]
    # at rest in the first frame: the model's normalised length before a step
    # (the tissue table's, plus the slack its belly takes up taut: test_fibres)
    from hybrid.scene import load_scene
    from hybrid.solvers import make_simulator
    m = make_simulator(load_scene("knee_flexion")).sm.muscles
    at_rest = float(m.last_norm_length[m.names.index("semimembranosus")])
    assert 0.05 < l_opt < 0.2 and fl[0] == pytest.approx(l_opt * at_rest, rel=1e-3)
    assert fl[-1] < l_opt
    assert np.allclose(fl, l_opt * run.muscles["fibre_length_norm"]["semimembranosus"],
                       atol=1e-8)
    q = data[:, labels.index("/jointset/walker_knee_r/knee_angle_r/value")]
    u = data[:, labels.index("/jointset/walker_knee_r/knee_angle_r/speed")]
    assert np.allclose(q, run.joints["knee"]["angle"], atol=1e-8)  # radians
    assert np.allclose(u, run.joints["knee"]["velocity"], atol=1e-7)
    labels, data, _, _ = _load_with_opensim_or_parser(
        tmp_path / "knee_MuscleAnalysis_NormalizedFiberLength.sto")
    nfl = data[:, labels.index("semimem_r")]
    assert nfl[0] == pytest.approx(at_rest, abs=1e-3) and nfl[-1] < 1.0
    assert np.allclose(nfl, run.muscles["fibre_length_norm"]["semimembranosus"], atol=1e-6)
    labels, data, _, _ = _load_with_opensim_or_parser(
        tmp_path / "knee_MuscleAnalysis_MomentArm_knee_angle_r.sto")  # the excursion arm
    assert np.allclose(data[:, labels.index("semiten_r")],
                       run.muscles["excursion_arm/knee"]["semitendinosus"], atol=1e-9)
    labels, data, _, _ = _load_with_opensim_or_parser(
        tmp_path / "knee_MuscleAnalysis_TendonForce.sto")
    assert np.allclose(data[:, labels.index("bfsh_r")],
                       run.muscles["tension"]["biceps_femoris_short"], rtol=1e-8, atol=1e-6)
    # the musculotendon length: the belly's path and its tendons' (longer than the belly)
    labels, data, _, _ = _load_with_opensim_or_parser(
        tmp_path / "knee_MuscleAnalysis_Length.sto")
    mtu = run.muscles["mtu_length"]["semitendinosus"]
    assert np.allclose(data[:, labels.index("semiten_r")], mtu, atol=1e-9)
    belly = run.muscles["fibre_length"]["semitendinosus"]
    assert (mtu > belly + 0.2).all()  # its long distal tendon
    assert np.ptp(mtu - belly) < 1e-9  # rigid tendons: the difference is their rest length


def test_cli_export_and_refusals(knee_run, tmp_path, capsys):
    assert main(["export", str(knee_run), "--opensim", str(tmp_path / "osim")]) == 0
    assert len(list((tmp_path / "osim").iterdir())) == 9
    (tmp_path / "file").write_text("x")
    assert main(["export", str(knee_run), "--opensim", str(tmp_path / "file")]) == 2
    assert "is a file; give a directory" in capsys.readouterr().err


def test_storage_round_trip_and_bad_tables(tmp_path):
    t = np.linspace(0, 1, 11)
    write_storage(tmp_path / "a.sto", t, {"x": t ** 2, "/forceset/m/activation": 1 - t})
    t2, cols, header = read_table(tmp_path / "a.sto")
    assert np.allclose(t2, t) and np.allclose(cols["x"], t ** 2) and header["version"] == "1"
    with np.errstate(divide="ignore", invalid="ignore"):
        bad = t / 0  # inf and nan, on purpose
    with pytest.raises(ValueError, match="non-finite"):
        write_storage(tmp_path / "b.sto", t, {"x": bad})
    (tmp_path / "c.sto").write_text("name\nendheader\ntime\tx\n0\t1\n0.1\tnan\n")
    with pytest.raises(ValueError, match="data row 2: x is not finite"):
        read_table(tmp_path / "c.sto")
    (tmp_path / "d.sto").write_text("time\tx\n0\t1\n")
    with pytest.raises(ValueError, match="no 'endheader'"):
        read_table(tmp_path / "d.sto")
    (tmp_path / "e.csv").write_text("t,x\n0,1\n")
    with pytest.raises(ValueError, match="first column must be 'time'"):
        read_table(tmp_path / "e.csv")


# -- excitations from a file -----------------------------------------------------
def test_excitations_from_sto_drive_the_named_muscles(tmp_path):
    """An OpenSim controls file, columns by OpenSim and by our names: only those
    muscles contract, each at its own level; the results record the levels."""
    t = np.array([0.0, 0.02, 0.1])
    write_storage(tmp_path / "u.sto", t, {"semiten_r": [0.0, 1.0, 1.0],
                                          "/forceset/biceps_femoris_long/excitation":
                                          [0.0, 0.5, 0.5]}, name="controls")
    out = tmp_path / "r.h5"
    rc = main(["simulate", "knee_flexion", "--excitations", str(tmp_path / "u.sto"),
               "--duration", "0.3", "--out", str(out), "--quiet"])
    assert rc == 0
    run = open_results(out)
    assert run.active_muscles == ["semitendinosus", "biceps_femoris_long"]
    ex = run.muscles["excitation"]
    k = np.searchsorted(run.time, 0.01)  # on the ramp from 0 (t = 0) to 1 (t = 0.02 s)
    assert ex["semitendinosus"][k] == pytest.approx(run.time[k] / 0.02, rel=1e-9)
    assert ex["biceps_femoris_long"][-1] == 0.5 and ex["semimembranosus"].max() == 0.0
    tension = run.muscles["tension"]
    assert tension["semitendinosus"].max() > 100 and tension["biceps_femoris_long"].max() > 100
    assert tension["semimembranosus"].max() == 0.0  # not excited: no fibre force
    assert run.joints["knee"]["angle_deg"][-1] > 3.0


def test_an_activations_file_is_followed_as_it_is(tmp_path, capsys):
    """An OpenSim states file's ``/forceset/NAME/activation`` columns are
    activations: the recorded activation is the file's, with no lag; a file
    mixing activations and excitations is refused in one line."""
    t = np.array([0.0, 0.05, 0.2])
    write_storage(tmp_path / "a.sto", t, {"/forceset/semiten_r/activation": [0.0, 0.8, 0.8],
                                          "/forceset/bflh_r/activation": [0.2, 0.2, 0.6]},
                  name="states")
    out = tmp_path / "r.h5"
    rc = main(["simulate", "knee_flexion", "--excitations", str(tmp_path / "a.sto"),
               "--duration", "0.1", "--out", str(out), "--quiet"])
    assert rc == 0
    run = open_results(out)
    act = run.muscles["activation"]
    want_st = np.interp(run.time, t, [0.0, 0.8, 0.8])
    want_bf = np.interp(run.time, t, [0.2, 0.2, 0.6])
    np.testing.assert_allclose(act["semitendinosus"], want_st, rtol=1e-12)
    np.testing.assert_allclose(act["biceps_femoris_long"], want_bf, rtol=1e-12)
    write_storage(tmp_path / "m.sto", t, {"/forceset/semiten_r/activation": [0.0, 1.0, 1.0],
                                          "bflh_r": [0.0, 1.0, 1.0]}, name="mixed")
    capsys.readouterr()
    rc = main(["simulate", "knee_flexion", "--excitations", str(tmp_path / "m.sto"),
               "--duration", "0.01", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "mixes activation and excitation columns" in err[0]


@pytest.mark.slow
def test_fast_activation_dynamics_reproduce_the_schedule(tmp_path):
    """A file holding the schedule's own ramp-and-hold: as the time constants
    (and the step, 0.01 ms: a held excitation lags by half a step) shrink, the
    rest lengths converge to the schedule's (eq. 4's rate), about tenfold per
    tenfold in the time constants."""
    from hybrid.build import assemble
    from hybrid.muscles.hill import ActivationDynamics
    import dataclasses
    sc = load_scene("single_muscle")  # eq. (4)'s rest lengths: the paper's model
    sc = dataclasses.replace(sc, materials=dataclasses.replace(sc.materials,
                                                               muscle_model="paper"))
    (tmp_path / "u.csv").write_text(f"time,muscle\n0,0\n{sc.activation.ramp},1\n10,1\n")
    worst = []
    for tau in (1e-4, 1e-5):
        a = assemble(sc).muscles
        b = assemble(sc.with_excitations(tmp_path / "u.csv")).muscles
        b.dynamics = ActivationDynamics(tau, tau)
        # called as the simulators do: once per step, in order
        worst.append(max(abs(b.factor(t)[0] / a.factor(t) - 1) for t in np.arange(0, 0.3, 1e-5)))
    assert worst[0] < 5e-4 and worst[1] < 0.2 * worst[0]


def test_recorded_activation_is_the_exact_dynamics_of_the_excitation(tmp_path):
    from hybrid.muscles.hill import ActivationDynamics
    (tmp_path / "s.toml").write_text(
        'name = "e"\n[anatomy]\nsource = "single_muscle"\nfat = false\n'
        '[simulation]\nsubsteps = 4\nduration = 0.2\n[output]\nframe_every = 1\n'
        '[excitations]\nmuscle = [[0.0, 0.0], [0.02, 1.0], [0.1, 1.0], [0.12, 0.2]]\n')
    assert main(["simulate", str(tmp_path / "s.toml"), "--out", str(tmp_path / "r.h5"),
                 "--quiet"]) == 0
    run = open_results(tmp_path / "r.h5")
    u, a = run.muscles["excitation"]["muscle"], run.muscles["activation"]["muscle"]
    dyn, want = ActivationDynamics(), [0.0]
    for k in range(1, run.nframe):  # each step's mean excitation held over it
        want.append(dyn.step(np.array([want[-1]]), np.array([0.5 * (u[k - 1] + u[k])]),
                             1e-3)[0])
    assert np.allclose(a, want, atol=1e-12)
    assert a.max() > 0.9 and a[np.searchsorted(run.time, 0.02)] < 0.8  # it lags
    assert a[-1] > 0.2 and a[-1] < a[np.searchsorted(run.time, 0.1)]  # falling, slower


@pytest.mark.parametrize("body, message", [
    ("[excitations]\nnope = [[0, 1]]\n", "[excitations] nope names no muscle"),
    ("[excitations]\nsemiten_r = [[0, 1.5]]\n", "[excitations] semiten_r must be"),
    ("[excitations]\nsemiten_r = 1\n", "[excitations] semiten_r must be"),
    ("[activation]\nmuscles = ['gracilis']\n[excitations]\nsemiten_r = [[0, 1]]\n",
     "[activation] muscles and [excitations] are both given"),
    ("[activation]\nexcitations = 'u.csv'\n[excitations]\nsemiten_r = [[0, 1]]\n",
     "[excitations] and [activation] excitations are both given"),
    ("[excitations]\nsemiten_r = [[0, 1]]\nsemitendinosus = [[0, 1]]\n",
     "names 'semitendinosus' twice"),
    ("[activation]\ntau_act = 0\n", "[activation] tau_act must be a number in [0.0001, 1]"),
])
def test_inline_excitations_are_checked_when_read(tmp_path, capsys, body, message):
    (tmp_path / "s.toml").write_text('name = "e"\n' + body)
    rc = main(["simulate", str(tmp_path / "s.toml"), "--duration", "0.001", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and message in err[0], err


@pytest.mark.parametrize("text, message", [
    ("time,nope\n0,1\n", "column 'nope' names no muscle"),
    ("time,muscle\n0,1.5\n", "excitations are in [0, 1]"),
    ("time,muscle\n0,0.1\n0,0.2\n", "strictly increasing"),
    ("time,muscle,muscle\n0,1,1\n", "repeated column labels"),
])
def test_bad_excitation_files_are_one_line(tmp_path, capsys, text, message):
    (tmp_path / "u.csv").write_text(text)
    rc = main(["simulate", "single_muscle", "--excitations", str(tmp_path / "u.csv"),
               "--duration", "0.01", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and message in err[0], err


def test_scene_file_names_its_excitations_relative_to_itself(tmp_path):
    (tmp_path / "u.csv").write_text("time,muscle\n0,1\n")
    (tmp_path / "s.toml").write_text('[anatomy]\nsource = "single_muscle"\nfat = false\n'
                                     '[activation]\nexcitations = "u.csv"\n')
    sc = load_scene(tmp_path / "s.toml")
    assert sc.activation.excitations == str((tmp_path / "u.csv").resolve())


# -- animated glTF -------------------------------------------------------------
def test_glb_animation_reads_back_with_frames_and_motion(knee_run, tmp_path):
    pygltflib = pytest.importorskip("pygltflib")
    out = tmp_path / "run.glb"
    assert main(["render", str(knee_run), "--out", str(out), "--frames", "0", "20", "40",
                 "--surface", "cells"]) == 0
    g = pygltflib.GLTF2().load(str(out))
    run = open_results(knee_run)
    blob = g.binary_blob()

    def read(acc_id, comps):
        acc = g.accessors[acc_id]
        view = g.bufferViews[acc.bufferView]
        a = np.frombuffer(blob, np.float32, acc.count * comps,
                          view.byteOffset + (acc.byteOffset or 0))
        return a.reshape(acc.count, comps) if comps > 1 else a
    anim = g.animations[0]
    assert all(g.accessors[s.input].count == 3 for s in anim.samplers)
    assert np.allclose(read(anim.samplers[0].input, 1), run.time[[0, 20, 40]])
    names = [m.name for m in g.meshes]
    assert "skin" in names and "semitendinosus" in names and "bone_tibia" in names
    # the semitendinosus' last morph target is its motion from frame 0 to 40
    prim = g.meshes[names.index("semitendinosus")].primitives[0]
    assert len(prim.targets) == 2  # frames 20 and 40; frame 0 is the base shape
    base = read(prim.attributes.POSITION, 3)
    moved = base + read(prim.targets[1]["POSITION"], 3)
    x0, x40 = run.positions(0), run.positions(40)
    # each glTF vertex is a tissue vertex (or a cap centre): its motion is the run's
    d = np.linalg.norm(moved - base, axis=1)
    assert d.max() > 0.005
    i = np.argmin(np.linalg.norm(x0[:, None] - base[None, :5], axis=2), axis=0)
    assert np.allclose(moved[:5], x40[i], atol=1e-5)
    # the tibia's node moves with the knee
    tib = next(i for i, n in enumerate(g.nodes) if n.name == "bone_tibia")
    rot = [c for c in anim.channels if c.target.node == tib and c.target.path == "rotation"]
    q = read(anim.samplers[rot[0].sampler].output, 4)
    assert not np.allclose(q[0], q[-1], atol=1e-3)
    import trimesh
    assert len(trimesh.load(out).geometry) == len(g.meshes)


# -- Dask cluster ----------------------------------------------------------------
@pytest.mark.slow
def test_quick_sweep_on_a_dask_cluster_equals_the_process_pool(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    from hybrid.report.cluster import executor
    from hybrid.report.error_runtime import run_sweep

    def rows(path):
        out = list(csv.DictReader(open(path)))
        for r in out:
            r.pop("wall_per_sim_s")  # timings differ; everything else must not
        return out
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        with executor(client) as ex:
            run_sweep(("single_muscle",), tmp_path / "dask", executor=ex, quick=True,
                      progress=False)
    with executor() as ex:
        run_sweep(("single_muscle",), tmp_path / "pool", executor=ex, quick=True,
                  progress=False)
    a, b = rows(tmp_path / "dask" / "runs.csv"), rows(tmp_path / "pool" / "runs.csv")
    assert len(a) == 16 and a == b


def test_unreachable_scheduler_is_a_clear_error():
    pytest.importorskip("dask.distributed")
    from hybrid.report.cluster import executor
    with pytest.raises(ValueError, match="could not reach the Dask scheduler at 'tcp://127.0.0.1:9'"):
        with executor("tcp://127.0.0.1:9", timeout=2):
            pass


# -- progress and logs --------------------------------------------------------------
@pytest.mark.slow
def test_no_progress_bar_off_a_terminal_and_logs_on_stderr(tmp_path, capsys):
    rc = main(["report", "error-vs-runtime", "--quick", "--scenes", "single_muscle", "--out",
               str(tmp_path)])
    out, err = capsys.readouterr()
    assert rc == 0
    json.loads(out[:out.rindex("}") + 1])
    lines = err.strip().splitlines()
    assert len(lines) == 18 and all(ln.startswith("hybrid: single_muscle: ") for ln in lines)
    assert "\r" not in err  # no bar: stderr is not a terminal here
    rc = main(["report", "error-vs-runtime", "--quick", "--scenes", "single_muscle", "--out",
               str(tmp_path), "--quiet"])
    assert rc == 0 and capsys.readouterr().err == ""
    logging.getLogger("hybrid").handlers.clear()


@pytest.mark.slow
def test_progress_bar_shows_on_a_terminal(tmp_path):
    """Under a pseudo-terminal (100 columns) the bar is drawn: tqdm's carriage
    returns and the step count."""
    import fcntl
    import os
    import pty
    import struct
    import subprocess
    import sys
    import termios
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 100, 0, 0))
    proc = subprocess.Popen([sys.executable, "-m", "hybrid", "simulate", "single_muscle",
                             "--duration", "0.2"], stdout=subprocess.DEVNULL, stderr=slave,
                            stdin=subprocess.DEVNULL)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=120)
    os.close(master)
    text = b"".join(chunks).decode(errors="replace")
    # 0.2 s at the scene's 0.25 ms: 800 steps
    assert proc.returncode == 0 and "\r" in text and "/800 [" in text and "step/s" in text


# -- isometric report ------------------------------------------------------------
@pytest.mark.slow
def test_isometric_report_rows_and_refusals(tmp_path):
    from hybrid.report.cluster import executor
    from hybrid.report.isometric import run_isometric
    with pytest.raises(ValueError, match="outside knee_flexion's knee range"):
        run_isometric("knee_flexion", tmp_path / "bad", angles=(0, 150), progress=False)
    assert not (tmp_path / "bad").exists()
    with executor() as ex:
        rows = run_isometric("knee_flexion", tmp_path, angles=(0, 45), executor=ex,
                             progress=False)
    table = list(csv.DictReader(open(tmp_path / "isometric.csv")))
    assert list(table[0]) == ["angle_deg", "muscle", "force_n", "moment_arm_cm", "torque_nm",
                              "excursion_arm_cm", "myoleg_torque_nm", "fibre_norm",
                              "myoleg_fibre_norm"]
    assert len(table) == 10  # 2 angles x (4 hamstrings + total)
    for a in (0.0, 45.0):
        at = [r for r in rows if r["angle_deg"] == a]
        total = at[-1]
        assert total["muscle"] == "total"
        assert total["torque_nm"] == pytest.approx(sum(r["torque_nm"] for r in at[:-1]))
        assert total["force_n"] > 500 and total["torque_nm"] > 10  # flexing, hamstrings on
        for r in at[:-1]:
            assert r["moment_arm_cm"] == pytest.approx(100 * r["torque_nm"] / r["force_n"])
    md = (tmp_path / "isometric.md").read_text()
    assert "| 45 |" in md and "Force balance" in md and "Excursion moment arm" in md
    if __import__("importlib").util.find_spec("myo_sim"):  # MyoLeg's curve beside ours
        for a in (0.0, 45.0):
            at = [r for r in rows if r["angle_deg"] == a]
            assert at[-1]["myoleg_torque_nm"] == pytest.approx(
                sum(r["myoleg_torque_nm"] for r in at[:-1]))
        # measured 185.7 and 202.4 N m: its four hamstrings' F0 (4,750 N) on 4-5 cm arms
        assert [150 < r["myoleg_torque_nm"] < 250 for r in rows if r["muscle"] == "total"] \
            == [True, True]
        assert "MyoLeg's total N m" in md
        # the fibres count from the bellies taut: each hamstring's normalised
        # length is MyoLeg's (measured within 0.035 to 75 deg)
        for r in rows:
            if r["muscle"] != "total":
                assert r["fibre_norm"] == pytest.approx(r["myoleg_fibre_norm"], abs=0.05), r
    for r in rows:  # the ends pass force to their bones; the paths shorten as the knee flexes
        if r["muscle"] != "total":
            assert r["origin_n"] > 0 and r["insertion_n"] > 0
            assert 0.5 < r["excursion_arm_cm"] < 8.0


# -- moment arms against MyoLeg ------------------------------------------------
def test_myoleg_knee_coordinates_satisfy_its_own_constraints():
    """Our pose of MyoLeg's coupled knee is one MuJoCo's equality constraints
    accept (their residual is 0), and its hamstrings and vasti have the
    published signs and sizes."""
    pytest.importorskip("myo_sim")
    import mujoco
    from hybrid.anatomy.myoleg import myoleg_model, set_coupled
    from hybrid.report.moment_arms import myoleg_moment_arms
    model, data = myoleg_model()
    set_coupled(model, data, "knee_angle_r", np.radians(60.0))
    mujoco.mj_forward(model, data)
    right = [e for e in range(model.neq) if model.eq_obj2id[e] == model.joint("knee_angle_r").id]
    assert len(right) == 7
    rows = [i for i in range(data.nefc) if data.efc_type[i] == mujoco.mjtConstraint.mjCNSTR_EQUALITY
            and data.efc_id[i] in right]
    assert len(rows) == 7 and np.abs(data.efc_pos[rows]).max() < 1e-12
    arms = myoleg_moment_arms(["semiten_r_tendon", "bflh_r_tendon", "vaslat_r_tendon"],
                              [0.0, 45.0, 90.0], "knee_angle_r")
    assert all(0.02 < a < 0.07 for a in arms["semiten_r_tendon"])  # a flexor, 2-7 cm
    assert all(0.02 < a < 0.05 for a in arms["bflh_r_tendon"])
    assert all(-0.05 < a < -0.015 for a in arms["vaslat_r_tendon"])  # an extensor


@pytest.mark.slow
def test_moment_arm_report_rows(tmp_path):
    pytest.importorskip("myo_sim")
    from hybrid.report.moment_arms import run_moment_arms, worst_differences
    rows = run_moment_arms("knee_flexion", tmp_path, angles=(0, 30, 60, 90))
    table = list(csv.DictReader(open(tmp_path / "moment_arms.csv")))
    assert list(table[0]) == ["joint", "angle_deg", "muscle", "hybrid_cm", "myoleg_cm"]
    assert {r["joint"] for r in table} == {"knee"}
    muscles = {r["muscle"] for r in rows}
    assert {"semitendinosus", "biceps_femoris_long", "gastrocnemius_medial",
            "vastus_lateralis"} <= muscles and "soleus" not in muscles  # knee-crossing only
    ham = [r for r in rows if r["muscle"] == "semimembranosus"]
    assert len(ham) == 4 and all(r["hybrid_cm"] > 0.5 for r in ham)  # flexes, as in MyoLeg
    assert "worst diff" in (tmp_path / "moment_arms.md").read_text()
    # the vasti cross the knee through their tendon over the patella: within 1 cm of
    # MyoLeg's arm at 0-90 deg (the hamstrings are not yet: their bellies end on the bones)
    assert worst_differences(rows)["vastus_lateralis"] < 1.0
    with pytest.raises(ValueError, match="angles must lie in"):
        run_moment_arms("knee_flexion", tmp_path / "bad", angles=(0, 150))
    with pytest.raises(ValueError, match="has no joint 'elbow'"):
        run_moment_arms("knee_flexion", tmp_path / "bad", joints=("elbow",))


@pytest.mark.slow
def test_moment_arm_report_at_the_ankle(tmp_path):
    """The ankle swept -40 to 20 deg: the muscles crossing it, their tendons
    over the ankle, against MyoLeg's; the triceps surae and the tibialis
    anterior within 2 cm everywhere, each on the right side."""
    pytest.importorskip("myo_sim")
    from hybrid.report.moment_arms import run_moment_arms, worst_differences
    rows = run_moment_arms("knee_flexion", tmp_path, joints=("ankle",))
    assert {r["joint"] for r in rows} == {"ankle"}
    worst = worst_differences(rows, "ankle")
    assert {"soleus", "gastrocnemius_medial", "tibialis_anterior",
            "peroneus_longus"} <= set(worst)
    for m in ("soleus", "gastrocnemius_medial", "gastrocnemius_lateral", "tibialis_anterior"):
        assert worst[m] < 2.0, (m, worst[m])
    assert all(r["hybrid_cm"] < 0 for r in rows if r["muscle"] == "soleus")  # plantarflexor
    assert all(r["hybrid_cm"] > 0 for r in rows if r["muscle"] == "tibialis_anterior")
    assert "Ankle excursion moment arms" in (tmp_path / "moment_arms.md").read_text()


def test_glb_animation_carries_the_render_surfaces(knee_run, tmp_path):
    pygltflib = pytest.importorskip("pygltflib")
    from hybrid.render.topology import from_results
    from hybrid.results import open_file
    out = tmp_path / "smooth.glb"
    assert main(["render", str(knee_run), "--out", str(out), "--frames", "0", "40"]) == 0
    g = pygltflib.GLTF2().load(str(out))
    blob = g.binary_blob()

    def read(acc_id):
        acc = g.accessors[acc_id]
        view = g.bufferViews[acc.bufferView]
        return np.frombuffer(blob, np.float32, acc.count * 3,
                             view.byteOffset + (acc.byteOffset or 0)).reshape(acc.count, 3)
    with open_file(knee_run) as f:
        topo = from_results(f)
        x40 = f["tissue/vert_pos"][40].astype(float)
        folds40 = topo.fold_frames(f["bodies/pos"][40], f["bodies/rot"][40])
    assert topo.folds  # the knee's fold plane travels with the file
    names = [m.name for m in g.meshes]
    for name in ("skin", "semitendinosus"):
        prim = g.meshes[names.index(name)].primitives[0]
        base = read(prim.attributes.POSITION)
        assert len(base) == len(topo.surfaces[name].vertices)
        moved = base + read(prim.targets[0]["POSITION"])
        assert np.allclose(moved, topo.carried(name, x40, folds40), atol=1e-5)


def test_mesh_sequence_carries_the_render_surfaces(knee_run, tmp_path):
    import trimesh
    from hybrid.render.topology import from_results
    from hybrid.results import open_file
    with open_file(knee_run) as f:
        topo = from_results(f)
        x = f["tissue/vert_pos"][3].astype(float)
        folds = topo.fold_frames(f["bodies/pos"][3], f["bodies/rot"][3])
    assert main(["render", str(knee_run), "--out", str(tmp_path / "s"), "--mesh-sequence",
                 "--frames", "3", "--quiet"]) == 0
    assert main(["render", str(knee_run), "--out", str(tmp_path / "c"), "--mesh-sequence",
                 "--frames", "3", "--surface", "cells", "--quiet"]) == 0
    smooth = trimesh.load(tmp_path / "s" / "frame_00003.ply", process=False)
    cells = trimesh.load(tmp_path / "c" / "frame_00003.ply", process=False)
    bones = sum(len(v) for v, _, _ in topo.bones.values())
    assert len(smooth.vertices) == sum(len(s.vertices) for s in topo.surfaces.values()) + bones
    assert len(cells.vertices) < len(smooth.vertices) / 5
    skin = topo.carried("skin", x, folds)  # the first part written: the skin, carried
    assert np.allclose(np.asarray(smooth.vertices)[:len(skin)], skin, atol=1e-5)


def test_results_file_carries_the_fold_planes(knee_run, tmp_path):
    """A results file keeps what the render surfaces' fold planes need (the
    joints' parents and segment ends): read back, the knee's plane is the
    simulator's; a file written before those attributes draws without one."""
    import shutil
    import h5py
    from hybrid.build import assemble
    from hybrid.render.topology import from_results, scene_folds
    from hybrid.results import open_file
    from hybrid.scene import load_scene
    with open_file(knee_run) as f:
        got = from_results(f).folds
    want = scene_folds(assemble(load_scene("knee_flexion")))
    assert [(p.parent, p.child) for p in got] == [(p.parent, p.child) for p in want] != []
    for a, b in zip(got, want):
        assert np.allclose(a.point, b.point) and np.allclose(a.normal, b.normal)
    old = tmp_path / "old.h5"
    shutil.copy(knee_run, old)
    with h5py.File(old, "a") as f:
        for g in f["joints"].values():
            for name in ("parent", "segment_end"):
                g.attrs.pop(name, None)
    with open_file(old) as f:
        assert from_results(f).folds == []
