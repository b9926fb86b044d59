"""Smooth render surfaces: extracted from the label volume, carried by the cells."""

import dataclasses
import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from hybrid.anatomy.render_surfaces import SKIN, SurfaceSettings, extract
from hybrid.anatomy.sources import source
from hybrid.render import binding as B
from hybrid.rules import InvalidValue


@pytest.fixture(scope="module")
def knee_topology():
    from hybrid.build import assemble
    from hybrid.render.topology import from_scene_model
    from hybrid.scene import load_scene
    return from_scene_model(assemble(load_scene("knee_flexion")))


def _rotation(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def test_single_muscle_surface_is_closed_outward_and_within_budget():
    import trimesh
    vol, table = source("single_muscle").slices()
    s = extract(vol, table, SurfaceSettings(muscle_triangles=800))
    assert set(s) == {t.name for t in table.muscles} | ({SKIN} if table.fat else set())
    for surf in s.values():
        mesh = trimesh.Trimesh(surf.vertices, surf.faces, process=False)
        assert len(surf.faces) <= 800 or surf.name == SKIN
        assert mesh.is_watertight
        assert mesh.volume > 0  # outward
        # the surface encloses about the labelled voxels' volume
    muscle = table.muscles[0]
    voxels = np.count_nonzero(vol.labels == muscle.label) * np.prod(vol.spacing)
    vol_mesh = trimesh.Trimesh(s[muscle.name].vertices, s[muscle.name].faces).volume
    assert 0.85 < vol_mesh / voxels < 1.1


def test_surface_settings_refused_out_of_range():
    with pytest.raises(InvalidValue, match="skin_triangles"):
        SurfaceSettings(skin_triangles=10)
    with pytest.raises(InvalidValue, match="muscle_triangles"):
        SurfaceSettings(muscle_triangles=10**7)


def test_scene_refuses_a_bad_budget(tmp_path):
    from hybrid.scene import load_scene
    p = tmp_path / "s.toml"
    p.write_text('name = "s"\n[anatomy]\nsource = "single_muscle"\nskin_triangles = 3\n')
    with pytest.raises(InvalidValue, match=r"skin_triangles must be an integer in \[500"):
        load_scene(p)


def test_tissue_without_voxels_is_named():
    vol, table = source("single_muscle").slices()
    empty = dataclasses.replace(vol, labels=np.where(vol.labels == table.muscles[0].label, 0,
                                                     vol.labels).astype(vol.labels.dtype))
    with pytest.raises(ValueError, match=f"{table.muscles[0].name} yields no surface"):
        extract(empty, table)


def test_rest_pose_is_exact(knee_topology):
    topo = knee_topology
    assert SKIN in topo.surfaces and len(topo.surfaces) == len(topo.muscle_names) + 1
    for name, surf in topo.surfaces.items():
        y = topo.binding(name).deform(topo.vert_rest)
        assert np.abs(y - surf.vertices).max() < 1e-9, name


def test_rigid_motion_of_the_cells_moves_the_surfaces_rigidly(knee_topology):
    topo = knee_topology
    r = _rotation([0.3, -1.0, 0.2], 1.1)
    t = np.array([0.2, -0.1, 0.4])
    x = topo.vert_rest @ r.T + t
    for name, surf in topo.surfaces.items():
        y = topo.binding(name).deform(x)
        assert np.abs(y - (surf.vertices @ r.T + t)).max() < 1e-8, name


def _bent(topo, rng):
    """A non-affine frame: the leg bent 60 deg about a knee-level axis (more
    the lower the vertex), plus 2 mm of noise per vertex."""
    x = topo.vert_rest.copy()
    pivot = topo.first_joint_point
    below = x[:, 2] < pivot[2]
    ang = np.clip((pivot[2] - x[:, 2]) / 0.1, 0, 1) * np.radians(60)
    for i in np.flatnonzero(below):
        x[i] = _rotation([1, 0, 0], ang[i]) @ (x[i] - pivot) + pivot
    return x + rng.normal(scale=2e-3, size=x.shape)


def test_no_cracks_across_shared_cell_faces(knee_topology, rng):
    """Points just either side of every face two cells share (muscle prisms
    share their slice polygons; fat cells their side faces) land next to each
    other on a deformed frame: the binding has no seams to open."""
    topo = knee_topology
    x = _bent(topo, rng)
    eps = 1e-6
    worst = 0.0
    for name in topo.surfaces:
        cells = topo.surface_cells(name)
        verts = [set(topo.cell_vertices(c).tolist()) for c in cells]
        pts_a, pts_b = [], []
        for i in range(len(cells)):
            for j in range(i + 1, len(cells)):
                shared = sorted(verts[i] & verts[j])
                if len(shared) < 3:
                    continue
                p = topo.vert_rest[shared]
                c = p.mean(axis=0)
                n = np.linalg.svd(p - c)[2][-1]  # the shared face's normal
                pts_a.append(c + eps * n)
                pts_b.append(c - eps * n)
        if not pts_a:
            continue
        src = np.unique(np.concatenate([topo.cell_vertices(c) for c in cells]))
        ya = B.bind(np.array(pts_a), topo.vert_rest, src).deform(x)
        yb = B.bind(np.array(pts_b), topo.vert_rest, src).deform(x)
        worst = max(worst, np.linalg.norm(ya - yb, axis=1).max())
    # 2 mm of noise moves a render point by millimetres; a seam would open as much
    assert worst < 1e-4


def test_far_render_vertices_are_bound_and_counted():
    rest = np.array([[x, y, z] for z in (0.0, 0.04) for x in (0, 0.02) for y in (0, 0.02)], float)
    pts = np.array([[0.01, 0.01, 0.02], [1.0, 1.0, 0.02]])
    b = B.bind(pts, rest, np.arange(len(rest)))
    assert b.far == 1 and np.isfinite(b.weight).all()
    assert np.allclose(b.deform(rest), pts, atol=1e-12)


def test_compiled_and_numpy_kernels_agree(knee_topology, rng):
    topo = knee_topology
    b = topo.binding(SKIN)
    x = _bent(topo, rng)
    a = B.deform(b.base, b.index, b.weight, x, np.empty_like(b.base))
    ref = B._deform_py(b.base, b.index, b.weight, x, np.empty_like(b.base))
    assert np.allclose(a, ref, rtol=0, atol=1e-12)
    f = topo.surfaces[SKIN].faces
    assert np.allclose(B.normals(a, f), B._normals_py(a, f, np.empty_like(a)), atol=1e-9)


def test_colour_maps_on_the_surface_agree_with_the_cells(knee_topology):
    topo = knee_topology
    b = topo.binding(SKIN)
    nfat = len(topo.fat_cells)
    const = b.values(topo.fat_vertex_mean @ np.full(nfat, 0.7))
    assert np.abs(const - 0.7).max() < 1e-9
    # a field that grows with height: the surface's values follow the cells'
    centre = np.array([topo.vert_rest[topo.cell_vertices(c)].mean(axis=0) for c in topo.fat_cells])
    v = b.values(topo.fat_vertex_mean @ centre[:, 2])
    z = topo.surfaces[SKIN].vertices[:, 2]
    inside = (z > centre[:, 2].min()) & (z < centre[:, 2].max())
    assert np.corrcoef(v[inside], z[inside])[0, 1] > 0.99


def test_stage_draws_smooth_and_cells(knee_topology):
    from hybrid.render.stage import Stage
    topo = knee_topology
    nb = len(topo.body_names)
    pos, rot = topo.body_origin, np.tile(np.eye(3), (nb, 1, 1))
    images, nvert = {}, {}
    for surf in ("smooth", "cells"):
        st = Stage(topo, 320, 240, "none", surface=surf)
        try:
            st.update(topo.vert_rest, pos, rot)
            images[surf] = st.render("close")
            # without a colour map the skin is a MuJoCo skin whose vertices the
            # stage writes into the scene each frame: the frame's, not the rest's
            sid = st.model.skin("skin").id
            nvert[surf] = int(st.model.skin_vertnum[sid])
            shift = np.array([0.02, 0.0, 0.0])
            st.update(topo.vert_rest + shift, pos + shift, rot)
            st.render("close")
            scn = st.renderer.scene
            a = 3 * int(scn.skinvertadr[sid])
            drawn = np.asarray(scn.skinvert[a:a + 3 * nvert[surf]]).reshape(-1, 3)
            rest = (topo.surfaces[SKIN].vertices if surf == "smooth"
                    else topo.vert_rest[topo.skin_quads().ravel()])
            np.testing.assert_allclose(drawn, rest + shift, atol=1e-6)
        finally:
            st.close()
    assert nvert["smooth"] == len(topo.surfaces[SKIN].vertices)
    assert nvert["cells"] == 4 * len(topo.fat_cells)
    assert all(im.std() > 5 for im in images.values())
    differ = np.abs(images["smooth"].astype(int) - images["cells"]).max(axis=2) > 20
    assert differ.mean() > 0.01, differ.mean()
    with pytest.raises(ValueError, match="--surface 'mesh'"):
        from hybrid.render.stage import check_surface
        check_surface("mesh")


def test_results_file_carries_the_surfaces(tmp_path):
    import h5py
    from hybrid.render.topology import from_results
    from hybrid.results import open_file
    from hybrid.run import run_scene
    from hybrid.scene import load_scene
    out = tmp_path / "r.h5"
    run_scene(load_scene("single_muscle").with_overrides(duration=0.01), out=out, progress=False)
    with open_file(out) as f:
        topo = from_results(f)
    assert set(topo.surfaces) == set(topo.muscle_names) | ({SKIN} if len(topo.fat_cells) else set())
    name = next(iter(topo.surfaces))
    with h5py.File(out, "a") as f:
        faces = f[f"surfaces/{name}/faces"]
        faces[0, 0] = 10**6
    with pytest.raises(ValueError, match=f"surfaces/{name}/faces index vertex"):
        with open_file(out):
            pass


def test_self_intersections_finds_crossing_triangles_only():
    import trimesh
    from hybrid.elastic.geometry import self_intersections
    box = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    assert len(self_intersections(box.vertices, box.faces)[0]) == 0
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.2, 0.2, -0.5], [0.2, 0.2, 0.5],
                    [0.9, 0.9, 0.0]], float)
    i, j = self_intersections(pos, np.array([[0, 1, 2], [3, 4, 5]]))
    assert (i.tolist(), j.tolist()) == ([0], [1])


def test_extracted_skin_does_not_cross_itself_at_rest(knee_topology):
    """Round the knee (the crease report's region) the rest skin is a clean
    surface: whatever crosses there in flexion, the motion made it."""
    from hybrid.elastic.geometry import self_intersections
    skin = knee_topology.surfaces[SKIN]
    centre = skin.vertices[skin.faces].mean(axis=1)
    around = np.flatnonzero(np.linalg.norm(centre - knee_topology.first_joint_point, axis=1)
                            < 0.15)
    assert len(around) > 1000
    assert len(self_intersections(skin.vertices, skin.faces, around)[0]) == 0


def test_muscles_lie_inside_the_skin_at_rest(knee_topology):
    """No belly shows through the skin: muscle vertices (every 7th, for time)
    lie inside the skin's closed surface (generalized winding number about it)."""
    from hybrid.elastic.distance import winding
    topo = knee_topology
    skin = topo.surfaces[SKIN]
    corners = skin.vertices[skin.faces]
    for name in topo.muscle_names:
        w = winding(topo.surfaces[name].vertices[::7], corners)
        assert w.min() > 0.5, name


def test_antialias_changes_only_the_edges(knee_topology):
    """4x multisampling (stills, ``--antialias``) against none (videos'
    default): the same scene, the pixels apart only along edges."""
    from hybrid.render.stage import Stage
    topo = knee_topology
    nb = len(topo.body_names)
    pos, rot = topo.body_origin, np.tile(np.eye(3), (nb, 1, 1))
    images = {}
    for aa in (True, False):
        st = Stage(topo, 320, 240, "none", antialias=aa)
        try:
            assert st.model.vis.quality.offsamples == (4 if aa else 0)
            st.update(topo.vert_rest, pos, rot)
            images[aa] = st.render("close").astype(int)
        finally:
            st.close()
    diff = np.abs(images[True] - images[False]).max(axis=2)
    assert images[False].std() > 5
    assert 0.0 < (diff > 20).mean() < 0.05, (diff > 20).mean()


def test_the_myoleg_leg_draws_myolegs_own_bones_with_the_whole_foot(knee_topology):
    """The MyoLeg-based anatomy draws MyoLeg's bone meshes (the shipped
    myoleg_bones.h5: its foot has the forefoot and toes), where the physics
    keeps the meshes sliced from the labels (the foot a hindfoot stub); the
    drawn phantom, which has no meshes of its own, draws the sliced ones."""
    from hybrid import data
    from hybrid.anatomy.myoleg import load_bone_meshes
    from hybrid.build import assemble
    from hybrid.render.topology import scene_bones
    from hybrid.scene import load_scene
    own = load_bone_meshes(data.path("myoleg_bones.h5"))
    assert set(knee_topology.bones) == set(own)
    for name, (verts, faces, body) in knee_topology.bones.items():
        np.testing.assert_array_equal(verts, own[name][0])
        np.testing.assert_array_equal(faces, own[name][1])
        assert body in knee_topology.body_names
    sm = assemble(load_scene("knee_flexion"))
    sliced = sm.tissue.bone_meshes["foot"].vertices
    foot = own["foot"][0]
    # the toes reach past the sliced stub by more than 10 cm, the mesh is several
    # geoms (calcaneus, talus, toes: thousands of vertices against tens)
    reach = np.ptp(foot, axis=0).max() - np.ptp(sliced, axis=0).max()
    assert reach > 0.10 and len(foot) > 20 * len(sliced), (reach, len(foot), len(sliced))
    drawn = assemble(load_scene("knee_flexion_drawn"))
    for name, (verts, _, _) in scene_bones(drawn).items():
        np.testing.assert_array_equal(verts, drawn.tissue.bone_meshes[name].vertices)


# -- fold planes ----------------------------------------------------------------
def _plane_case():
    """A hinge on the x axis at the origin, the parent ``a`` above and the
    child ``b`` below (its segment 0.4 m down), and the child turned 120 deg
    so that its segment swings to -y: the concave half is -y."""
    from hybrid.render import fold
    planes = fold.planes([("a", "b", np.zeros(3), [1.0, 0.0, 0.0], [0.0, 0.0, -0.4])])
    rot = np.stack([np.eye(3), _rotation([1.0, 0.0, 0.0], -np.radians(120.0))])
    return fold, planes, rot


def test_fold_plane_holds_each_side_behind_the_bend():
    fold, planes, rot = _plane_case()
    assert len(planes) == 1 and np.allclose(planes[0].normal, [0, 0, 1])
    names, origin = ["a", "b"], np.zeros((2, 3))
    fr = fold.frames(planes, names, origin, origin, rot)
    n, m = fr[0, 1], fr[0, 2]
    assert np.allclose(n, [0, np.sin(np.radians(60)), np.cos(np.radians(60))])  # the bisector
    assert np.allclose(m, [0, -np.cos(np.radians(60)), np.sin(np.radians(60))])  # the concave half
    assert fr[0, 3, 0] == 1.0
    # rest positions: two parent-side, one child-side, one at the plane
    rest = np.array([[0.0, -0.05, 0.05], [0.0, 0.05, 0.05], [0.0, -0.05, -0.05],
                     [0.0, -0.05, 0.0]])
    fb = fold.bind(rest, planes)
    assert sorted(fb.vert.tolist()) == [0, 1, 2] and np.allclose(fb.side[np.argsort(fb.vert)],
                                                                 [1, 1, -1])
    y = np.array([0.03 * m - 0.004 * n,     # parent vertex 4 mm past the plane, concave half
                  -0.03 * m - 0.004 * n,    # the same on the convex half: left alone
                  0.03 * m + 0.006 * n,     # child vertex 6 mm onto the parent's side
                  0.03 * m - 0.004 * n])    # at the apex (rest on the plane): left alone
    out = fold.apply(y.copy(), fb, fr)
    assert np.allclose(out[0], 0.03 * m + fold.GAP * n)
    assert np.allclose(out[2], 0.03 * m - fold.GAP * n)
    assert np.array_equal(out[[1, 3]], y[[1, 3]])
    # a vertex already on its own side beyond the gap does not move
    far = np.array([0.03 * m + 0.01 * n, 0.0 * m, 0.03 * m - 0.01 * n, 0.0 * m])
    assert np.allclose(fold.apply(far.copy(), fb, fr)[[0, 2]], far[[0, 2]])
    # a straight joint: no plane acts
    straight = fold.frames(planes, names, origin, origin, np.stack([np.eye(3)] * 2))
    assert straight[0, 3, 0] == 0.0
    assert np.array_equal(fold.apply(y.copy(), fb, straight), y)


def test_fold_plane_is_continuous_and_compiled_equals_numpy(rng):
    """The hold is a continuous map of the vertices (a small move gives a
    move no larger than a few times it: no jumps at the weights' edges) and
    the compiled pass is the numpy one."""
    fold, planes, rot = _plane_case()
    fr = fold.frames(planes, ["a", "b"], np.zeros((2, 3)), np.zeros((2, 3)), rot)
    rest = rng.uniform(-0.08, 0.08, size=(4000, 3))
    fb = fold.bind(rest, planes)
    y = rng.uniform(-0.08, 0.08, size=(4000, 3))
    a = fold.apply(y.copy(), fb, fr)
    ref = fold._apply_py(y.copy(), fb.vert, fb.plane, fb.side, fb.weight, fr, fold.GAP,
                         fold.CONCAVE)
    assert np.allclose(a, ref, rtol=0, atol=1e-14) and not np.array_equal(a, y)
    dy = rng.normal(scale=1e-7, size=y.shape)
    b = fold.apply(y + dy, fb, fr)
    assert np.abs(b - a).max() < 10 * np.abs(dy).max()


def test_fold_planes_keep_the_rest_pose_and_move_rigidly(knee_topology):
    """At the reference pose the fold planes move nothing (the rest pose
    stays exact); bent, cells and bodies turned and shifted together, the
    held surfaces turn and shift with them."""
    topo = knee_topology
    assert [(p.parent, p.child) for p in topo.folds] == [("femur", "tibia")]
    nb = len(topo.body_names)
    eye = np.stack([np.eye(3)] * nb)
    rest = topo.fold_frames(topo.body_origin, eye)
    for name, surf in topo.surfaces.items():
        assert np.abs(topo.carried(name, topo.vert_rest, rest) - surf.vertices).max() < 1e-9
    # the knee bent 100 deg (the tibia's bodies and the cells below the knee
    # turned about its axis), then everything turned and shifted
    from hybrid.scene import load_scene
    from hybrid.build import assemble
    h = assemble(load_scene("knee_flexion")).first_joint
    bend = _rotation(h.axis, np.radians(100.0))
    below = topo.vert_rest[:, 2] < h.point[2]
    x = topo.vert_rest.copy()
    x[below] = (x[below] - h.point) @ bend.T + h.point
    rot = eye.copy()
    pos = topo.body_origin.copy()
    for b in (topo.body_names.index("tibia"), topo.body_names.index("foot"),
              topo.body_names.index("patella")):
        rot[b] = bend
        pos[b] = (pos[b] - h.point) @ bend.T + h.point
    r, t = _rotation([0.3, -1.0, 0.2], 1.1), np.array([0.2, -0.1, 0.4])
    folds, moved = topo.fold_frames(pos, rot), topo.fold_frames(pos @ r.T + t, r @ rot)
    assert folds[0, 3, 0] == 1.0
    held = 0
    for name in topo.surfaces:
        y = topo.carried(name, x, folds)
        held += int(np.count_nonzero(np.abs(y - topo.binding(name).deform(x)).max(axis=1) > 0))
        z = topo.carried(name, x @ r.T + t, moved)
        assert np.abs(z - (y @ r.T + t)).max() < 1e-8, name
    assert held > 0  # the planes acted on this frame
