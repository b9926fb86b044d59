"""Files the field's tools take as they are: OpenSim states that load into a
model, glTF that grows linearly with the frames, USD that plays the run."""

from __future__ import annotations

import logging

import h5py
import numpy as np
import pytest

from hybrid.cli import main
from hybrid.export import export_opensim
from hybrid.formats.animation import resample_weights
from hybrid.formats.gltf import morph_position_bytes, read_glb_json
from hybrid.formats.osim import read_osim
from hybrid.results import open_results

from conftest import short_run


@pytest.fixture
def caplog(caplog, monkeypatch):
    """pytest's ``caplog``, also after the command line made ``hybrid``'s
    logger print on its own (``propagate = False``)."""
    monkeypatch.setattr(logging.getLogger("hybrid"), "propagate", True)
    return caplog


@pytest.fixture(scope="module")
def knee_run(tmp_path_factory):
    """A short knee_flexion run (0.2 s, 41 frames at 200 frames/s)."""
    return short_run(tmp_path_factory, "knee_flexion", 0.2, stem="knee")


# -- OpenSim ---------------------------------------------------------------------
#: a two-muscle knee in OpenSim's XML, as a user's model would name it
OSIM = """<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000"><Model name="two_muscle_knee">
  <JointSet><objects><PinJoint name="walker_knee_r"><coordinates>
    <Coordinate name="knee_angle_r"><range>0 {hi}</range></Coordinate>
  </coordinates></PinJoint></objects></JointSet>
  <ForceSet><objects>
    <Millard2012EquilibriumMuscle name="semiten_r"/><DeGrooteFregly2016Muscle name="bflh_r"/>
    <CoordinateActuator name="reserve_knee"/>
  </objects></ForceSet>
</Model></OpenSimDocument>
"""


def test_osim_names_are_read_without_opensim(tmp_path):
    (tmp_path / "m.osim").write_text(OSIM.format(hi=1.0))
    m = read_osim(tmp_path / "m.osim")
    assert m.name == "two_muscle_knee" and m.muscles == {"semiten_r", "bflh_r"}
    c = m.coordinates["knee_angle_r"]
    assert c.joint == "walker_knee_r" and c.range == (0.0, 1.0)


def test_export_checks_against_the_users_model(knee_run, tmp_path, caplog):
    """Muscles the model lacks are left out of the states and controls (one
    warning naming them); a coordinate leaving the model's range is reported."""
    (tmp_path / "m.osim").write_text(OSIM.format(hi=1.0))  # 57 deg: the run passes it
    with caplog.at_level(logging.WARNING, logger="hybrid"):
        export_opensim(knee_run, tmp_path / "out", model=tmp_path / "m.osim")
    run = open_results(knee_run)
    outside = int((run.joints["knee"]["angle"] > 1.0).sum())
    msgs = [r.getMessage() for r in caplog.records]
    assert any(m.startswith("knee_angle_r leaves the model two_muscle_knee's range 0-57.2958 "
                            f"deg in {outside} of 41 frames") for m in msgs), msgs
    lacking = [m for m in msgs if "lacks 26 of the run's muscles" in m]
    assert len(lacking) == 1 and "semimem_r" in lacking[0] and "semiten_r" not in lacking[0]
    head = (tmp_path / "out" / "knee_states.sto").read_text().split("endheader")[1]
    labels = head.strip().splitlines()[0].split("\t")
    assert labels == ["time", "/jointset/walker_knee_r/knee_angle_r/value",
                      "/jointset/walker_knee_r/knee_angle_r/speed",
                      "/forceset/bflh_r/activation", "/forceset/bflh_r/fiber_length",
                      "/forceset/semiten_r/activation", "/forceset/semiten_r/fiber_length"]
    # without a model, Rajagopal's ranges: 0.2 s of flexion stays inside 0-120 deg
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="hybrid"):
        export_opensim(knee_run, tmp_path / "plain")
    assert not [r for r in caplog.records if "range" in r.getMessage()]


def test_full_knee_run_past_rajagopals_range_is_reported(tmp_path, caplog):
    """A run that flexes past Rajagopal's 120 degrees says so (OpenSim would clamp it)."""
    from hybrid.export import _check_ranges, _coordinates

    class Fake:  # a run's joints, no simulation needed
        joints = {"knee": {"angle_deg": np.array([0.0, 100.0, 125.0, 135.8, 110.0])}}
        joint_opensim_names = {"knee": "knee_angle_r"}
    with caplog.at_level(logging.WARNING, logger="hybrid"):
        _check_ranges(Fake, _coordinates(Fake, None), "Rajagopal 2016")
    assert [r.getMessage() for r in caplog.records] == [
        "knee_angle_r leaves Rajagopal 2016's range 0-120 deg in 2 of 5 frames (0.0 to 135.8 "
        "deg): OpenSim clamps it there"]


def _opensim_leg(osim, muscles, path):
    """A model in Rajagopal 2016's names, built in code: femur, tibia and
    foot on the pin joints ``hip_r``, ``walker_knee_r``, ``ankle_r``
    (coordinates ``hip_flexion_r``, ``knee_angle_r``, ``ankle_angle_r``) and
    a Millard muscle of each name from the femur to the tibia; written to
    ``path`` and read back, systems initialised."""
    model = osim.Model()
    model.setName("rajagopal_names")
    parent, bodies = model.getGround(), {}
    for body, joint, coord, (lo, hi) in (("femur_r", "hip_r", "hip_flexion_r", (-0.52, 2.09)),
                                         ("tibia_r", "walker_knee_r", "knee_angle_r", (0, 2.09)),
                                         ("talus_r", "ankle_r", "ankle_angle_r", (-0.7, 0.52))):
        b = osim.Body(body, 3.0, osim.Vec3(0, -0.2, 0), osim.Inertia(0.05, 0.005, 0.05))
        model.addBody(b)
        j = osim.PinJoint(joint, parent, osim.Vec3(0, -0.4 if bodies else 0, 0), osim.Vec3(0),
                          b, osim.Vec3(0), osim.Vec3(0))
        q = j.updCoordinate()
        q.setName(coord)
        q.setRangeMin(lo)
        q.setRangeMax(hi)
        model.addJoint(j)
        parent = bodies[body] = b
    for name in muscles:
        m = osim.Millard2012EquilibriumMuscle(name, 500.0, 0.1, 0.2, 0.0)
        m.addNewPathPoint("origin", bodies["femur_r"], osim.Vec3(0.0, -0.1, -0.03))
        m.addNewPathPoint("insertion", bodies["tibia_r"], osim.Vec3(0.0, -0.1, -0.03))
        model.addForce(m)
    model.finalizeConnections()
    model.printToXML(str(path))
    loaded = osim.Model(str(path))
    loaded.initSystem()
    return loaded


@pytest.mark.parametrize("given", [False, True], ids=["rajagopal", "opensim-model"])
def test_states_load_into_an_opensim_model_built_in_code(knee_run, tmp_path, given):
    """``createFromStatesStorage`` (missing columns allowed, extra ones not)
    takes the exported states: without a model for one with Rajagopal's
    names (every muscle that has an OpenSim name), and with
    ``--opensim-model`` for a two-muscle model that lacks the rest."""
    osim = pytest.importorskip("opensim")
    run = open_results(knee_run)
    names = ["semiten_r", "bflh_r"] if given else [n for n in run.opensim_names.values() if n]
    assert given or len(names) == 22
    model = _opensim_leg(osim, names, tmp_path / "leg.osim")
    export_opensim(knee_run, tmp_path / "out", model=tmp_path / "leg.osim" if given else None)
    traj = osim.StatesTrajectory.createFromStatesStorage(
        model, osim.Storage(str(tmp_path / "out" / "knee_states.sto")), True, False)
    assert traj.getSize() == run.nframe
    last = traj.get(run.nframe - 1)
    assert last.getTime() == pytest.approx(run.time[-1])
    assert model.getStateVariableValue(last, "/jointset/walker_knee_r/knee_angle_r/value") == \
        pytest.approx(run.joints["knee"]["angle"][-1], abs=1e-8)
    assert model.getStateVariableValue(last, "/jointset/walker_knee_r/knee_angle_r/speed") == \
        pytest.approx(run.joints["knee"]["velocity"][-1], abs=1e-7)
    fl = model.getStateVariableValue(last, "/forceset/semiten_r/fiber_length")
    assert fl == pytest.approx(run.optimal_fibre_length["semitendinosus"]
                               * run.muscles["fibre_length_norm"]["semitendinosus"][-1],
                               rel=1e-7)
    a = model.getStateVariableValue(last, "/forceset/bflh_r/activation")
    assert a == pytest.approx(run.muscles["activation"]["biceps_femoris_long"][-1], abs=1e-8)


@pytest.mark.parametrize("name, text, message", [
    ("m.txt", "x", "must name an OpenSim model (.osim)"),
    ("none.osim", None, "does not exist or is not a regular file"),
    ("bad.osim", "<OpenSimDocument><Model>", "is not readable XML"),
    ("other.osim", "<svg/>", "is not an OpenSim model"),
])
def test_bad_opensim_model_is_one_line_and_writes_nothing(knee_run, tmp_path, capsys, name,
                                                          text, message):
    if text is not None:
        (tmp_path / name).write_text(text)
    assert main(["export", str(knee_run), "--opensim", str(tmp_path / "out"),
                 "--opensim-model", str(tmp_path / name)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


# -- glTF ------------------------------------------------------------------------
def test_glb_grows_linearly_with_the_frames(knee_run, tmp_path):
    """Each frame costs its vertex positions and at most 30 % more (its
    targets' bounds in the JSON); nothing grows with the square of the frames."""
    sizes, vertex = {}, {}
    for nf in (11, 21, 41):
        out = tmp_path / f"run{nf}.glb"
        frames = [str(k) for k in range(nf)]
        assert main(["render", str(knee_run), "--out", str(out), "--frames", *frames]) == 0
        doc, sizes[nf] = read_glb_json(out), out.stat().st_size
        vertex[nf] = morph_position_bytes(doc)
        # one sparse weights accessor for every mesh: F - 1 ones, no dense F x F matrix
        outputs = {s["output"] for s in doc["animations"][0]["samplers"]}
        weights = [doc["accessors"][a] for a in outputs if "sparse" in doc["accessors"][a]]
        assert len(weights) == 1 and weights[0]["sparse"]["count"] == nf - 1
        assert "bufferView" not in weights[0]
    first, second = sizes[21] - sizes[11], sizes[41] - sizes[21]
    assert second == pytest.approx(2 * first, rel=0.02)  # linear
    assert second <= 1.3 * (vertex[41] - vertex[21]), second / (vertex[41] - vertex[21])


def test_glb_resampled_to_a_frame_rate(knee_run, tmp_path):
    pygltflib = pytest.importorskip("pygltflib")
    out = tmp_path / "r.glb"
    assert main(["render", str(knee_run), "--out", str(out), "--fps", "30"]) == 0
    g = pygltflib.GLTF2().load(str(out))
    blob = g.binary_blob()
    acc = g.accessors[g.animations[0].samplers[0].input]
    t = np.frombuffer(blob, np.float32, acc.count, g.bufferViews[acc.bufferView].byteOffset)
    np.testing.assert_allclose(t, np.arange(7) / 30, atol=1e-6)  # 0.2 s at 30 frames/s
    # a resampled frame is the blend of the results frames around it
    run = open_results(knee_run)
    new, lo, w = resample_weights(run.time, 30)
    assert lo[1] == 6 and w[1] == pytest.approx((1 / 30 - 0.03) / 0.005)


# -- USD -------------------------------------------------------------------------
def test_usd_plays_the_run_and_reads_back(knee_run, tmp_path):
    pytest.importorskip("pxr")
    from pxr import Usd, UsdGeom
    out = tmp_path / "run.usdc"
    assert main(["render", str(knee_run), "--out", str(out), "--surface", "cells"]) == 0
    stage = Usd.Stage.Open(str(out))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == pytest.approx(200.0)
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, 40.0)
    run = open_results(knee_run)
    root = stage.GetDefaultPrim().GetPath()
    st = UsdGeom.Mesh(stage.GetPrimAtPath(root.AppendChild("semitendinosus")))
    x0 = run.positions(0)
    base = np.array(st.GetPointsAttr().Get(0.0))
    near = np.argmin(np.linalg.norm(x0[:, None] - base[None, :6], axis=2), axis=0)
    assert np.allclose(x0[near], base[:6], atol=1e-6)
    for k in (10, 25, 40):  # three times: the points are the results file's
        pts = np.array(st.GetPointsAttr().Get(float(k)))
        assert np.allclose(pts[:6], run.positions(k)[near], atol=1e-6)
    assert st.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.none
    # the tibia's transform at frame 40 is its body's pose
    with h5py.File(knee_run) as f:
        names = [n.decode() for n in f["bodies/names"][()]]
        origin = f["bodies/origin"][()][names.index("tibia")]
    xf = UsdGeom.Xformable(stage.GetPrimAtPath(root.AppendChild("bone_tibia")))
    m = np.array(xf.ComputeLocalToWorldTransform(40.0))
    pos, rot = run.body_poses(40)["tibia"]
    p = origin + [0.0, -0.1, -0.2]
    np.testing.assert_allclose(np.append(p, 1.0) @ m, np.append(rot @ (p - origin) + pos, 1.0),
                               atol=1e-6)
    for suffix in (".usda", ".usdz"):  # text and the zipped package open too
        other = tmp_path / f"run{suffix}"
        assert main(["render", str(knee_run), "--out", str(other), "--fps", "50"]) == 0
        s = Usd.Stage.Open(str(other))
        assert s.GetTimeCodesPerSecond() == 50.0 and s.GetEndTimeCode() == 10.0
    assert not list(tmp_path.glob(".*partial*"))


def test_animation_refusals_are_one_line_and_write_nothing(knee_run, tmp_path, capsys,
                                                            monkeypatch):
    for args, message in (
            (["--out", str(tmp_path / "a.glb"), "--fps", "0"], "--fps"),
            (["--out", str(tmp_path / "a.glb"), "--fps", "1001"], "--fps"),
            (["--out", str(tmp_path / "a.mp4"), "--fps", "500"], "fps")):
        assert main(["render", str(knee_run), *args]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1
    import sys
    monkeypatch.setitem(sys.modules, "pxr", None)  # usd-core not installed
    assert main(["render", str(knee_run), "--out", str(tmp_path / "a.usdc")]) == 2
    err = capsys.readouterr().err
    assert "usd-core" in err and "pip install" in err
    assert list(tmp_path.iterdir()) == []
