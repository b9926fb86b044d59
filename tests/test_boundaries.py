"""Every boundary holds: bad input, interruptions, the user's own files.

Property tests generate scene files and label volumes / tissue tables with
wrong types, shapes, non-finite and out-of-range values and require, for
every one, a clean run or exit status 2 with one line naming the key: never
a traceback, a NaN in a results file, or a half-written file. Signal tests
stop a real ``hybrid simulate`` subprocess.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import os
import signal
import subprocess
import sys
import time
import tomllib

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybrid.cli import main
from hybrid.rules import rules_of
from hybrid.scene import SCENE_DIR, SECTIONS, JointSettings, load_scene, parse_scene

BASE = tomllib.loads((SCENE_DIR / "single_muscle.toml").read_text())
# the template's step pinned (the bounds below count steps and frames of it)
BASE["simulation"].update(dt=0.001, substeps=4)
BASE["output"]["frame_every"] = 5
#: examples per fuzz test: 40, the same ones every run (CI); set
#: HYBRID_FUZZ_EXAMPLES=2000 for a long, randomized hunt
_HUNT = int(os.environ.get("HYBRID_FUZZ_EXAMPLES", "0"))
FUZZ = settings(max_examples=_HUNT or 40, deadline=None, derandomize=not _HUNT,
                database=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                      HealthCheck.too_slow])


# -- helpers ---------------------------------------------------------------
def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def write_toml(path, data: dict) -> None:
    lines = [f"{k} = {toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for sec, body in data.items():
        if isinstance(body, dict):
            lines.append(f"[{sec}]")
            lines += [f"{k} = {toml_value(v)}" for k, v in body.items()]
    path.write_text("\n".join(lines) + "\n")


def cli(capsys, *args):
    """``hybrid ARGS`` in this process: (status, stdout, stderr lines). An
    exception escaping ``main`` (a traceback for the user) fails the test."""
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, [ln for ln in err.splitlines() if ln.strip()]


def assert_clean_results(path) -> None:
    """A finished results file: complete, no non-finite value anywhere, strict JSON."""
    with h5py.File(path, "r") as f:
        assert bool(f.attrs["complete"]) and f.attrs["error"] == ""
        for key in ("scene_json", "info_json"):
            json.loads(f.attrs[key], parse_constant=lambda c: pytest.fail(f"{key} has {c}"))

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and obj.dtype.kind == "f":
                assert np.isfinite(obj[()]).all(), name
        f.visititems(visit)


#: the tables a scene file has: its sections, and the (single-muscle) knee's [joints.knee]
TABLES = {**SECTIONS, "joints.knee": JointSettings}


def defaults(section: str) -> dict:
    return {f.name: f.default for f in dataclasses.fields(TABLES[section])}


def flexible(section: str, key: str) -> bool:
    """Keys declared ``object`` take more than one type (a word or a list, a word or a number)."""
    return {f.name: f.type for f in dataclasses.fields(TABLES[section])}[key] == "object"


KEYS = sorted((sec, key) for sec in TABLES for key in defaults(sec))


def set_value(scene: dict, sec: str, key: str, value) -> None:
    """``scene[sec][key] = value`` (``sec`` ``joints.knee``: into ``scene["joints"]["knee"]``)."""
    if sec.startswith("joints."):
        scene.setdefault("joints", {}).setdefault(sec.split(".", 1)[1], {})[key] = value
    else:
        scene.setdefault(sec, {})[key] = value


def wrong_values(default):
    """Values of the wrong type or shape for a key with this default (never valid)."""
    if isinstance(default, bool):
        return st.sampled_from(["yes", 1, 0.5, [True], {"a": 1}])
    if isinstance(default, (int, float)):
        return st.sampled_from(["1", True, [1.0], {"a": 1}, math.nan])
    if isinstance(default, tuple):
        return st.sampled_from([5.0, "x", [1.0], [[1.0, 2.0, 3.0]], [math.nan, 1.0],
                                [["a", 1.0]], {"a": 1}])
    return st.sampled_from([3, 1.5, True, [1, 2], {"a": 1}, "no_such_option"])


def plausible_values(section: str, key: str):
    """Values of the right type near the default, or another of the allowed words."""
    d = defaults(section)[key]
    rule = rules_of(TABLES[section])[key]
    if isinstance(d, bool):
        return st.booleans()
    if isinstance(d, (int, float)) and math.isfinite(d):
        scaled = st.sampled_from([0.1, 0.5, 0.9, 2.0, 10.0]).map(lambda f: type(d)(d * f)
                                                                  if d else f)
        return scaled
    if hasattr(rule, "options"):
        return st.sampled_from(rule.options)
    if key == "range_deg":
        return st.sampled_from([(-10.0, 150.0), (0.0, 90.0), (-5.0, 0.0)])
    if isinstance(d, tuple):
        return st.sampled_from([((0.0, 0.0),), ((0.0, 0.0), (0.002, 30.0)), ((0.0, 10.0),)])
    return st.sampled_from(["all", "none", "contractile", ["muscle"], ["nope"]])


def odd_values():
    """Values that may or may not be valid for a key: huge, negative, zero, infinite."""
    return st.sampled_from([0, -1, -1e6, 1e300, math.inf, -math.inf, 1e-300, 2**40, 0.5,
                            [0.0, 0.0], [[0.0, 0.0]], [], ""])


# -- scene files ---------------------------------------------------------------
@FUZZ
@given(data=st.data())
def test_fuzzed_scene_files_end_cleanly(tmp_path, capsys, data):
    """Every generated scene gives exit 0 (a finished, finite results file), 1
    (a typed divergence, one line) or 2 (one line naming the key). Values of
    the wrong type, shape or NaN must give 2."""
    scene = json.loads(json.dumps(BASE))
    changed = {}
    for _ in range(data.draw(st.integers(1, 2), label="n keys")):
        sec, key = data.draw(st.sampled_from(KEYS), label="key")
        kind = data.draw(st.sampled_from(["wrong", "odd", "plausible", "plausible"]),
                         label="kind")
        wrong = kind == "wrong" and not flexible(sec, key)
        value = data.draw(wrong_values(defaults(sec)[key]) if wrong else
                          odd_values() if kind != "plausible" else plausible_values(sec, key),
                          label="value")
        set_value(scene, sec, key, value)
        changed[sec, key] = wrong
    path = tmp_path / "fuzz.toml"
    write_toml(path, scene)
    out = tmp_path / "fuzz.h5"
    out.unlink(missing_ok=True)
    rc, stdout, err = cli(capsys, "simulate", path, "--duration", "0.003", "--out", out,
                          "--quiet")
    assert rc in (0, 1, 2), (rc, err)
    if any(changed.values()):
        assert rc == 2, (changed, scene, stdout, err)
    if rc == 2:
        assert len(err) == 1 and "Traceback" not in err[0], err
        if any(changed.values()):  # a value no rule admits: that key is named
            assert any(key in err[0] for _, key in changed), (changed, err)
        else:  # a refusal from further in (a step past its limit): it names a setting
            assert re.search(r"\b(" + "|".join(k for _, k in KEYS) + r")\b", err[0]), err
        assert not out.exists()
    elif rc == 1:
        assert len(err) == 1 and "simulation diverged" in err[0], err
    else:
        assert err == []
        assert_clean_results(out)


@pytest.mark.parametrize("section, key, value, message", [
    ("simulation", "dt", math.nan, "[simulation] dt must be a number in [1e-07, 0.1] s, got nan"),
    ("simulation", "duration", math.inf, "[simulation] duration must be a number in (0, 3600]"),
    ("simulation", "duration", 3000.0, "6e+05 frames, more than the limit of 100,000"),
    ("joints.knee", "range_deg", 5.0, "[joints.knee] range_deg must be left out or a list of 2"),
    ("joints.knee", "range_deg", [90.0, 10.0], "in increasing order"),
    ("joints.knee", "initial_deg", 150.0, "outside range_deg [-5, 135]"),
    ("joints.knee", "drive_deg", [[0.0, 0.0], [0.0, 10.0]], "x increasing"),
    ("activation", "floor", "0.5", "[activation] floor must be a number in (0, 1], got '0.5'"),
    ("anatomy", "slice_step", 1000, "[anatomy] slice_step must be an integer in [1, 50]"),
    ("anatomy", "fat_rays", 10**6, "in [3, 64]"),
    ("output", "frame_every", 0, "[output] frame_every must be an integer in [1, 1e+06]"),
    ("simulation", "substeps", 2.5, "must be an integer"),
    ("simulation", "riding_velocity", "late",
     "[simulation] riding_velocity must be one of 'auto', 'extrapolated', 'start', got 'late'"),
    ("materials", "contact_bone_spacing", 0.0,
     "[materials] contact_bone_spacing must be a number in [0.0005, 0.02] m, got 0.0"),
])
def test_scene_values_are_refused_with_the_key_named(section, key, value, message):
    data = json.loads(json.dumps(BASE))
    set_value(data, section, key, value)
    with pytest.raises(ValueError) as e:
        parse_scene(data, "s.toml")
    assert message in str(e.value)
    assert str(e.value).startswith("s.toml: ")


def test_work_limits_name_the_limit():
    data = json.loads(json.dumps(BASE))
    data["simulation"].update(dt=1e-6, duration=20.0)
    with pytest.raises(ValueError, match=r"2e\+07 steps is more than the limit of 10,000,000"):
        parse_scene(data, "s.toml")
    data["simulation"].update(dt=1e-5, duration=20.0, substeps=1000)
    with pytest.raises(ValueError, match=r"2e\+09 elastic steps is more than the limit"):
        parse_scene(data, "s.toml")


def test_infinite_hold_is_valid_and_strict_json(tmp_path):
    sc = load_scene("knee_flexion")
    assert math.isinf(sc.activation.hold)
    text = sc.to_json()
    d = json.loads(text, parse_constant=lambda c: pytest.fail(c))
    assert d["activation"]["hold"] == "inf"
    # the string reads back as infinity
    assert math.isinf(parse_scene({"activation": {"hold": "inf"}}).activation.hold)


# -- command-line options ----------------------------------------------------
@pytest.mark.parametrize("args, message", [
    (["simulate", "single_muscle", "--dt", "nan"], "argument --dt: must be a number"),
    (["simulate", "single_muscle", "--duration", "inf"], "argument --duration"),
    (["simulate", "single_muscle", "--substeps", "1e9"], "argument --substeps"),
    (["simulate", "single_muscle", "--width", "100000", "--video", "v.mp4"],
     "argument --width: must be an integer in [16, 4096]"),
    (["simulate", "single_muscle", "--width", "161", "--video", "{tmp}/v.mp4"],
     "--width must be even"),
    (["render", "r.h5", "--out", "x.png", "--height", "0"], "argument --height"),
    (["report", "stability", "--steps", "0"], "argument --steps: must be an integer in [1"),
    (["build", "--rays", "100000"], "argument --rays: must be left out or an integer in [3, 64]"),
    (["build", "--muscle-order", "2"], "argument --muscle-order"),
    (["build", "--merge-distance", "-1"], "argument --merge-distance"),
])
def test_bad_options_are_one_line(capsys, tmp_path, args, message):
    rc, out, err = cli(capsys, *[a.replace("{tmp}", str(tmp_path)) for a in args])
    assert rc == 2 and len(err) == 1 and message in err[0], err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, message", [
    (["simulate", "{bin}.toml"], "is not valid TOML text"),
    (["simulate", "{dir}.toml"], "is not a file"),
    (["build", "{run}", "--tissues", "{run}"], "is not valid JSON text"),
    (["build", "{run}", "--tissues", "{dir}.toml"], "is a directory"),
    (["render", "{run}", "--out", "{run}", "--mesh-sequence"], "is a file; a mesh sequence"),
    (["render", "{run}", "--out", "{tmp}/x.png", "--frames", "-1"], "outside the run"),
    (["render", "{run}", "--out", "{tmp}/v.mp4", "--width", "33"], "--width must be even"),
])
def test_odd_files_are_one_line(capsys, tmp_path, args, message):
    """Files of the wrong kind where a file is expected: one line, nothing written."""
    run = tmp_path / "r.h5"
    assert cli(capsys, "simulate", "single_muscle", "--duration", "0.01", "--out", run,
               "--quiet")[0] == 0
    (tmp_path / "bin.toml").write_bytes(run.read_bytes()[:4096])
    (tmp_path / "dir.toml").mkdir()
    before = sorted(tmp_path.iterdir())
    sub = {"{bin}": str(tmp_path / "bin"), "{dir}": str(tmp_path / "dir"), "{run}": str(run),
           "{tmp}": str(tmp_path)}
    for k, v in sub.items():
        args = [a.replace(k, v) for a in args]
    rc, out, err = cli(capsys, *args)
    assert rc == 2 and len(err) == 1 and message in err[0], err
    assert sorted(tmp_path.iterdir()) == before


def test_stability_map_refuses_zero_steps(tmp_path):
    from hybrid.report.stability import run_map
    with pytest.raises(ValueError, match="from 1 to"):
        run_map(("single_muscle",), tmp_path, steps=0)


# -- the user's files ----------------------------------------------------------
def test_output_that_is_the_input_is_refused(capsys, tmp_path):
    scene = tmp_path / "mine.toml"
    write_toml(scene, BASE)
    before = scene.read_bytes()
    rc, _, err = cli(capsys, "simulate", scene, "--out", scene, "--duration", "0.002")
    assert rc == 2 and "is the scene file being read" in err[0]
    assert scene.read_bytes() == before
    rc, _, err = cli(capsys, "simulate", "single_muscle", "--out", tmp_path / "a.mp4",
                     "--video", tmp_path / "a.mp4", "--duration", "0.002")
    assert rc == 2 and "are the same file" in err[0] and not (tmp_path / "a.mp4").exists()
    rc, _, err = cli(capsys, "simulate", "single_muscle", "--out", tmp_path, "--duration", "0.002")
    assert rc == 2 and "is an existing directory" in err[0]


def test_bad_video_settings_leave_an_existing_results_file_alone(capsys, tmp_path):
    out = tmp_path / "r.h5"
    assert cli(capsys, "simulate", "single_muscle", "--duration", "0.005", "--out", out,
               "--quiet")[0] == 0
    before = out.read_bytes()
    rc, _, err = cli(capsys, "simulate", "single_muscle", "--duration", "0.005", "--out", out,
                     "--video", tmp_path / "v.mp4", "--camera", "side", "--width", "33")
    assert rc == 2 and "--width must be even" in err[0]
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5"]


def test_a_crash_keeps_the_previous_good_file(tmp_path, monkeypatch):
    """An unexpected error mid-run drops the unfinished files; the old ones stay."""
    from hybrid import coupling
    from hybrid.run import run_scene
    out, video = tmp_path / "r.h5", tmp_path / "r.mp4"
    sc = load_scene("single_muscle").with_overrides(duration=0.01)
    run_scene(sc, out=out, video=video, progress=False, width=64, height=48)
    before = out.read_bytes(), video.read_bytes()
    step = coupling.HybridSimulator.step

    def failing(self):
        if self.steps == 5:
            raise RuntimeError("disk on fire")
        step(self)
    monkeypatch.setattr(coupling.HybridSimulator, "step", failing)
    with pytest.raises(RuntimeError, match="disk on fire"):
        run_scene(sc, out=out, video=video, progress=False, width=64, height=48)
    assert (out.read_bytes(), video.read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5", "r.mp4"]


def test_a_non_finite_frame_is_never_stored(tmp_path, monkeypatch):
    from hybrid import coupling
    from hybrid.run import run_scene
    step = coupling.HybridSimulator.step

    def poisoned(self):
        step(self)
        if self.steps >= 27:
            self.last_tissue_torques = np.array([math.nan])
    monkeypatch.setattr(coupling.HybridSimulator, "step", poisoned)
    out = tmp_path / "r.h5"
    s = run_scene(load_scene("single_muscle").with_overrides(duration=0.05), out=out,
                  progress=False)
    assert "non-finite" in s["error"] and "tissue_torque" in s["error"] and "step 40" in s["error"]
    with h5py.File(out, "r") as f:
        assert not f.attrs["complete"] and "tissue_torque" in f.attrs["error"]
        assert np.isfinite(f["joints/knee/tissue_torque"][()]).all()
        assert f["time"].shape[0] == 2  # frames at steps 0 and 20; the one at 40 is refused


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_divergence_in_the_first_step_is_typed_with_a_results_file(capsys, tmp_path, backend):
    """The numba kernels' warm-up step at build time diverges too: still the
    typed error (exit 1), one line on stderr, and a results file."""
    if backend == "numba":
        pytest.importorskip("numba")
    data = json.loads(json.dumps(BASE))
    data["materials"] = {"passive_modulus_pa": 1e8, "active_modulus_pa": 1e8}
    data["simulation"].update(dt=0.01, substeps=1, check_dt=False, backend=backend)
    path = tmp_path / "div.toml"
    write_toml(path, data)
    rc, out, err = cli(capsys, "simulate", path, "--out", tmp_path / "d.h5", "--quiet")
    assert rc == 1 and len(err) == 1 and "simulation diverged" in err[0], err
    assert "diverged" not in out and "WARNING" not in out
    with h5py.File(tmp_path / "d.h5", "r") as f:
        assert not f.attrs["complete"] and "diverged" in f.attrs["error"]


def test_json_summary_is_strict(capsys):
    rc, out, err = cli(capsys, "simulate", "single_muscle", "--duration", "0.002", "--json",
                       "--quiet")
    assert rc == 0
    d = json.loads(out, parse_constant=lambda c: pytest.fail(c))
    assert d["steps"] == 8 and d["stopped_by"] == ""  # 2 ms at 0.25 ms


# -- label volumes and tissue tables -------------------------------------------
def small_limb():
    """12 slices of 41 x 41 px (1 mm): a fat disk, a bone, two muscles."""
    n = 41
    yy, xx = np.mgrid[0:n, 0:n]
    labels = np.zeros((12, n, n), np.uint8)
    labels[:, (xx - 20) ** 2 + (yy - 20) ** 2 <= 19 ** 2] = 1
    labels[:, (xx - 30) ** 2 + (yy - 20) ** 2 <= 6 ** 2] = 20
    labels[:, (xx - 10) ** 2 + (yy - 20) ** 2 <= 6 ** 2] = 21
    labels[:, (xx - 20) ** 2 + (yy - 20) ** 2 <= 4 ** 2] = 10
    table = {"spacing_m": [0.005, 0.001, 0.001], "origin_m": [-0.02, -0.02, 0.0],
             "tissues": [{"label": 1, "name": "fat", "kind": "fat", "order": 12},
                         {"label": 10, "name": "bone", "kind": "bone", "order": 8},
                         {"label": 20, "name": "m1", "kind": "muscle", "origin": "bone",
                          "insertion": "bone", "order": 6, "contractile": True},
                         {"label": 21, "name": "m2", "kind": "muscle", "origin": "bone",
                          "insertion": "bone", "order": 5}]}
    return labels, table


TABLE_KEYS = ["label", "name", "kind", "order", "origin", "insertion", "contractile", "tendon",
              "origin_tendon"]
BAD_ENTRY_VALUES = [None, -3, 0, 2.5, 10**12, "", "x" * 500, True, [1], {"a": 1}, math.nan,
                    "bone", "fat", 64, 65, 3, 9,
                    # tendon paths: a point, a cylinder and a point, a zero axis, no such bone
                    [["bone", [0.0, 0.0, 0.01]]],
                    [["bone", [0.0, 0.0, 0.01], 0.005, [1, 0, 0], [0, 0.05, 0.01]],
                     ["bone", [0.0, 0.01, 0.0]]],
                    [["bone", [0.0, 0.0, 0.01], 0.005, [0, 0, 0], [0, 0.05, 0]],
                     ["bone", [0, 0, 0]]],
                    [["nobone", [0, 0, 0]]]]


def volume_mutations():
    return st.sampled_from(["float", "bool", "2d", "4d", "negative", "empty", "unknown_label",
                            "one_slice", "int64_huge_label", "none"])


def mutate_volume(labels, how):
    if how == "float":
        return labels.astype(np.float32)
    if how == "bool":
        return labels > 0
    if how == "2d":
        return labels[0]
    if how == "4d":
        return labels[None]
    if how == "negative":
        x = labels.astype(np.int16)
        x[0, 0, 0] = -5
        return x
    if how == "empty":
        return labels[:0]
    if how == "unknown_label":
        x = labels.copy()
        x[3, 20, 20] = 99
        return x
    if how == "one_slice":
        return labels[:1]
    if how == "int64_huge_label":
        x = labels.astype(np.int64)
        x[3, 20, 20] = 2**40
        return x
    return labels


@FUZZ
@given(data=st.data())
def test_fuzzed_label_volumes_and_tables_end_cleanly(tmp_path, capsys, data):
    labels, table = small_limb()
    if data.draw(st.booleans(), label="change the volume"):
        labels = mutate_volume(labels, data.draw(volume_mutations(), label="volume"))
    for _ in range(data.draw(st.sampled_from([0, 0, 1, 2]), label="n entry changes")):
        i = data.draw(st.integers(0, len(table["tissues"]) - 1), label="entry")
        key = data.draw(st.sampled_from(TABLE_KEYS + ["colour"]), label="key")
        table["tissues"][i][key] = data.draw(st.sampled_from(BAD_ENTRY_VALUES), label="value")
    geo = data.draw(st.sampled_from(["keep"] * 5 + ["scalar", "nan", "zero", "short",
                                                    "strings"]), label="geometry")
    table["spacing_m"] = {"keep": table["spacing_m"], "scalar": 0.001, "nan": [math.nan] * 3,
                          "zero": [0.0, 0.001, 0.001], "short": [0.005, 0.001],
                          "strings": ["a", "b", "c"]}[geo]
    np.save(tmp_path / "v.npy", labels)
    (tmp_path / "t.json").write_text(json.dumps(table))
    step = data.draw(st.sampled_from(["1", "2", "5", "11", "12", "50"]), label="slice step")
    rc, out, err = cli(capsys, "build", tmp_path / "v.npy", "--tissues", tmp_path / "t.json",
                       "--json", "--slice-step", step)
    assert rc in (0, 2), (rc, err)
    if rc == 2:
        assert len(err) == 1 and err[0].startswith("hybrid build: error: "), err
    else:
        counts = json.loads(out, parse_constant=lambda c: pytest.fail(c))
        assert counts["bones"] >= 1


def test_unbounded_orders_and_volumes_are_refused(tmp_path, capsys):
    labels, table = small_limb()
    table["tissues"][1]["order"] = 100000
    np.save(tmp_path / "v.npy", labels)
    (tmp_path / "t.json").write_text(json.dumps(table))
    rc, _, err = cli(capsys, "build", tmp_path / "v.npy", "--tissues", tmp_path / "t.json")
    assert rc == 2 and "order must be left out or an integer in [3, 64]" in err[0]
    from hybrid.anatomy.volume import MAX_AXIS, LabelVolume
    big = np.lib.stride_tricks.as_strided(np.zeros(1, np.uint8), (MAX_AXIS + 1, 2, 2),
                                          (0, 0, 0))
    with pytest.raises(ValueError, match=f"1 to {MAX_AXIS} voxels"):
        LabelVolume(big, np.full(3, 1e-3), np.zeros(3))


# -- signals ---------------------------------------------------------------
def _start(tmp_path, *extra):
    cmd = [sys.executable, "-m", "hybrid", "simulate", "single_muscle", "--duration", "100",
           "--out", str(tmp_path / "r.h5"), "--quiet", *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    # the loop has begun once the results file's temporary name exists
    for _ in range(600):
        if any(p.name.endswith(".partial") for p in tmp_path.iterdir()):
            break
        if proc.poll() is not None:
            pytest.fail(f"simulate ended early: {proc.communicate()}")
        time.sleep(0.1)
    time.sleep(3.0)  # the first steps taken, even on a loaded machine
    return proc


@pytest.mark.slow
@pytest.mark.parametrize("sig, group", [(signal.SIGINT, True), (signal.SIGTERM, False)])
def test_signals_stop_a_run_with_one_line_and_the_frames_so_far(tmp_path, sig, group):
    """SIGINT to the whole process group (a Ctrl-C at the terminal: ffmpeg
    would get it too, were it not in its own session) and SIGTERM to the
    process: exit 128 + signal, one line, results and video finished with the
    frames so far, ``complete = false`` and the reason."""
    proc = _start(tmp_path, "--video", str(tmp_path / "r.mp4"), "--width", "64",
                  "--height", "48")
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    name = signal.Signals(sig).name
    assert proc.returncode == 128 + sig, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"interrupted by {name}" in lines[0], err
    assert "Traceback" not in err and out == ""
    with h5py.File(tmp_path / "r.h5", "r") as f:
        assert not f.attrs["complete"]
        assert f.attrs["error"].startswith(f"interrupted by {name} at step")
        nframe = f["time"].shape[0]
        assert nframe > 0 and f.attrs["steps"] > 0 and f.attrs["wall_time_s"] > 0
        assert np.isfinite(f["tissue/vert_pos"][()]).all()
    assert f"{nframe} frames written" in lines[0]
    import imageio_ffmpeg
    frames = imageio_ffmpeg.read_frames(str(tmp_path / "r.mp4"))
    next(frames)
    assert sum(1 for _ in frames) == nframe
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5", "r.mp4"]
