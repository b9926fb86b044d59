"""Off-screen rendering (EGL through Mesa, no GPU), colour maps, video, CLI."""

import pathlib
import subprocess
import sys

import h5py
import imageio_ffmpeg
import numpy as np
import pytest

from hybrid.render import render_results
from hybrid.render.colormap import area_change, deformation_degree, quad_areas
from hybrid.render.stage import Stage
from hybrid.render.topology import from_results
from hybrid.results import open_file
from hybrid.run import run_scene
from hybrid.scene import load_scene

from conftest import short_run

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def knee_run(tmp_path_factory):
    return short_run(tmp_path_factory, "knee_flexion", 0.02)


@pytest.fixture(scope="module")
def drawn_run(tmp_path_factory):
    """The drawn phantom's knee: its hamstrings' bellies run the whole thigh."""
    return short_run(tmp_path_factory, "knee_flexion_drawn", 0.02)


def saturated(img, colour):
    r, g, b = (img[..., i].astype(int) for i in range(3))
    if colour == "red":
        return (r > g + 80) & (r > b + 80)
    if colour == "blue":
        return (b > r + 80) & (b > g + 40)
    return (np.abs(r - g) > 60) | (np.abs(r - b) > 60) | (np.abs(g - b) > 60)


def stage_for(path, colormap):
    f = open_file(path)
    topo = from_results(f)
    return f, topo, Stage(topo, 320, 240, colormap)


def test_contracting_muscle_shows_through_the_fat(drawn_run):
    f, topo, st = stage_for(drawn_run, "none")
    try:
        st.update(f["tissue/vert_pos"][0].astype(float), f["bodies/pos"][0], f["bodies/rot"][0])
        img = st.render("side")
        red = saturated(img, "red")
        assert red.sum() > 100  # the hamstrings' red, seen through alpha-blended fat
        # the same pixels are tinted by the fat drawn over them: not the pure muscle red
        assert img[red][:, 1].mean() > 20
    finally:
        st.close()
        f.close()


def gap_stretched(topo, x, gap, factor):
    """Stretch fat slice-gap ``gap`` along the limb by ``factor`` (its upper ring
    moves; the gap above is squeezed or stretched the other way)."""
    quads = topo.skin_quads()[gap * 12:(gap + 1) * 12]
    bottom = np.unique(quads[:, :2].ravel())
    top = np.unique(quads[:, 2:].ravel())
    y = x.copy()
    z0 = y[bottom, 2].mean()
    y[top, 2] = z0 + factor * (y[top, 2] - z0)
    return y


@pytest.mark.parametrize("factor, colour", [(1.4, "blue"), (0.6, "red")])
def test_area_map_grown_blue_shrunk_red_rest_white(knee_run, factor, colour):
    f, topo, st = stage_for(knee_run, "area")
    try:
        x0 = topo.vert_rest
        st.update(x0, f["bodies/pos"][0], f["bodies/rot"][0])
        img = st.render("side")[:, : 320 - 90]  # leave out the colour bar
        assert saturated(img, "any").sum() < 20  # undeformed: white
        quads = topo.skin_quads()
        gap = 22  # a thigh gap whose skin quads all run along the limb
        x = gap_stretched(topo, x0, gap, factor)
        vals = area_change(x, quad_areas(x0, quads), quads)[gap * 12:(gap + 1) * 12]
        assert (vals > 0.1).all() if factor > 1 else (vals < -0.1).all()
        st.update(x, f["bodies/pos"][0], f["bodies/rot"][0])
        img = st.render("side")[:, : 320 - 90]
        assert saturated(img, colour).sum() > 30
    finally:
        st.close()
        f.close()


def test_deformation_map_white_at_rest(knee_run):
    f, topo, st = stage_for(knee_run, "deformation")
    try:
        st.update(topo.vert_rest, f["bodies/pos"][0], f["bodies/rot"][0])
        assert np.abs(st.values).max() < 1e-12
        img = st.render("knee")[:, : 320 - 90]
        assert saturated(img, "any").sum() < 20
        d = deformation_degree(topo.vert_rest * 1.0, topo, topo.fat_cells)
        assert np.abs(d).max() < 1e-12
    finally:
        st.close()
        f.close()


def test_video_decodes_with_expected_frames(knee_run, tmp_path):
    out = render_results(knee_run, tmp_path / "v.mp4", width=160, height=120, fps=10)
    nframes, _ = imageio_ffmpeg.count_frames_and_secs(str(out))
    with h5py.File(knee_run) as f:
        assert nframes == f["time"].shape[0]
    gen = imageio_ffmpeg.read_frames(str(out))
    meta = next(gen)
    assert tuple(meta["size"]) == (160, 120)
    frame = next(gen)
    assert len(frame) == 160 * 120 * 3


def hybrid_cli(*args):
    return subprocess.run([sys.executable, "-m", "hybrid", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)


@pytest.mark.slow
def test_cli_end_to_end(tmp_path):
    res = hybrid_cli("simulate", "single_muscle", "--duration", "0.02", "--out",
                     str(tmp_path / "r.h5"), "--video", str(tmp_path / "r.mp4"), "--quiet")
    assert res.returncode == 0, res.stderr
    assert "knee angle" in res.stdout and "real-time factor" in res.stdout
    res = hybrid_cli("render", str(tmp_path / "r.h5"), "--out", str(tmp_path / "s.png"),
                     "--frames", "0", "2", "--width", "160", "--height", "120")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "s.png").stat().st_size > 1000
    res = hybrid_cli("render", str(tmp_path / "r.h5"), "--out", str(tmp_path / "seq"),
                     "--mesh-sequence", "--frames", "0", "1")
    assert res.returncode == 0 and len(list((tmp_path / "seq").glob("*.ply"))) == 2
    from hybrid.scene import list_scenes
    assert hybrid_cli("scenes").stdout.count("\n") == len(list_scenes()) == 11


def fake_results(path, version):
    with h5py.File(path, "w") as f:
        f.attrs["schema"] = "hybrid-results"
        f.attrs["schema_version"] = version


@pytest.mark.parametrize("args, message", [
    (["simulate", "no_such_scene"], "unknown scene"),
    (["simulate", "single_muscle", "--integrator", "rk4"], "invalid choice"),
    (["render", "missing.h5", "--out", "x.png"], "does not exist"),
    (["render", "{bad}", "--out", "x.png"], "schema version 99"),
    (["render", "{run}", "--out", "x.png", "--frames", "999"], "outside the run"),
    (["render", "{run}", "--out", "x.gif"], "must be .mp4 or .png"),
])
def test_cli_bad_input_one_line(args, message, tmp_path):
    fake_results(tmp_path / "bad.h5", 99)
    run = tmp_path / "run.h5"
    run_scene(load_scene("single_muscle").with_overrides(duration=0.01), out=run, progress=False)
    args = [a.replace("{bad}", str(tmp_path / "bad.h5")).replace("{run}", str(run)) for a in args]
    res = hybrid_cli(*args)
    assert res.returncode == 2
    assert message in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def _flexed(topo, f, angle):
    """Frame 0 with everything below the hinge turned by ``angle`` (rad) about
    the knee axis (-x), tissue and bones alike."""
    from hybrid.simulation import rotation_about
    x = f["tissue/vert_pos"][0].astype(float)
    pos, rot = f["bodies/pos"][0].copy(), f["bodies/rot"][0].copy()
    r = rotation_about(np.array([-1.0, 0.0, 0.0]), angle)
    p = topo.first_joint_point
    below = x[:, 2] < p[2]
    x[below] = (x[below] - p) @ r.T + p
    for i, name in enumerate(topo.body_names):
        if name in ("tibia", "foot"):
            pos[i] = r @ (pos[i] - p) + p
            rot[i] = r @ rot[i]
    return x, pos, rot


@pytest.mark.parametrize("angle_deg", [0.0, 90.0])
def test_side_camera_follows_the_limb(knee_run, angle_deg):
    """The whole limb fills the image (its extent >= 70 % of the width or the
    height) and touches no border, straight and bent 90 degrees."""
    f, topo, st = stage_for(knee_run, "none")
    try:
        st.update(*_flexed(topo, f, np.radians(angle_deg)))
        img = st.render("side").astype(int)
        # the sky is light and grey-blue; tissue and bone are darker or coloured
        limb = (img.min(axis=2) < 170) | (img.max(axis=2) - img.min(axis=2) > 45)
        rows, cols = np.flatnonzero(limb.any(axis=1)), np.flatnonzero(limb.any(axis=0))
        h, w = limb.shape
        span = max((rows[-1] - rows[0] + 1) / h, (cols[-1] - cols[0] + 1) / w)
        assert span > 0.7, span
        assert rows[0] > 0 and cols[0] > 0 and rows[-1] < h - 1 and cols[-1] < w - 1
    finally:
        st.close()
        f.close()


def test_close_up_cameras_are_named_by_the_scenes_joints(knee_run, tmp_path):
    """``close`` frames the first moving joint, a joint's name that joint (the
    same view here: the knee is the only one); a camera that is neither is
    refused naming the scene's joints, before anything is drawn or built."""
    f, topo, st = stage_for(knee_run, "none")
    try:
        st.update(*_flexed(topo, f, np.radians(60.0)))
        close, knee, side = st.render("close"), st.render("knee"), st.render("side")
        assert np.array_equal(close, knee) and not np.array_equal(close, side)
        with pytest.raises(ValueError, match=r"camera 'elbow'.*joint.*: knee$"):
            st.render("elbow")
    finally:
        st.close()
        f.close()
    out = tmp_path / "x.png"
    res = hybrid_cli("render", str(knee_run), "--out", str(out), "--camera", "hip", "--frames", "0")
    assert res.returncode == 2 and "--camera 'hip'" in res.stderr and "knee" in res.stderr
    assert not out.exists()
    from hybrid.run import run_scene
    with pytest.raises(ValueError, match=r"--camera 'ankle'.*: knee$"):
        run_scene("knee_flexion", video=tmp_path / "v.mp4", camera="ankle", progress=False)
    assert not list(tmp_path.glob("v*"))


@pytest.mark.slow
def test_seated_scenes_render_with_gravity_down(tmp_path):
    """The view turns the leg's frame so its gravity points down; a
    multi-joint, seated run renders and films."""
    from hybrid.render.stage import view_rotation
    r = view_rotation([0.0, -1.0, 0.0])
    np.testing.assert_allclose(r @ [0.0, -1.0, 0.0], [0.0, 0.0, -1.0], atol=1e-15)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-15)
    assert view_rotation([0.0, 0.0, -1.0]) is None
    np.testing.assert_allclose(view_rotation([0.0, 0.0, 1.0]) @ [0, 0, 1.0], [0, 0, -1.0])
    out = tmp_path / "ke.h5"
    run_scene(load_scene("knee_extension").with_overrides(duration=0.02), out=out,
              video=tmp_path / "ke.mp4", width=160, height=120, progress=False)
    assert (tmp_path / "ke.mp4").stat().st_size > 1000
    res = hybrid_cli("render", str(out), "--out", str(tmp_path / "ke.png"), "--frames", "0",
                     "--width", "160", "--height", "120")
    assert res.returncode == 0, res.stderr
    from hybrid.render.topology import from_results
    from hybrid.results import open_file
    with open_file(out) as f:  # the knee camera follows the body the knee moves
        topo = from_results(f)
    assert topo.joint_body == {"knee": "tibia"}
    np.testing.assert_allclose(topo.down, [0.0, -1.0, 0.0])


def test_a_run_without_muscles_draws_and_exports(tmp_path):
    """fat_sleeve has fat and bones but no muscle: its results file (no
    ``muscles`` group) is drawn and exported like any other."""
    from hybrid.render import export_animation
    out = tmp_path / "fs.h5"
    run_scene(load_scene("fat_sleeve").with_overrides(duration=0.01), out=out, progress=False)
    image = render_results(out, tmp_path / "fs.png", frames=[0], width=160, height=120)
    assert image.stat().st_size > 1000
    assert export_animation(out, tmp_path / "fs.glb").stat().st_size > 1000


def test_the_live_video_shows_each_frame_as_the_results_file_has_it(tmp_path):
    """The video drawn while simulating (in its own thread, frames copied as
    they are queued) is the results file drawn again: the same frames, in
    order, to the float32 rounding of the stored positions; a frame out of
    place (or drawn from a later state) differs by the motion between
    frames, several times more."""
    out, live = tmp_path / "k.h5", tmp_path / "live.mp4"
    run_scene(load_scene("knee_flexion").with_overrides(duration=0.1), out=out, video=live,
              width=160, height=120, progress=False)
    again = render_results(out, tmp_path / "again.mp4", width=160, height=120)

    def frames(path):
        gen = imageio_ffmpeg.read_frames(str(path))
        next(gen)
        return np.array([np.frombuffer(b, np.uint8).reshape(120, 160, 3) for b in gen], float)

    a, b = frames(live), frames(again)
    assert a.shape == b.shape and len(a) == 21
    same = np.abs(a - b).mean(axis=(1, 2, 3))
    step = np.abs(a[1:] - a[:-1]).mean(axis=(1, 2, 3))
    assert same.max() < 0.25 * step[5:].min(), (same.max(), step[5:].min())
