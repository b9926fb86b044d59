"""Every script in scripts/ runs on a tiny case; the CLI's build command works."""

import json
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def run(*args, check=True):
    res = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    if check and res.returncode != 0:
        raise AssertionError(f"{args} failed ({res.returncode}):\n{res.stdout}\n{res.stderr}")
    return res


@pytest.mark.slow
def test_build_json_counts():
    res = run("-m", "hybrid", "build", "--json")
    counts = json.loads(res.stdout)
    assert set(counts) == {"bones", "muscles", "muscle_cells", "muscle_nodes", "fat_cells",
                           "fat_nodes", "shared_vertices"}


@pytest.mark.slow
def test_build_writes_meshes_and_overlay(tmp_path):
    run("scripts/build_tissues.py", "--out", str(tmp_path), "--format", "obj")
    assert (tmp_path / "slices.png").stat().st_size > 1000
    assert (tmp_path / "skin.obj").exists() and (tmp_path / "bone_femur.obj").exists()


@pytest.mark.parametrize("args, message", [
    (["build", "missing.h5"], "--tissues"),
    (["build", "missing.h5", "--tissues", "missing.json"], "does not exist"),
    (["build", "--slice-step", "0"], "--slice-step"),
])
def test_build_bad_input_is_one_line(args, message):
    res = run("-m", "hybrid", *args, check=False)
    assert res.returncode == 2
    assert message in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_make_phantom_script(tmp_path):
    run("scripts/make_phantom.py", "--out", str(tmp_path))
    assert (tmp_path / "phantom_labels.h5").exists()


def test_elastic_demo_script(tmp_path):
    run("scripts/elastic_demo.py", "--out", str(tmp_path / "d.h5"), "--duration", "0.004")
    assert (tmp_path / "d.h5").exists()


@pytest.mark.slow
def test_benchmark_script_json():
    res = run("scripts/benchmark.py", "--scales", "1", "--suite", "elastic", "--json")
    data = json.loads(res.stdout)
    row = data["scales"][0]
    assert {"scale", "ncell", "nvert", "force_ms", "step_ms", "peak_rss_mb"} <= set(row)
    assert {"paper", "symplectic", "implicit_iteration"} <= set(row["step_ms"])


@pytest.mark.slow
def test_knee_flexion_and_render_scripts(tmp_path):
    run("scripts/knee_flexion.py", "--scene", "single_muscle", "--duration", "0.01",
        "--out", str(tmp_path / "k.h5"), "--video", str(tmp_path / "k.mp4"))
    assert (tmp_path / "k.mp4").stat().st_size > 0
    run("scripts/render_run.py", str(tmp_path / "k.h5"), "--out", str(tmp_path / "k.png"),
        "--frames", "0", "1", "--colormap", "deformation", "--width", "160", "--height", "120")
    assert (tmp_path / "k.png").exists()


@pytest.mark.slow
def test_report_scripts_on_tiny_cases(tmp_path):
    run("scripts/report_error_vs_runtime.py", "--scenes", "single_muscle", "--quick", "--quiet",
        "--out", str(tmp_path / "evr"))
    assert (tmp_path / "evr" / "runs.csv").read_text().count("\n") > 5
    assert (tmp_path / "evr" / "error_vs_runtime.md").exists()
    run("scripts/report_stability.py", "--scenes", "single_muscle", "--steps", "3",
        "--out", str(tmp_path / "stab"))
    table = (tmp_path / "stab" / "stability.md").read_text()
    assert "single_muscle, implicit" in table


@pytest.mark.slow
def test_make_skeleton_script(tmp_path):
    import mujoco
    run("scripts/make_skeleton.py", "--out", str(tmp_path / "leg.xml"))
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "leg.xml"))
    assert m.njnt == 3
