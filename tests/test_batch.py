"""Many runs at once (hybrid.batch.run_many): the same numbers as one at a
time, in the order given, bad input refused before anything runs."""

import dataclasses

import h5py
import numpy as np
import pytest

from hybrid.batch import run_many
from hybrid.run import run_scene
from hybrid.scene import load_scene


def sweep():
    """A small parameter sweep: one scene with two activation starts, and another scene."""
    base = load_scene("single_muscle").with_overrides(duration=0.05)
    low = dataclasses.replace(base, activation=dataclasses.replace(base.activation, start=0.02))
    return [base, low, load_scene("fat_sleeve").with_overrides(duration=0.04)]


def test_runs_at_once_equal_runs_one_at_a_time(tmp_path):
    scenes = sweep()
    got = run_many(scenes, tmp_path / "many", workers=2, progress=False)
    assert [s["scene"] for s in got] == [s.name for s in scenes]
    for i, (scene, s) in enumerate(zip(scenes, got)):
        one = run_scene(scene, out=tmp_path / f"one{i}.h5", progress=False)
        assert s["peak_deg"] == one["peak_deg"] and s["final_deg"] == one["final_deg"]
        assert s["peak_tension_n"] == one["peak_tension_n"] and s["error"] == ""
        with h5py.File(s["results"], "r") as a, h5py.File(tmp_path / f"one{i}.h5", "r") as b:
            assert np.array_equal(a["tissue/vert_pos"][...], b["tissue/vert_pos"][...])
    # the two single-muscle runs differ (the sweep's parameter reached them)
    assert got[0]["peak_tension_n"] != got[1]["peak_tension_n"]
    assert sorted(p.name for p in (tmp_path / "many").iterdir()) == [
        "000_single_muscle.h5", "001_single_muscle.h5", "002_fat_sleeve.h5"]


def test_bad_input_is_refused_before_anything_runs(tmp_path):
    with pytest.raises(ValueError, match="unknown scene 'nosuch'"):
        run_many(["single_muscle", "nosuch"], tmp_path / "d", progress=False)
    assert not (tmp_path / "d").exists()
    with pytest.raises(TypeError, match="scene 1 is a int"):
        run_many(["single_muscle", 3], progress=False)
    (tmp_path / "f").write_text("x")
    with pytest.raises(ValueError, match="is a file; give a directory"):
        run_many(["single_muscle"], tmp_path / "f", progress=False)
    assert run_many([], progress=False) == []


def test_without_an_output_folder_no_file_is_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    s, = run_many([load_scene("single_muscle").with_overrides(duration=0.01)], workers=1,
                  progress=False)
    assert s["results"] is None and s["steps"] == 40 and list(tmp_path.iterdir()) == []
