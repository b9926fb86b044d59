"""Where files meet the program: special files refused before anything is
opened or replaced, the settling steps inside the work bound, the Python
API's scene argument, suffixes in any case."""

from __future__ import annotations

import dataclasses
import os
import stat

import numpy as np
import pytest

from hybrid.cli import main
from hybrid.outputs import check_paths
from hybrid.rules import InvalidValue
from hybrid.run import run_scene
from hybrid.scene import check_scene, load_scene


def test_an_output_that_is_a_fifo_or_a_device_is_refused(tmp_path, capsys):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    assert main(["simulate", "single_muscle", "--duration", "0.01", "--out", str(fifo)]) == 2
    err = capsys.readouterr().err
    assert "is a FIFO (named pipe); writing would replace it" in err
    assert stat.S_ISFIFO(fifo.stat().st_mode)  # still the user's pipe
    with pytest.raises(ValueError, match="is a character device; writing would replace it"):
        check_paths({}, {"--out": "/dev/null"})  # refused before anything is written


def test_an_input_that_is_a_fifo_is_refused_without_reading_it(tmp_path, capsys):
    """A FIFO would block the read forever: refused by name, at once."""
    fifo = tmp_path / "run.h5"
    os.mkfifo(fifo)
    for args in (["render", str(fifo), "--out", str(tmp_path / "a.png")],
                 ["export", str(fifo), "--opensim", str(tmp_path / "os")],
                 ["render", str(fifo), "--out", str(tmp_path / "a.glb")]):
        assert main(args) == 2
        err = capsys.readouterr().err
        assert f"results file {fifo} is a FIFO (named pipe), not a file" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5"]


def test_the_settling_steps_count_in_the_work_bound():
    sc = load_scene("single_muscle")
    sim = dataclasses.replace(sc.simulation, settle=60.0, dt=1e-7, duration=0.5)
    with pytest.raises(InvalidValue, match=r"\[simulation\] settle \+ duration over dt = "
                                           r"6\.05e\+08 steps is more than the limit"):
        check_scene(dataclasses.replace(sc, simulation=sim), "s.toml")


def test_run_scene_takes_a_scene_or_its_name(tmp_path):
    by_name = run_scene("single_muscle", progress=False, handle_signals=False)
    assert by_name["steps"] == 2000  # the shipped scene's 0.5 s at 0.25 ms
    path = tmp_path / "s.toml"
    path.write_text('[anatomy]\nsource = "single_muscle"\nfat = false\n'
                    '[simulation]\nduration = 0.01\n')
    summary = run_scene(str(path), progress=False, handle_signals=False)
    assert summary["steps"] == 10
    with pytest.raises(TypeError, match="run_scene takes a Scene"):
        run_scene(42)


def test_a_video_suffix_in_capitals_is_a_video(tmp_path, capsys):
    out = tmp_path / "V.MP4"
    assert main(["simulate", "single_muscle", "--duration", "0.02", "--video", str(out),
                 "--width", "64", "--height", "48", "--quiet"]) == 0
    assert out.stat().st_size > 0


def test_messages_name_the_right_thing(tmp_path, capsys):
    """A scene file's suffix in capitals, a CSV with a byte-order mark, a key
    written twice in a tissue table, a report's --out that is a file."""
    (tmp_path / "S.TOML").write_text('[anatomy]\nsource = "single_muscle"\nfat = false\n')
    assert load_scene(tmp_path / "S.TOML").anatomy.source == "single_muscle"
    from hybrid.formats.storage import read_table
    (tmp_path / "u.csv").write_text("\ufefftime,muscle\n0,0.5\n1,1\n", encoding="utf-8")
    t, cols, _ = read_table(tmp_path / "u.csv")
    assert list(cols) == ["muscle"] and t.tolist() == [0.0, 1.0]
    from hybrid.anatomy import load_table
    (tmp_path / "t.json").write_text('{"spacing_m": [0.005, 0.001, 0.001], '
                                     '"spacing_m": [0.005, 0.001, 0.001], "tissues": []}')
    with pytest.raises(ValueError, match=r"key\(s\) \['spacing_m'\] written twice"):
        load_table(tmp_path / "t.json")
    (tmp_path / "file").write_text("x")
    assert main(["report", "stability", "--out", str(tmp_path / "file"), "--quick"]) == 2
    assert "is a file; a report goes into a directory" in capsys.readouterr().err


@pytest.fixture(scope="module")
def good_results(tmp_path_factory):
    from hybrid.run import run_scene
    from hybrid.scene import load_scene
    path = tmp_path_factory.mktemp("good") / "r.h5"
    run_scene(load_scene("single_muscle").with_overrides(duration=0.02), out=path,
              progress=False)
    return path


def _damaged(src, dst, how):
    import shutil

    import h5py
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        if how == "vertex count":
            d = f["tissue/vert_pos"][()]
            del f["tissue/vert_pos"]
            f["tissue/vert_pos"] = d[:, :-1]
        elif how == "slot index":
            f["tissue/slot_vert"][0] = 10**6
        elif how == "bodies":
            d = f["bodies/pos"][()]
            del f["bodies/pos"]
            f["bodies/pos"] = d[:-1]
        elif how == "version text":
            f.attrs["schema_version"] = "five"
        elif how == "scene json":
            f.attrs["scene_json"] = "{not json"
        elif how == "muscle names":
            f["tissue"].attrs["muscle_names"] = "[1, 2]"
        elif how == "nan frame":
            f["tissue/vert_pos"][1, 3, 0] = np.nan
        elif how == "no joints":
            del f["joints"]
    return dst


@pytest.mark.parametrize("how, says", [
    ("vertex count", r"its tissue/vert_pos has shape \(5, 77, 3\), not \(5, 78, 3\)"),
    ("slot index", "its tissue/slot_vert indexes vertex 1000000 of 78"),
    ("bodies", r"its bodies/pos has shape \(4, 2, 3\), not \(5, 2, 3\)"),
    ("version text", "its schema_version is 'five', not a number"),
    ("scene json", "its scene_json attribute is not JSON"),
    ("muscle names", "its muscle_names are not all names"),
    ("nan frame", "its tissue/vert_pos is not finite at frame 1"),
    ("no joints", "it has no joints")])
def test_damaged_results_files_are_named_not_drawn(good_results, tmp_path, how, says):
    """A results file whose layout does not hold together is refused by every
    reader with one line naming the damage (issue: damaged results files)."""
    from hybrid.export import export_opensim
    from hybrid.render.draw import render_results
    from hybrid.results import open_results
    bad = _damaged(good_results, tmp_path / "bad.h5", how)
    for read in (lambda: open_results(bad), lambda: export_opensim(bad, tmp_path / "os"),
                 lambda: render_results(bad, tmp_path / "x.png", frames=[0], width=64,
                                        height=48)):
        with pytest.raises(ValueError, match=r"results file .*bad.h5 is damaged: " + says):
            read()
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "os").exists()


def test_a_name_at_the_file_systems_limit_has_a_legal_temporary(tmp_path):
    from hybrid.outputs import AtomicFile, temporary_name
    name = "r" * 250 + ".h5"  # 253 bytes: legal, its plain temporary would not be
    tmp = temporary_name(name)
    assert len(tmp.encode()) <= 255 and tmp.startswith(".rrr") and tmp.endswith(".partial")
    assert temporary_name("short.h5") == f".short.h5.{os.getpid()}.partial"
    with AtomicFile(tmp_path / name) as f:
        f.tmp.write_text("x")
    assert (tmp_path / name).read_text() == "x" and len(list(tmp_path.iterdir())) == 1


def test_tissue_names_are_file_names(tmp_path):
    import json

    from hybrid.anatomy import load_table
    from hybrid.data import path
    table = json.loads(path("phantom_tissues.json").read_text())
    table["tissues"][-1]["name"] = "m2/deep"
    bad = tmp_path / "t.json"
    bad.write_text(json.dumps(table))
    with pytest.raises(ValueError, match=r"name must be a name of 1 to 100 letters, digits, "
                                         r"'_', '-' or '.'.*got 'm2/deep'"):
        load_table(bad)


@pytest.mark.parametrize("what", ["zero voxel", "nan affine", "truncated", "1 km voxels",
                                  "1e-12 m voxels"])
def test_label_volume_geometry_is_checked(tmp_path, what):
    """A NIfTI with a voxel size of 0, a non-finite affine, its data cut short,
    or voxels outside 10 um to 1 m is refused in one line (not nibabel's
    traceback, not a build at 1 km)."""
    nib = pytest.importorskip("nibabel")
    from hybrid.anatomy import load_volume
    labels = np.zeros((8, 8, 8), np.int16)
    labels[2:6, 2:6, 2:6] = 1
    affine = np.diag([1.0, 1.0, 5.0, 1.0])
    if what == "zero voxel":
        affine[0, 0] = 0.0
    elif what == "nan affine":
        affine[1, 1] = np.nan
    elif what == "1 km voxels":
        affine[:3, :3] *= 1e6
    elif what == "1e-12 m voxels":
        affine[:3, :3] *= 1e-9
    img = nib.Nifti1Image(labels, affine if what not in ("zero voxel", "nan affine")
                          else np.diag([1.0, 1.0, 5.0, 1.0]))
    img.header.set_xyzt_units("mm")
    p = tmp_path / ("v.nii.gz" if what == "truncated" else "v.nii")
    nib.save(img, str(p))
    if what == "truncated":
        blob = p.read_bytes()
        p.write_bytes(blob[: len(blob) - 40])
    if what in ("zero voxel", "nan affine"):  # a header nibabel itself would not write
        import struct
        blob = bytearray(p.read_bytes())
        if what == "zero voxel":  # pixdim[1] and the sform's x scale
            struct.pack_into("<f", blob, 80, 0.0)
            struct.pack_into("<f", blob, 280, 0.0)
        else:  # the sform's y scale
            struct.pack_into("<f", blob, 300, float("nan"))
        p.write_bytes(bytes(blob))
    says = {"zero voxel": "singular|not a readable|cannot be read",
            "nan affine": "not finite|not a readable|cannot be read",
            "truncated": "truncated or damaged|not a readable",
            "1 km voxels": r"spacing must be 3 numbers in \[1e-05, 1\] m",
            "1e-12 m voxels": r"spacing must be 3 numbers in \[1e-05, 1\] m"}[what]
    with pytest.raises(ValueError, match=says):
        load_volume(p)


# -- full disks, whole outputs, what runs ---------------------------------------
import contextlib
import pathlib
import subprocess
import sys


@contextlib.contextmanager
def _small_tmpfs(tmp_path, size="200k"):
    """A tmpfs of ``size`` mounted at a fresh directory (skips where this
    machine does not let the tests mount one: not root, no mount)."""
    where = tmp_path / "tmpfs"
    where.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                         capture_output=True, text=True)
    if res.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {res.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "hybrid", *args], capture_output=True,
                          text=True, timeout=600)


@pytest.mark.slow
def test_full_disk_ends_with_its_own_status_and_leaves_nothing(tmp_path):
    from hybrid.outputs import EXIT_WRITE
    small = tmp_path / "small.h5"
    assert run_scene(load_scene("single_muscle").with_overrides(duration=0.01), out=small,
                     progress=False)["error"] == ""
    with _small_tmpfs(tmp_path) as disk:
        res = _cli("simulate", "single_muscle", "--duration", "0.5", "--out",
                   str(disk / "r.h5"), "--quiet")
        assert res.returncode == EXIT_WRITE, res.stderr
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and "No space left on device" in lines[0] and "r.h5" in lines[0]
        assert not any(disk.iterdir())  # no results file, no .partial
        (disk / "fill").write_bytes(b"\0" * 190_000)
        res = _cli("export", str(small), "--opensim", str(disk / "os"))
        assert res.returncode == EXIT_WRITE, res.stderr
        errors = [ln for ln in res.stderr.splitlines() if "error:" in ln]
        assert len(errors) == 1 and "No space left on device" in errors[0]
        assert sorted(p.name for p in disk.iterdir()) == ["fill"]  # no half export


def test_duration_is_a_whole_number_of_steps_and_the_file_says_so(tmp_path):
    import logging
    import h5py
    from hybrid.progress import log
    said = []
    handler = logging.Handler()
    handler.emit = lambda record: said.append(record.getMessage())
    log.addHandler(handler)
    try:
        scene = load_scene("single_muscle").with_overrides(duration=0.0015, dt=0.001)
        s = run_scene(scene, out=tmp_path / "r.h5", progress=False)
    finally:
        log.removeHandler(handler)
    assert any("not a whole number of steps" in m and "running 2 steps" in m for m in said)
    assert s["steps"] == 2
    with h5py.File(tmp_path / "r.h5") as f:
        assert f.attrs["duration"] == pytest.approx(0.002) and f["time"][-1] == pytest.approx(0.002)


def test_an_output_that_the_scene_reads_is_refused(tmp_path, capsys):
    ex = tmp_path / "ex.csv"
    ex.write_text("time,muscle\n0,1\n1,1\n")
    (tmp_path / "s.toml").write_text('[anatomy]\nsource = "single_muscle"\nfat = false\n'
                                     '[activation]\nexcitations = "ex.csv"\n'
                                     '[simulation]\nduration = 0.01\n')
    before = ex.read_bytes()
    assert main(["simulate", str(tmp_path / "s.toml"), "--out", str(ex), "--quiet"]) == 2
    assert "--out" in capsys.readouterr().err and ex.read_bytes() == before
    with pytest.raises(ValueError, match=r"\[activation\] excitations"):
        run_scene(load_scene(tmp_path / "s.toml"), video=ex, progress=False)


def test_a_report_or_export_that_fails_leaves_no_directory(tmp_path, monkeypatch):
    from hybrid.export import export_opensim
    small = tmp_path / "small.h5"
    run_scene(load_scene("single_muscle").with_overrides(duration=0.01), out=small,
              progress=False)
    import hybrid.export as ex
    calls = []

    def failing(path, *a, **k):  # the third file fails to be written
        calls.append(path)
        if len(calls) == 3:
            raise OSError(28, "No space left on device")
        return real(path, *a, **k)
    real = ex.write_storage
    monkeypatch.setattr(ex, "write_storage", failing)
    with pytest.raises(OSError):
        export_opensim(small, tmp_path / "os")
    assert not (tmp_path / "os").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".partial")]


# -- damaged results files, fuzzed -----------------------------------------------
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

MUTATIONS = ("drop", "shorten", "retype", "nan", "garbage_attr", "drop_attr", "truncate")


@pytest.fixture(scope="module")
def fuzz_source(tmp_path_factory):
    import h5py
    path = tmp_path_factory.mktemp("fuzz") / "run.h5"
    run_scene(load_scene("single_muscle").with_overrides(duration=0.01), out=path,
              progress=False)
    keys, attrs = [], []
    with h5py.File(path) as f:
        f.visititems(lambda k, o: keys.append(k) if isinstance(o, h5py.Dataset) else None)
        attrs = [("/", a) for a in f.attrs] + [("tissue", a) for a in f["tissue"].attrs]
    return path, sorted(keys), attrs


def _damage(path, mutation, key, attr):
    import h5py
    if mutation == "truncate":
        data = path.read_bytes()
        path.write_bytes(data[:len(data) // 2])
        return
    with h5py.File(path, "a") as f:
        if mutation == "drop":
            del f[key]
        elif mutation in ("shorten", "retype", "nan"):
            d = f[key][()]
            del f[key]
            if mutation == "shorten":
                f[key] = d[:max(len(d) - 1, 0)] if d.ndim else d
            elif mutation == "retype":
                f[key] = np.array([b"x"] * max(d.size, 1))
            else:
                f[key] = np.full(d.shape, np.nan) if d.dtype.kind in "fiu" else d
        else:
            group, name = attr
            if mutation == "drop_attr":
                del f[group].attrs[name]
            else:
                f[group].attrs[name] = "{not json"


@pytest.mark.slow
@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_a_damaged_results_file_is_drawn_or_named(fuzz_source, tmp_path, data):
    """Every damage (a dataset dropped, shortened, retyped or NaN; an
    attribute dropped or garbage; the file truncated) ends in exit 0 with a
    finite output or exit 2 with one line, never a traceback."""
    import contextlib
    import io
    import shutil
    src, keys, attrs = fuzz_source
    mutation = data.draw(st.sampled_from(MUTATIONS))
    key = data.draw(st.sampled_from(keys))
    attr = data.draw(st.sampled_from(attrs))
    import tempfile
    case = pathlib.Path(tempfile.mkdtemp(dir=tmp_path))
    path = case / "run.h5"
    shutil.copy(src, path)
    _damage(path, mutation, key, attr)
    for cmd, out in ((["render", str(path), "--out", str(case / "s.png"), "--frames", "0",
                       "--width", "64", "--height", "48", "--quiet"], case / "s.png"),
                     (["export", str(path), "--opensim", str(case / "os")], case / "os")):
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(cmd)
        lines = [ln for ln in err.getvalue().splitlines() if not ln.startswith("hybrid: ")]
        assert rc in (0, 2), (mutation, key, attr, cmd[0], err.getvalue())
        if rc == 2:
            assert len(lines) == 1 and "error:" in lines[0], (mutation, key, err.getvalue())
        else:
            assert out.exists(), (mutation, key, cmd[0])
