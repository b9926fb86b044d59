"""The package installs like a library: the wheel holds every file a shipped
scene reads, and a wheel installed into a fresh virtual environment runs the
main job from a directory outside the checkout."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import venv
import zipfile

import pytest

from hybrid import __version__, data
from hybrid.anatomy import source
from hybrid.cli import main
from hybrid.scene import list_scenes, load_scene

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> pathlib.Path:
    """``pip wheel --no-deps`` of the checkout (pip's own isolated build)."""
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(out),
                    str(ROOT)], check=True, capture_output=True, text=True)
    (path,) = out.glob("hybrid-*.whl")
    return path


def _scene_files(name: str) -> set[str]:
    """The package files a shipped scene reads, relative to ``hybrid/data``."""
    scene = load_scene(name)
    read = [*source(scene.anatomy.source).paths(), *map(pathlib.Path, scene.input_files().values())]
    return {f"scenes/{name}.toml"} | {str(p.resolve().relative_to(data.root().resolve()))
                                      for p in read}


@pytest.mark.slow
def test_wheel_holds_every_file_a_shipped_scene_reads(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    needed = set().union(*(_scene_files(n) for n in list_scenes()))
    assert {"scenes/knee_flexion.toml", "myoleg_labels.h5", "myoleg_tissues.json",
            "motions/gait10dof18musc_walk_IK.mot"} <= needed
    needed |= set(data.shipped())  # the MJCF skeleton and NOTICE as well
    missing = sorted(f for f in needed if f"hybrid/data/{f}" not in names)
    assert not missing
    assert f"hybrid-{__version__}.dist-info/licenses/NOTICE" in names
    assert f"hybrid-{__version__}.dist-info/licenses/LICENSE" in names
    assert not [n for n in names if n.startswith(("tests/", "scripts/", "docs/"))]


def test_notice_in_the_package_is_the_repositorys():
    assert data.path("NOTICE").read_text() == (ROOT / "NOTICE").read_text()


@pytest.mark.slow
def test_wheel_installed_in_a_fresh_environment_runs_the_knee_elsewhere(wheel, tmp_path):
    """The wheel into a new virtual environment (its dependencies from this
    interpreter's site-packages, the package itself only from the wheel),
    then the main job from an unrelated directory."""
    env_dir = tmp_path / "venv"
    venv.create(env_dir, system_site_packages=True, with_pip=True)
    py = env_dir / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                    str(wheel)], check=True, capture_output=True, text=True)
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONSAFEPATH")}
    where = subprocess.run([str(py), "-c", "import hybrid, hybrid.data as d; "
                            "print(hybrid.__file__); print(d.path('myoleg_labels.h5'))"],
                           cwd=work, env=env, check=True, capture_output=True, text=True)
    for line in where.stdout.split():
        assert pathlib.Path(line).is_relative_to(env_dir), where.stdout  # not the checkout
    hybrid = env_dir / "bin" / "hybrid"
    version = subprocess.run([str(hybrid), "--version"], cwd=work, env=env,
                             capture_output=True, text=True)
    assert version.returncode == 0 and version.stdout.strip() == f"hybrid {__version__}"
    run = subprocess.run([str(hybrid), "simulate", "knee_flexion", "--duration", "0.02",
                          "--out", "run.h5", "--quiet"], cwd=work, env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert (work / "run.h5").is_file() and "knee angle" in run.stdout


def test_a_missing_package_file_names_it_and_the_reinstall(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(data, "root", lambda: tmp_path)  # an install that lost its files
    assert main(["simulate", "knee_flexion", "--duration", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "hybrid/data/scenes is missing" in err and "pip install --force-reinstall" in err
    (tmp_path / "scenes").mkdir()
    shipped = ROOT / "hybrid" / "data" / "scenes" / "knee_flexion.toml"
    (tmp_path / "scenes" / "knee_flexion.toml").write_text(shipped.read_text())
    assert main(["simulate", "knee_flexion", "--duration", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "hybrid/data/myoleg_labels.h5 is missing" in err and "--force-reinstall" in err
    assert len(err.strip().splitlines()) == 1


def test_files_lists_the_installed_files(capsys):
    assert main(["files"]) == 0
    out = capsys.readouterr().out
    assert "leg.xml" in out and "scenes/knee_flexion.toml" in out.replace(os.sep, "/")
    assert main(["files", "leg.xml"]) == 0
    assert pathlib.Path(capsys.readouterr().out.strip()) == data.path("leg.xml")
    assert main(["files", "nope"]) == 2
    assert "is not a file of the package" in capsys.readouterr().err
