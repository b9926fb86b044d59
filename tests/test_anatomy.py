"""Tissues from slice images: polygonization, cells, merging, phantom, bad inputs."""

import json

import numpy as np
import pytest

from hybrid.anatomy import (
    BuildSettings, LabelVolume, PAPER_COUNTS, PolygonError, build_tissues, load_phantom,
    load_table, load_volume, make_phantom, parse_table, phantom_paths,
)
from hybrid.anatomy.build import _merge_slice
from hybrid.anatomy.polygon import exit_radii, polygon, ring
from hybrid.anatomy.surface import muscle_mesh, skin_mesh
from hybrid.anatomy import tissue as T

PX = 0.001


def grid(n=121):
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    return xx, yy


def test_disk_gives_regular_polygon_on_the_circle():
    xx, yy = grid()
    c, r = (60.3, 59.6), 30.0
    disk = (xx - c[0]) ** 2 + (yy - c[1]) ** 2 <= r**2
    for n in (3, 5, 8):
        p = polygon(disk, c, n)
        radius = np.hypot(p[:, 0] - c[0], p[:, 1] - c[1])
        assert np.abs(radius - r).max() < 1.0  # within a pixel
        ang = np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0])
        np.testing.assert_allclose(np.diff(np.unwrap(ang)), 2 * np.pi / n, atol=1e-9)


def test_ellipse_and_ring_radii_match_hand_formulas():
    xx, yy = grid()
    a, b = 40.0, 20.0
    ell = ((xx - 60) / a) ** 2 + ((yy - 60) / b) ** 2 <= 1
    th = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    expect = a * b / np.sqrt((b * np.cos(th)) ** 2 + (a * np.sin(th)) ** 2)
    assert np.abs(exit_radii(ell, (60, 60), th) - expect).max() < 1.0
    outer = (xx - 60) ** 2 + (yy - 60) ** 2 <= 50**2
    inner = (xx - 60) ** 2 + (yy - 60) ** 2 <= 25**2
    i, o = ring(inner, outer, (60, 60), 12)
    assert np.abs(np.hypot(i[:, 0] - 60, i[:, 1] - 60) - 25).max() < 1.0
    assert np.abs(np.hypot(o[:, 0] - 60, o[:, 1] - 60) - 50).max() < 1.0


def test_crescent_is_not_a_simple_polygon():
    xx, yy = grid()
    big = (xx - 60) ** 2 + (yy - 60) ** 2 <= 40**2
    bite = (xx - 75) ** 2 + (yy - 60) ** 2 <= 32**2
    with pytest.raises(PolygonError, match="simple polygon"):
        polygon(big & ~bite, (60, 60), 8, name="crescent")


# --- a small synthetic limb -------------------------------------------------------

def mini_limb(nslice=12, muscle_gap=None):
    """Bone disk, two muscles left and right of it (touching it), a fat ring."""
    n = 101
    xx, yy = grid(n)
    labels = np.zeros((nslice, n, n), np.uint8)
    for k in range(nslice):
        sl = labels[k]
        sl[(xx - 50) ** 2 + (yy - 50) ** 2 <= 45**2] = 1  # fat inside the skin
        if muscle_gap is None or k not in muscle_gap:
            sl[(xx - 72) ** 2 + (yy - 50) ** 2 <= 14**2] = 20
        sl[(xx - 28) ** 2 + (yy - 50) ** 2 <= 14**2] = 21
        sl[(xx - 50) ** 2 + (yy - 50) ** 2 <= 9**2] = 10
    table = parse_table({"tissues": [
        {"label": 1, "name": "fat", "kind": "fat", "order": 12},
        {"label": 10, "name": "bone_a", "kind": "bone", "order": 8},
        {"label": 20, "name": "m_lat", "kind": "muscle", "origin": "bone_a",
         "insertion": "bone_a", "order": 6, "contractile": True},
        {"label": 21, "name": "m_med", "kind": "muscle", "origin": "bone_a",
         "insertion": "bone_a", "order": 5},
    ]})
    vol = LabelVolume(labels, np.array([0.005, PX, PX]), np.array([-0.05, -0.05, 0.0]))
    return vol, table


def test_mini_limb_cells_are_valid_and_correspond_across_slices():
    vol, table = mini_limb()
    tm = build_tissues(vol, table, BuildSettings(slice_step=2, merge_distance=0.004))
    vols = tm.cell_volumes()
    assert np.all(vols > 0)
    for c in tm.cell_verts:
        assert len(np.unique(c)) == len(c)
    # 6 slices used: 5 gaps; two muscles and 12 fat sectors per gap
    assert len(tm.tissue_cells("m_lat")) == 5 and len(tm.tissue_cells("m_med")) == 5
    assert len(tm.kind_cells("fat")) == 60
    # vertex j of one slice sits straight below vertex j of the next (same angle)
    for c in tm.tissue_cells("m_lat"):
        v = tm.cell_verts[c]
        bottom, top = tm.vert_pos[v[:6]], tm.vert_pos[v[6:]]
        np.testing.assert_allclose(bottom[:, :2], top[:, :2], atol=1e-9)
    mesh = skin_mesh(tm)
    assert mesh.is_watertight and mesh.volume > 0
    m = muscle_mesh(tm, "m_lat")
    assert m.is_watertight
    assert m.volume == pytest.approx(vols[tm.tissue_cells("m_lat")].sum(), rel=1e-9)
    model, used, cells = tm.to_cell_model(1e3, 1000.0)
    assert model.ncell == tm.ncell and model.nkin == int((tm.vert_bone >= 0).sum())


def test_classification_counts_add_up():
    vol, table = mini_limb()
    tm = build_tissues(vol, table, BuildSettings(slice_step=2, merge_distance=0.004))
    fat_classes = T.SKIN | T.FAT_SHARED_MUSCLE | T.FAT_SHARED_BONE | T.FAT_FREE
    fat_verts = np.unique(np.concatenate([tm.cell_verts[c] for c in tm.kind_cells("fat")]))
    per_vertex = [bin(int(c) & fat_classes).count("1") for c in tm.vert_class[fat_verts]]
    assert all(n == 1 for n in per_vertex)  # each fat vertex in exactly one fat class
    skin = tm.vert_class & T.SKIN > 0
    assert np.all(tm.vert_members[skin] == 1)  # skin vertices never merge
    assert skin.sum() == 12 * 6
    assert np.all(tm.vert_bone[tm.vert_class & T.FAT_SHARED_BONE > 0] >= 0)
    ends = tm.vert_class & T.MUSCLE_END > 0
    assert ends.sum() == 2 * (6 + 5) and np.all(tm.vert_bone[ends] == 0)
    assert len(tm.shared_members) == int((tm.vert_members > 1).sum())


def test_merging_takes_what_is_within_the_threshold_and_nothing_else():
    # (tissue, role, j, x, y); tissue kinds: 0 muscle, 1 muscle, 2 fat, 3 bone, 4 bone
    kinds = ["muscle", "muscle", "fat", "bone", "bone"]
    recs = [(0, 0, 0, 0.000, 0), (1, 0, 0, 0.003, 0),  # different tissues, 3 mm: merge
            (0, 0, 1, 0.010, 0), (0, 0, 2, 0.011, 0),  # same tissue, 1 mm: never
            (2, 1, 0, 0.030, 0), (1, 0, 1, 0.0345, 0),  # 4.5 mm: beyond 4 mm, no
            (3, 0, 0, 0.050, 0), (4, 0, 0, 0.051, 0),  # two bones: never
            (2, 2, 0, 0.070, 0), (0, 0, 3, 0.071, 0)]  # skin vertex: never
    roots = _merge_slice(recs, kinds, 0.004)
    assert roots[0] == roots[1]
    assert len(set(roots[2:])) == len(roots) - 2


def test_phantom_counts_are_near_table_1():
    tm = load_phantom()
    counts = tm.counts()
    assert counts["bones"] == 6 and counts["muscles"] == 28
    for key, paper in PAPER_COUNTS.items():
        assert paper / 1.5 <= counts[key] <= paper * 1.5, (key, counts[key], paper)
    assert np.all(tm.cell_volumes() > 0)
    # active hamstrings ride on their bones at both ends
    for name in ("biceps_femoris_long", "semitendinosus"):
        t = tm.table.get(name)
        assert t.contractile
    model, _, _ = tm.to_cell_model(1e3, 1000.0)  # finalizes: every cell valid
    assert model.nkin > 0
    skin = skin_mesh(tm)
    assert skin.is_watertight and skin.volume > 0.005  # m^3: a leg, not a sliver


@pytest.mark.slow
def test_phantom_is_generated_identically():
    a, ta = make_phantom()
    b, tb = make_phantom()
    assert np.array_equal(a.labels, b.labels) and ta == tb
    committed = load_volume(phantom_paths()[0])
    assert np.array_equal(committed.labels, a.labels)
    np.testing.assert_array_equal(committed.spacing, a.spacing)
    assert committed.spacing[0] <= 0.005 and committed.spacing[1] <= 0.001


# --- bad inputs ------------------------------------------------------------------

def test_empty_volume():
    vol, table = mini_limb()
    empty = LabelVolume(np.zeros_like(vol.labels), vol.spacing, vol.origin)
    with pytest.raises(ValueError, match="empty"):
        build_tissues(empty, table)


def test_label_in_table_but_not_in_volume_and_back():
    vol, table = mini_limb()
    lab = vol.labels.copy()
    lab[lab == 21] = 1
    with pytest.raises(ValueError, match="m_med.*not in the volume"):
        build_tissues(LabelVolume(lab, vol.spacing, vol.origin), table)
    lab = vol.labels.copy()
    lab[0, 0, 0] = 99
    with pytest.raises(ValueError, match=r"labels \[99\].*not in the tissue table"):
        build_tissues(LabelVolume(lab, vol.spacing, vol.origin), table)


def test_muscle_in_non_contiguous_slices():
    vol, table = mini_limb(muscle_gap={5, 6})
    with pytest.raises(ValueError, match="m_lat.*contiguous"):
        build_tissues(vol, table, BuildSettings(slice_step=1))


def test_fat_without_bone():
    vol, table = mini_limb()
    lab = vol.labels.copy()
    lab[4][lab[4] == 10] = 1
    with pytest.raises(ValueError, match="slice 4.*fat but no bone"):
        build_tissues(LabelVolume(lab, vol.spacing, vol.origin), table,
                      BuildSettings(slice_step=1))


@pytest.mark.parametrize("spacing", [None, (0.005, 0.0, 0.001), (0.005, -1, 0.001)])
def test_spacing_missing_or_not_positive(tmp_path, spacing):
    vol, _ = mini_limb()
    path = tmp_path / "labels.npy"
    np.save(path, vol.labels)
    with pytest.raises(ValueError, match="spacing"):
        load_volume(path, spacing=spacing)


def test_non_simple_region_is_reported_with_a_fix():
    vol, table = mini_limb()
    lab = vol.labels.copy()
    xx, yy = grid(101)
    # hollow the lateral muscle into a C: an annulus open on its lateral side
    hole = (xx - 72) ** 2 + (yy - 50) ** 2 <= 7**2
    slot = (xx > 72) & (np.abs(yy - 50) < 4)
    for k in range(len(lab)):
        sl = lab[k]
        sl[(sl == 20) & (hole | slot)] = 1
    with pytest.raises(PolygonError, match="m_lat.*lower polygon order or another centre"):
        build_tissues(LabelVolume(lab, vol.spacing, vol.origin), table)


def test_bad_tables(tmp_path):
    with pytest.raises(ValueError, match="needs 'origin' and 'insertion'"):
        parse_table({"tissues": [{"label": 1, "name": "b", "kind": "bone"},
                                 {"label": 2, "name": "m", "kind": "muscle"}]})
    with pytest.raises(ValueError, match="unknown keys"):
        parse_table({"tissues": [{"label": 1, "name": "b", "kind": "bone", "colour": 3}]})
    with pytest.raises(ValueError, match="3- to 8-gons"):
        parse_table({"tissues": [{"label": 1, "name": "b", "kind": "bone"},
                                 {"label": 2, "name": "m", "kind": "muscle", "origin": "b",
                                  "insertion": "b", "order": 9}]})
    # a fleshy origin's height: on a muscle with an origin bone only
    bone = {"label": 1, "name": "b", "kind": "bone"}
    muscle = {"label": 2, "name": "m", "kind": "muscle", "origin": "b", "insertion": "b",
              "mtu_top": 0.74}
    assert parse_table({"tissues": [bone, muscle]}).get("m").mtu_top == 0.74
    with pytest.raises(ValueError, match="only a muscle has 'mtu_top'"):
        parse_table({"tissues": [dict(bone, mtu_top=0.74)]})
    with pytest.raises(ValueError, match="give the muscle an 'origin' bone"):
        parse_table({"tissues": [bone, dict(muscle, origin=None,
                                            origin_tendon=[["b", [0.0, 0.0, 0.9]]])]})
    with pytest.raises(ValueError, match="mtu_top"):
        parse_table({"tissues": [bone, dict(muscle, mtu_top="high")]})
    p = tmp_path / "t.json"
    p.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_table(p)


def test_npy_volume_with_geometry_from_the_table(tmp_path):
    vol, table = mini_limb()
    np.save(tmp_path / "labels.npy", vol.labels)
    data = table.to_json()
    data["spacing_m"] = list(vol.spacing)
    data["origin_m"] = list(vol.origin)
    (tmp_path / "t.json").write_text(json.dumps(data))
    t2 = load_table(tmp_path / "t.json")
    v2 = load_volume(tmp_path / "labels.npy", spacing=t2.spacing, origin=t2.origin)
    tm = build_tissues(v2, t2, BuildSettings(slice_step=3))
    assert tm.ncell > 0


# -- NIfTI label maps ----------------------------------------------------------
def _nifti(tmp_path, data, affine, units="mm", name="seg.nii.gz"):
    import nibabel as nib
    img = nib.Nifti1Image(data, affine)
    if units:
        img.header.set_xyzt_units(units)
    path = tmp_path / name
    nib.save(img, str(path))
    return path


def test_nifti_label_map_is_read_in_ras_and_si(tmp_path):
    """A label map written the way a segmentation tool writes it (LPS-flipped
    axes, voxel order x-y-z swapped, mm): read into labels[k, i, j] with
    slices along +z, rows +y, columns +x, metres; the same voxel lands at the
    same world point."""
    from hybrid.anatomy.volume import load_volume
    rng = np.random.default_rng(5)
    ras = rng.integers(0, 4, size=(7, 5, 3)).astype(np.uint8)  # (x, y, z) in RAS
    sp = np.array([1.0, 2.0, 5.0])  # mm along x, y, z
    org = np.array([-10.0, 20.0, 300.0])
    # the same grid stored as (z, y, x) with x and y flipped (LPS-like)
    stored = np.ascontiguousarray(np.transpose(ras[::-1, ::-1, :], (2, 1, 0)))
    aff = np.zeros((4, 4))
    aff[0, 2] = -sp[0]
    aff[1, 1] = -sp[1]
    aff[2, 0] = sp[2]
    aff[3, 3] = 1
    aff[:3, 3] = org + [sp[0] * (ras.shape[0] - 1), sp[1] * (ras.shape[1] - 1), 0.0]
    vol = load_volume(_nifti(tmp_path, stored, aff))
    assert vol.labels.shape == (3, 5, 7)  # (z, y, x)
    np.testing.assert_array_equal(vol.labels, np.transpose(ras, (2, 1, 0)))
    np.testing.assert_allclose(vol.spacing, [5e-3, 2e-3, 1e-3])
    np.testing.assert_allclose(vol.origin, org * 1e-3, atol=1e-12)
    # round trip through the writer
    from hybrid.formats.nifti import write_nifti_labels
    write_nifti_labels(tmp_path / "back.nii", vol.labels, vol.spacing, vol.origin)
    back = load_volume(tmp_path / "back.nii")
    np.testing.assert_array_equal(back.labels, vol.labels)
    np.testing.assert_allclose(back.origin, vol.origin, atol=1e-9)


def test_nifti_phantom_builds_the_same_tissues(tmp_path):
    """The shipped phantom exported to NIfTI and read back builds the same cells."""
    from hybrid.anatomy.volume import load_volume
    from hybrid.formats.nifti import write_nifti_labels
    vol, tab = phantom_paths()
    v = load_volume(vol)
    write_nifti_labels(tmp_path / "p.nii.gz", v.labels, v.spacing, v.origin)
    w = load_volume(tmp_path / "p.nii.gz")
    np.testing.assert_array_equal(w.labels, v.labels)
    np.testing.assert_allclose(w.spacing, v.spacing, rtol=1e-6)
    a = build_tissues(v, load_table(tab), BuildSettings(slice_step=10))
    b = build_tissues(w, load_table(tab), BuildSettings(slice_step=10))
    assert a.ncell == b.ncell and np.allclose(a.vert_pos, b.vert_pos, atol=1e-6)


@pytest.mark.parametrize("case, message", [
    ("oblique", "oblique to the RAS axes"),
    ("no_units", "states no spatial unit"),
    ("intensities", "holds whole numbers"),
    ("four_d", "must be 3-D"),
    ("garbage", "not a readable NIfTI image"),
])
def test_nifti_refusals_name_the_fix(tmp_path, case, message):
    from hybrid.anatomy.volume import load_volume
    data = np.zeros((4, 4, 4), np.uint8)
    data[1:3, 1:3, 1:3] = 1
    aff = np.diag([1.0, 1.0, 2.0, 1.0])
    if case == "oblique":
        c, s = np.cos(0.3), np.sin(0.3)
        aff[:2, :2] = [[c, -s], [s, c]]
        path = _nifti(tmp_path, data, aff)
    elif case == "no_units":
        path = _nifti(tmp_path, data, aff, units=None)
    elif case == "intensities":
        path = _nifti(tmp_path, data.astype(np.float32) * 0.5, aff)
    elif case == "four_d":
        path = _nifti(tmp_path, np.zeros((4, 4, 4, 2), np.uint8), aff)
    else:
        path = tmp_path / "bad.nii"
        path.write_bytes(b"not a nifti file")
    with pytest.raises(ValueError, match=message):
        load_volume(path)


def test_nifti_without_units_takes_the_tables_spacing(tmp_path):
    from hybrid.anatomy.volume import load_volume
    data = np.zeros((4, 4, 4), np.uint8)
    data[1:3, 1:3, 1:3] = 1
    path = _nifti(tmp_path, data, np.diag([1.0, 1.0, 2.0, 1.0]), units=None)
    vol = load_volume(path, spacing=(5e-3, 1e-3, 1e-3))
    np.testing.assert_allclose(vol.spacing, [5e-3, 1e-3, 1e-3])


def test_nifti_through_the_build_command(tmp_path, capsys):
    """``hybrid build seg.nii.gz --tissues table.json``: builds; a label the
    table lacks is refused with one line naming it."""
    from hybrid.anatomy.volume import load_volume
    from hybrid.cli import main
    from hybrid.formats.nifti import write_nifti_labels
    vol, tab = phantom_paths()
    v = load_volume(vol)
    write_nifti_labels(tmp_path / "p.nii.gz", v.labels, v.spacing, v.origin)
    assert main(["build", str(tmp_path / "p.nii.gz"), "--tissues", str(tab), "--slice-step",
                 "10", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["muscle_cells"] > 100
    labels = v.labels.copy()
    labels[0, 0, 0] = 99
    write_nifti_labels(tmp_path / "q.nii.gz", labels, v.spacing, v.origin)
    assert main(["build", str(tmp_path / "q.nii.gz"), "--tissues", str(tab)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "labels [99] are in the volume but not in the tissue table" in err[0]


def test_tendon_paths_with_cylinders_and_free_ends_in_the_table():
    """A tendon may wrap cylinders between its points, and a muscle with a
    tendon may leave that end's bone out (a free end); the table writes and
    reads them back; misplaced cylinders are refused naming the key."""
    from hybrid.anatomy.table import TendonWrap
    bones = [{"label": 1, "name": "femur", "kind": "bone"},
             {"label": 2, "name": "tibia", "kind": "bone"}]
    wrap = ["tibia", [0.0, 0.0, 0.5], 0.035, [1.0, 0.0, 0.0], [0.0, -0.08, 0.48]]
    muscle = {"label": 3, "name": "m", "kind": "muscle", "origin": "femur",
              "tendon": [wrap, ["tibia", [0.0, -0.03, 0.47]]],
              "origin_tendon": [["femur", [0.0, 0.0, 0.9]]]}
    table = parse_table({"tissues": bones + [muscle]})
    m = table.get("m")
    assert m.insertion is None and m.attachment == "tibia" and m.origin_attachment == "femur"
    assert isinstance(m.tendon[0], TendonWrap) and m.tendon[0].radius == 0.035
    assert parse_table(table.to_json()) == table  # JSON round trip
    for bad, why in (([["tibia", [0, 0, 0.4]], wrap], "tendon"),  # a cylinder last
                     ([wrap, wrap, ["tibia", [0, 0, 0.4]]], "tendon"),  # two in a row
                     ([["tibia", [0, 0, 0.5], 0.035, [1, 0, 0], [0.5, 0, 0.5]],  # side on the axis
                       ["tibia", [0, 0, 0.4]]], "tendon"),
                     ([["tibia", [0, 0, 0.5], 0.0, [1, 0, 0], [0, -0.1, 0.5]],
                       ["tibia", [0, 0, 0.4]]], "tendon")):
        with pytest.raises(ValueError, match=why):
            parse_table({"tissues": bones + [dict(muscle, tendon=bad)]})
    with pytest.raises(ValueError, match="bone 'pelvis' is not in the table"):
        parse_table({"tissues": bones + [dict(muscle, origin_tendon=[["pelvis", [0, 0, 1]]])]})
    with pytest.raises(ValueError, match="needs 'origin' and 'insertion'"):
        parse_table({"tissues": bones + [dict(muscle, tendon=None)]})


def test_coupled_motions_in_the_table():
    """Tendon points and cylinders may name a coupled motion (a trailing
    name); the table writes and reads them back; a motion that is not the
    identity at 0 deg, lacks 0, names another bone, or is not there is
    refused naming it."""
    from hybrid.anatomy.table import TendonPoint, TendonWrap
    bones = [{"label": 1, "name": "femur", "kind": "bone"},
             {"label": 2, "name": "tibia", "kind": "bone"}]
    eye = [1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0]
    shifted = eye[:9] + [0.0, 0.01, 0.0]
    motion = {"bone": "tibia", "joint": "knee", "angles_deg": [-10, 0, 10, 20],
              "affine": [shifted, eye, shifted, shifted]}
    wrap = ["tibia", [0.0, 0.0, 0.5], 0.035, [1.0, 0.0, 0.0], [0.0, -0.08, 0.48], "roll"]
    muscle = {"label": 3, "name": "m", "kind": "muscle", "origin": "femur",
              "tendon": [wrap, ["tibia", [0.0, -0.03, 0.47], "roll"], ["tibia", [0, 0, 0.4]]]}
    table = parse_table({"tissues": bones + [muscle], "coupled_motions": {"roll": motion}})
    m = table.get("m")
    assert isinstance(m.tendon[0], TendonWrap) and m.tendon[0].motion == "roll"
    assert m.tendon[1] == TendonPoint("tibia", (0.0, -0.03, 0.47), "roll")
    assert m.tendon[2].motion is None and m.attachment == "tibia"
    assert table.coupled_motions["roll"].angles_deg == (-10.0, 0.0, 10.0, 20.0)
    assert parse_table(table.to_json()) == table  # JSON round trip
    assert len(table.to_json()["tissues"][2]["tendon"][2]) == 2  # no trailing null
    for bad, why in ((dict(motion, affine=[eye, shifted, eye, eye]), "identity"),
                     (dict(motion, angles_deg=[5, 10, 15, 20]), "must include 0"),
                     (dict(motion, angles_deg=[0, 10, 5, 20]), "angles_deg"),
                     (dict(motion, affine=[eye, eye]), "one entry per angle"),
                     (dict(motion, bone="foot"), "bone 'foot' is not in the table"),
                     (dict(motion, extra=1), "exactly")):
        with pytest.raises(ValueError, match=why):
            parse_table({"tissues": bones + [muscle], "coupled_motions": {"roll": bad}})
    with pytest.raises(ValueError, match="coupled motion 'slide'"):
        parse_table({"tissues": bones + [dict(muscle, tendon=[["tibia", [0, 0, 0.4], "slide"]])],
                     "coupled_motions": {"roll": motion}})
    with pytest.raises(ValueError, match="put it on that bone"):
        parse_table({"tissues": bones + [dict(muscle, tendon=[["femur", [0, 0, 0.4], "roll"]])],
                     "coupled_motions": {"roll": motion}})
