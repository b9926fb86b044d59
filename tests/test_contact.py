"""Tissue against tissue (:class:`hybrid.elastic.contact.TissueContact`): the
geometry helpers, both backends, a pressed patch, the knee in deep flexion."""

import dataclasses

import numpy as np
import pytest

from hybrid.anatomy.tissue import SKIN
from hybrid.build import contacts
from hybrid.elastic.contact import TissueContact
from hybrid.elastic.geometry import closest_on_triangles, winding_numbers
from hybrid.elastic.kernels import available

BACKENDS = ["numpy"] + (["numba"] if available() else [])


def _sheet(n: int, z: float, spacing: float = 0.01, flip: bool = False):
    """An ``n x n`` grid of vertices at height ``z`` and its triangles (normal +z,
    or -z with ``flip``)."""
    x, y = np.meshgrid(np.arange(n) * spacing, np.arange(n) * spacing, indexing="ij")
    pos = np.stack([x.ravel(), y.ravel(), np.full(n * n, z)], axis=1)
    tris = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1
            tris += [(a, b, c), (a, c, d)]
    tris = np.array(tris, np.int64)
    return pos, tris[:, ::-1] if flip else tris


def _two_sheets(gap: float, n: int = 6):
    """A lower sheet facing up and an upper one facing down, ``gap`` apart at rest
    (their rest is far apart, so they may touch), the upper one offset by half a
    cell so its vertices project inside the lower sheet's faces."""
    lo, tlo = _sheet(n, 0.0)
    hi, thi = _sheet(n, 0.0, flip=True)
    hi = hi + [0.003, 0.004, 0.0]
    rest = np.concatenate([lo, hi + [0, 0, 0.5]])  # apart at rest
    pos = np.concatenate([lo, hi + [0, 0, gap]])
    tris = np.concatenate([tlo, thi + n * n])
    return rest, pos, tris


def test_closest_points_and_winding_numbers():
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    pts = np.array([[0.2, 0.2, 1.0], [-1.0, -1.0, 0.0], [2.0, 0.0, 0.0], [0.6, 0.6, 0.0],
                    [-0.5, 0.5, 0.3]])
    want = np.array([[0.2, 0.2, 0], [0, 0, 0], [1, 0, 0], [0.5, 0.5, 0], [0, 0.5, 0]])
    np.testing.assert_allclose(closest_on_triangles(pts, a, b, c), want, atol=1e-12)
    # a unit cube's 12 outward triangles
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    w = winding_numbers(np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5], [0.1, 0.9, 0.2]]), v[f])
    np.testing.assert_allclose(w, [1, 0, 1], atol=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
def test_contact_pushes_apart_with_zero_net_impulse(backend):
    rest, pos, tris = _two_sheets(gap=0.001)
    n = len(pos)
    inv_mass = np.full(n, 1 / 0.004)
    c = TissueContact(rest, np.arange(n), tris, distance=0.003, exclude=0.02, depth=0.01,
                      frequency=1e6, dt=1e-3, backend=backend)
    p = pos.copy()
    impulse = np.zeros_like(p)
    for step in range(8):  # each pair opens its gap by at most max_push (0.5 mm) a step
        c.begin(p)
        assert len(c.active_v) > 0
        for _ in range(3):
            c.sweep(p, inv_mass, impulse)
        if step == 0:  # the sheets' two pairs a gap: not yet apart
            gap = p[36:, 2].mean() - p[:36, 2].mean()
            assert gap < 0.001 + 2 * c.max_push + 1e-12, gap
    np.testing.assert_allclose(impulse.sum(axis=0), 0.0, atol=1e-15)  # between tissues
    np.testing.assert_allclose(impulse * inv_mass[:, None], p - pos, atol=1e-15)
    gap = p[36:, 2].mean() - p[:36, 2].mean()
    assert gap > 0.0028  # pushed out to about the contact distance (from 1 mm)


@pytest.mark.parametrize("backend", BACKENDS)
def test_contact_lists_ride_with_a_moving_surface(backend):
    """The skin's list check takes each slab's mean move out: both sheets, 2 cm
    apart, moved 3 cm together keep their lists (the old check, some vertex
    moving half the slack, made them anew); the upper one then moved 1.2 cm
    toward the lower (more than the fine list's 1 cm) makes the fine list
    anew and keeps the coarse one (2 cm)."""
    rest, pos, tris = _two_sheets(gap=0.02)
    c = TissueContact(rest, np.arange(len(pos)), tris, exclude=0.02, backend=backend)
    c.begin(pos)
    fine, coarse = c._ref, c._coarse_ref
    assert c.rebuilds == 1 and c._nslab == 2
    shifted = pos + [0.03, -0.02, 0.01]
    c.begin(shifted)
    assert c._ref is fine and c._coarse_ref is coarse
    shifted[36:, 2] -= 0.012
    c.begin(shifted)
    assert c._ref is not fine and c._coarse_ref is coarse and c.rebuilds == 1
    fresh = TissueContact(rest, np.arange(len(pos)), tris, exclude=0.02, backend=backend)
    fresh.begin(shifted)  # the kept coarse list gave the pairs a new one gives
    np.testing.assert_array_equal(c.active_v, fresh.active_v)
    np.testing.assert_array_equal(c.active_t, fresh.active_t)


def test_contact_backends_agree():
    if len(BACKENDS) < 2:
        pytest.skip("numba is not installed")
    rest, pos, tris = _two_sheets(gap=0.0015)
    rng = np.random.default_rng(3)
    pos = pos + rng.normal(0, 3e-4, pos.shape)
    out = []
    for backend in BACKENDS:
        c = TissueContact(rest, np.arange(len(pos)), tris, exclude=0.02, backend=backend)
        p, impulse = pos.copy(), np.zeros_like(pos)
        cand, tri = c.near_pairs(p)
        c.begin(p)
        for _ in range(5):
            c.sweep(p, np.full(len(p), 250.0), impulse)
        out.append((cand, tri, p, impulse))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])
    np.testing.assert_allclose(out[0][2], out[1][2], rtol=0, atol=1e-14)
    np.testing.assert_allclose(out[0][3], out[1][3], rtol=0, atol=1e-14)


@pytest.mark.parametrize("backend", BACKENDS)
def test_pressed_patch_stops_at_the_contact_distance(backend):
    """The upper sheet falls at 0.5 m/s under gravity onto the lower one, which
    is held (zero inverse mass); the projection with its velocity correction
    stops it at the contact distance (less the compliance's sag, g / w^2 =
    2.5 micrometres at 2,000 rad/s) and leaves it at rest. (Its last row and
    column hang past the lower sheet's edge and fall on.)"""
    rest, pos, tris = _two_sheets(gap=0.02)
    n = len(pos)
    upper = np.arange(36, n)
    inv_mass = np.zeros(n)
    inv_mass[upper] = 1 / 0.004
    dt, g = 1e-3, 9.81
    c = TissueContact(rest, upper, tris[:50], distance=0.003, exclude=0.02, depth=0.01,
                      frequency=2000.0, dt=dt, backend=backend)
    vel = np.zeros_like(pos)
    vel[upper, 2] = -0.5
    p = pos.copy()
    for _ in range(400):
        vel[upper, 2] -= g * dt
        p[upper] += dt * vel[upper]
        impulse = np.zeros_like(p)
        c.begin(p)
        for _ in range(5):
            c.sweep(p, inv_mass, impulse)
        vel += impulse * inv_mass[:, None] / dt
    over = upper[(p[upper, 0] < 0.05) & (p[upper, 1] < 0.05)]
    assert len(over) == 25
    gap = p[over, 2]
    assert np.all(np.abs(gap - (0.003 - g / 2000.0**2)) < 1e-6), (gap.min(), gap.max())
    assert np.abs(vel[over, 2]).max() < 1e-3


@pytest.mark.parametrize("backend", BACKENDS)
def test_vertex_deep_behind_a_face_is_eased_out(backend):
    """A vertex found 9 mm behind a held sheet (within ``depth``: it rose from
    behind or slid in from the side) is moved out by at most ``max_push`` a
    step (0.5 mm at 1 ms: 0.5 m/s), not kicked out in one (a 12-mm move: 12 m/s
    once the velocity correction takes it), and is out at the contact
    distance within the steps that take."""
    pos, tris = _sheet(4, 0.0)
    rest = np.concatenate([pos, [[0.013, 0.014, 0.5]]])
    p = np.concatenate([pos, [[0.013, 0.014, -0.009]]])
    inv_mass = np.zeros(len(p))
    inv_mass[-1] = 250.0
    c = TissueContact(rest, [len(p) - 1], tris, distance=0.003, exclude=0.02, depth=0.01,
                      frequency=2000.0, dt=1e-3, backend=backend)
    z = [p[-1, 2]]
    for _ in range(40):
        c.begin(p)
        for _ in range(5):
            c.sweep(p, inv_mass, np.zeros_like(p))
        z.append(p[-1, 2])
    moves = np.diff(z)
    assert moves.max() <= c.max_push + 1e-12 and moves[0] == pytest.approx(c.max_push)
    assert abs(z[-1] - 0.003) < 1e-4, z[-1]


def test_pairs_close_at_rest_never_touch():
    """A sheet's own neighbours lie in its plane (s = 0 < distance): excluded."""
    pos, tris = _sheet(6, 0.0)
    c = TissueContact(pos, np.arange(len(pos)), tris, exclude=0.02)
    cand, _ = c.near_pairs(pos + np.random.default_rng(0).normal(0, 1e-4, pos.shape))
    assert len(cand) == 0


def test_bad_contact_settings_are_refused():
    pos, tris = _sheet(3, 0.0)
    with pytest.raises(ValueError, match="depth"):
        TissueContact(pos, np.arange(9), tris, depth=0.0)


def _held(angle: float, contact: bool):
    """The knee driven passively to ``angle`` over 0.5 s and held (to 0.7 s),
    on the drawn phantom (its crease the deeper: 32 skin vertices > 1 mm inside
    the skin without contact, against the MyoLeg-based anatomy's 2)."""
    from hybrid.report.moment_arms import sweep_scene
    sc = sweep_scene("knee_flexion_drawn", angle, 0.5)
    mat = dataclasses.replace(sc.materials, tissue_contact=contact)
    return dataclasses.replace(sc, materials=mat).with_overrides(duration=0.7)


@pytest.mark.slow
def test_deep_flexion_contact_keeps_skin_off_skin():
    """Driven to 125 deg and held: with contact, no cell inverts, every fat cell
    keeps J in [0.85, 1.2], and far fewer skin vertices lie more than 1 mm below
    another part of the skin than without (measured: 6 against 32, the
    deepest 16.4 mm against 39: the crease's apex row sinking into the fold;
    see the README)."""
    from hybrid.solvers import make_simulator
    deep = {}
    for contact in (False, True):
        sim = make_simulator(_held(125.0, contact))
        for _ in range(700):
            sim.step()
        assert abs(np.degrees(sim.angle) - 125.0) < 0.1
        pos = sim.state.vert_pos
        j = sim.sm.cell.volumes(pos) / sim.sm.cell.cell_volume
        fat = sim.sm.cell_kind == "fat"
        if contact:
            assert j.min() > 0 and 0.85 <= j[fat].min() and j[fat].max() <= 1.2
            probe = sim.tissue_contact
        else:
            on = dataclasses.replace(sim.sm.scene.materials, tissue_contact=True)
            probe = contacts.tissue_contact(sim.sm.cell, sim.sm.cell_kind, on,
                                            sim.dt / sim.substeps, sim.sm.scene.simulation.backend)
        deep[contact] = int((probe.penetration(pos) > 1e-3).sum())
    assert deep[False] >= 10 and deep[True] <= deep[False] // 3, deep


@pytest.mark.slow
def test_filled_knee_keeps_its_skin_out_of_the_joint():
    """The MyoLeg-based default, driven to 125 deg and held (``hybrid report
    crease``'s runs): the knee's fill (``KNEE_FILL``) puts the posterior skin
    2.5 cm above the joint line 2.4 cm behind the axis (0.6 cm before it).
    Without contact no skin vertex lies deeper than 10 mm inside the skin
    (measured 6.3 mm; before the fill that skin was dragged 26.9 mm into the
    joint); with the skin's contact (4-cm exclusion) none lies more than 1 mm
    inside it (measured 0; the skin-only crease is bimodal, 0 or ~25 mm with
    the contact's details); with the fat kept 1 cm off the bones and
    off the knee's 1.5-cm capsule too, the target: none more than 1 mm
    inside the skin or a bone (measured 0 and 0; without the capsule 2
    vertices 4.2 mm inside the skin at a 6-cm exclusion, or the apex row 22.6
    mm into the gap between the bones at 4 cm; without the bones' contact 3-4
    vertices of the apex row up to 9 mm inside the tibia); every way none
    inside a muscle, no cell inverted, the fat's J within [0.85, 1.2].
    The smooth render skin, held by the knee's fold plane
    (:mod:`hybrid.render.fold`), crosses itself in 34 pairs of triangles
    there and lies 1.7 mm inside a muscle's render surface at most (294 and
    3.6 mm carried by the cells alone)."""
    from hybrid.build import assemble
    from hybrid.report.crease import held_scene, measure_held
    sm = assemble(held_scene("knee_flexion", 125.0, "off"))
    rest = sm.cell.vert_rest
    skin = (sm.tissue.vert_class[sm.vert_index] & SKIN) > 0
    above = skin & (np.abs(rest[:, 2] - 0.545) < 0.01)  # the slice 2.5 cm above the axis
    assert rest[above, 1].min() < -0.02  # its posterior skin, m behind the axis (y = 0)
    assert sm.scene.materials.contact_capsule_radius > 0  # the scene's capsule
    off, on, bones = (measure_held("knee_flexion", (125.0, c))
                      for c in ("off", "skin", "skin+bones"))
    for r in (off, on, bones):
        assert abs(r["reached_deg"] - 125.0) < 0.1
        assert r["inverted"] == 0 and r["skin_in_muscle"] == 0
        assert 0.85 <= r["fat_j_min"] and r["fat_j_max"] <= 1.2
    assert off["skin_in_skin_mm"] < 10.0 and on["skin_in_skin"] == 0, (off, on)
    assert off["skin_in_bone"] > 0 and bones["skin_in_bone"] == 0, (off, bones)
    assert bones["skin_in_skin"] == 0, bones
    assert bones["render_skin_crossings"] < 100 and bones["render_skin_in_muscle_mm"] < 2.5, bones


@pytest.mark.slow
def test_render_skin_at_the_main_jobs_deepest_frame():
    """``hybrid report crease``'s ``scene`` row: the main job as it ships, at
    its deepest frame (136 deg, the end stop). Its render skin, held by the
    knee's fold plane, crosses itself in 93 pairs of triangles within 15 cm
    of the knee and lies 1.1 mm inside a muscle's render surface at most
    (carried by the cells alone, from its results file: 405 pairs, 222
    vertices up to 20 mm inside a muscle); no cell inverted."""
    from hybrid.data import MAIN_SCENE
    from hybrid.report.crease import AS_SHIPPED, measure_held
    r = measure_held(MAIN_SCENE, (None, AS_SHIPPED))
    assert r["contact"] == AS_SHIPPED and r["reached_deg"] > 135.0, r
    assert r["inverted"] == 0
    assert r["render_skin_crossings"] < 200 and r["render_skin_in_muscle_mm"] < 2.5, r


def test_knee_capsule_is_a_cylinder_on_the_femur():
    """``contact_capsule_radius``: the bones' contact gets one more obstacle,
    on the knee's parent body (the femur), whose field is the cylinder's
    signed distance round the knee axis (the radial distance less R, within
    the facets' and the grid's error, off the axis' ridge, where the trilinear
    field rounds it); a joint the anatomy lacks is refused by name."""
    from hybrid.build import assemble
    from hybrid.rules import InvalidValue
    from hybrid.scene import load_scene, parse_scene
    sc = load_scene("knee_flexion")
    sm = assemble(sc)
    bones = contacts.bone_meshes(sm.body_defs, sm.tissue.bone_meshes)
    obstacles = contacts.obstacles(sm.body_defs, sm.body_names, sm.tissue.bone_meshes,
                                   sc.materials, "knee")
    assert len(obstacles) == len(bones) + 1
    body, mesh = obstacles[-1]
    h = sm.first_joint
    assert sm.body_names[body] == sm.body_names[h.parent] and mesh.is_watertight
    from hybrid.elastic.distance import bone_field
    field = bone_field(mesh, 0.003, 0.02)
    r = sc.materials.contact_capsule_radius
    side = np.cross(h.axis, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    pts = h.point + np.outer([0.5 * r, 0.8 * r, 1.5 * r, r + 0.01], side)
    phi, _ = field.sample(pts)
    assert np.allclose(phi, [-0.5 * r, -0.2 * r, 0.5 * r, 0.01], atol=3e-4), phi
    off = dataclasses.replace(sc.materials, contact_capsule_radius=0.0)
    assert len(contacts.obstacles(sm.body_defs, sm.body_names, sm.tissue.bone_meshes,
                                  off, "knee")) == len(bones)
    with pytest.raises(InvalidValue, match=r"\[materials\] contact_capsule_joint = 'elbow' "
                       r"names no joint of the myoleg anatomy"):
        parse_scene({"name": "capsule", "anatomy": {"source": "myoleg"},
                     "materials": {"contact_capsule_joint": "elbow",
                                   "contact_capsule_radius": 0.015}})


def test_crease_probe_depth_inside_a_closed_surface():
    """The crease report's depth inside a surface: a point inside a box lies
    its distance to the nearest face deep, a point outside 0."""
    import trimesh
    from hybrid.report.crease import _inside
    box = trimesh.creation.box(extents=(0.1, 0.06, 0.04))
    tri = box.vertices[box.faces]
    pts = np.array([[0.0, 0.0, 0.0], [0.045, 0.0, 0.0], [0.0, 0.0, 0.015],
                    [0.06, 0.0, 0.0], [0.0, 0.0, 0.03]])
    np.testing.assert_allclose(_inside(pts, tri), [0.02, 0.005, 0.005, 0.0, 0.0], atol=1e-12)


@pytest.mark.skipif(not available(), reason="needs numba")
def test_skin_penetration_backends_agree_in_deep_flexion():
    """The probe of skin in skin (:meth:`TissueContact.penetration`) compiled
    and in numpy on the knee swung to its end stop without contact (skin
    folded into skin behind it): the same depths to round-off, some of them
    centimetres."""
    from hybrid.report.crease import TissueProbe
    from hybrid.scene import load_scene
    from hybrid.solvers import make_simulator
    sim = make_simulator(load_scene("knee_flexion"))
    contact = TissueProbe(sim.sm).contact
    for _ in range(400):
        sim.step()
    depth = {}
    for backend in ("numpy", "numba"):
        contact.backend = backend
        depth[backend] = contact.penetration(sim.state.vert_pos)
    np.testing.assert_allclose(depth["numba"], depth["numpy"], rtol=0, atol=1e-12)
    assert (depth["numpy"] > 1e-3).sum() >= 3 and depth["numpy"].max() > 0.01  # measured 9, 27 mm


# -- the bones as obstacles (FieldContact on a DistanceField) ----------------

def _sphere_field(radius=0.03, spacing=0.003, margin=0.02):
    import trimesh
    from hybrid.elastic.distance import DistanceField
    s = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    return DistanceField.from_surface(s.vertices[s.faces], spacing, margin)


def test_distance_field_of_a_sphere_is_its_signed_distance():
    """Within 1 cm of a 3-cm sphere (an icosphere, its facets' sag 0.1 mm),
    the trilinear field at 3 mm is the closed form ``|x| - R`` within 0.3 mm
    (measured 0.13), its gradient the radial direction within 5 deg (4.3);
    out to 1.5 cm within 0.3 mm too (0.16: the grid's values exact, with
    numba; without, within half a spacing); the sign is right wherever the
    distance exceeds 0.5 mm."""
    f = _sphere_field()
    rng = np.random.default_rng(4)
    p = rng.uniform(f.origin, f.upper, (4000, 3))
    true = np.linalg.norm(p, axis=1) - 0.03
    phi, grad = f.sample(p)
    band = np.abs(true) < 0.01
    assert np.abs(phi - true)[band].max() < 3e-4
    assert np.abs(phi - true)[np.abs(true) < 0.015].max() < (3e-4 if available()
                                                             else 0.5 * f.spacing)
    off = np.abs(true) > 5e-4
    assert np.all(np.sign(phi[off]) == np.sign(true[off]))
    u = grad[band] / np.linalg.norm(grad[band], axis=1)[:, None]
    cos = np.einsum("ij,ij->i", u, p[band] / np.linalg.norm(p[band], axis=1)[:, None])
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 5.0
    assert not f.contains(f.upper + 1e-3)[()] and f.contains(f.origin)[()]


def _box_field():
    """A thin box (6 x 2.4 x 1.2 cm, like a bone's crest: sharp edges and
    corners) turned off the grid's axes, its field at 3 mm, and the closed-form
    signed distance at the field's grid points."""
    import trimesh
    from hybrid.elastic.distance import DistanceField
    from hybrid.elastic.rotation import rodrigues
    rot = rodrigues(np.array([[0.3, -0.5, 0.7]]))[0]
    half = np.array([0.03, 0.012, 0.006])
    box = trimesh.creation.box(extents=2 * half)
    f = DistanceField.from_surface(box.vertices[box.faces] @ rot.T, 0.003, 0.02)
    axes = [f.origin[d] + f.spacing * np.arange(f.shape[d]) for d in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    q = np.abs(grid @ rot) - half
    true = np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
    return f, true


@pytest.mark.skipif(not available(), reason="the exact field is built with numba")
def test_distance_field_of_a_box_is_exact_at_its_grid_points():
    """At every grid point, edges and corners included, the field is the exact
    signed distance (the sign by the winding number near the surface: the
    nearest triangle's side was wrong at edges and corners of the bones'
    meshes), so its slope is at most 1: the bound the bones' contact skips
    reads by."""
    f, true = _box_field()
    np.testing.assert_allclose(f.values.ravel(), true, rtol=0, atol=1e-12)
    assert 0.99 < f.slope <= 1.0 + 1e-12


def test_distance_field_without_numba_is_near_the_exact_one(monkeypatch):
    """The numpy fallback (no numba): within half a spacing of the exact
    distance, the sign right at every grid point."""
    from hybrid.elastic import distance
    monkeypatch.setattr(distance.kernels, "available", lambda: False)
    f, true = _box_field()
    assert np.abs(f.values.ravel() - true).max() < 0.5 * f.spacing
    assert np.all(np.sign(f.values.ravel()) == np.sign(true))


def test_bad_distance_field_settings_are_refused():
    from hybrid.elastic.distance import DistanceField
    with pytest.raises(ValueError, match="closed surface"):
        DistanceField.from_surface(np.zeros((0, 3, 3)))
    with pytest.raises(ValueError, match="margin"):
        DistanceField.from_surface(np.eye(3)[None], spacing=0.01, margin=0.01)


def _field_contact(backend, rest, frequency=1e6):
    from hybrid.elastic.contact import FieldContact
    return FieldContact([_sphere_field()], np.zeros((1, 3)), rest, np.arange(len(rest)),
                        distance=0.003, exclude=0.005, frequency=frequency, dt=1e-3,
                        backend=backend)


@pytest.mark.parametrize("backend", BACKENDS)
def test_field_contact_pushes_vertices_out_of_a_moved_body(backend):
    """Vertices 4.5 cm out at rest, put 2.5 cm from a sphere's centre after it
    has turned and moved (the field posed by ``place``): the sweeps bring
    each to the contact distance off its surface (3.3 cm from its centre),
    along the radius (within 5 deg: the field's gradient; measured 4.1); what
    the vertices gain the body loses (the impulses
    and the reactions sum to zero, pair by pair)."""
    from hybrid.simulation import rotation_about
    rng = np.random.default_rng(5)
    u = rng.normal(size=(60, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    c = _field_contact(backend, 0.045 * u)
    r, o = rotation_about(np.array([0.0, 0.6, 0.8]), 0.7), np.array([0.01, -0.02, 0.03])
    c.place(r[None], o[None])
    pos = o + 0.025 * u
    p, impulse = pos.copy(), np.zeros_like(pos)
    c.begin(p)
    for _ in range(4):
        c.sweep(p, np.full(len(p), 50.0), impulse)
    d = np.linalg.norm(p - o, axis=1)
    assert np.abs(d - 0.033).max() < 4e-4, (d.min(), d.max())
    radial = np.einsum("ij,ij->i", (p - pos) / np.linalg.norm(p - pos, axis=1)[:, None], u)
    assert radial.min() > np.cos(np.radians(5.0))
    np.testing.assert_allclose(impulse[c.pair_v] + c.reaction, 0.0, atol=1e-15)
    np.testing.assert_allclose(impulse * 50.0, p - pos, atol=1e-15)
    assert c.touching == 0 or c.deepest < 0  # the last sweep: none left inside


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_field_contact_list_follows_a_moving_body(backend):
    """The bones' pair list is kept while the vertices and the body stay put,
    and made anew when the body moves onto vertices it left out (the check
    is in the body's frame): vertices 6 cm from a 3-cm sphere's centre (3 cm
    out, farther than the list's reach), the sphere posed by ``place_ahead``
    3.5 cm over in 0.1 s: the list is made anew and the sweeps push the
    vertices it now covers to the contact distance off its new surface."""
    from hybrid.elastic.contact import FieldContact
    rng = np.random.default_rng(8)
    u = rng.normal(size=(60, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    p = 0.06 * u
    c = FieldContact([_sphere_field(margin=0.05)], np.zeros((1, 3)), p, np.arange(len(p)),
                     distance=0.003, exclude=0.005, frequency=1e6, dt=1e-3, backend=backend)
    c.begin(p)
    c.begin(p)
    assert c.rebuilds == 1 and len(c._listed[0]) == 0  # all left out
    zero = np.zeros((1, 3))
    c.place_ahead((np.eye(3)[None], zero, zero, np.array([[0.35, 0.0, 0.0]])), np.array([0]),
                  0.1)
    c.begin(p)
    assert c.rebuilds == 2 and len(c.pair_v) > 0
    for _ in range(4):
        c.sweep(p, np.full(len(p), 50.0), np.zeros_like(p))
    d = np.linalg.norm(p - [0.035, 0.0, 0.0], axis=1)
    assert d.min() > 0.033 - 4e-4, d.min()


def test_field_contact_keeps_near_vertices_where_they_were():
    """A vertex 1 mm off the surface at rest (nearer than the contact
    distance) is kept 1 mm off, not thrown out to 3 mm; one 1 cm inside at
    rest (deeper than ``exclude``) is left alone; one 1 mm inside is kept no
    deeper."""
    rest = np.array([[0.031, 0, 0], [0.02, 0, 0], [0.029, 0, 0], [0.05, 0, 0]])
    c = _field_contact("numpy", rest)
    assert c.free[:, 0].tolist() == [True, False, True, True]
    p, impulse = rest.copy(), np.zeros_like(rest)
    c.begin(p)
    c.sweep(p, np.full(4, 50.0), impulse)
    np.testing.assert_allclose(p, rest, atol=3e-4)  # the field's error, not a push
    p[:, 0] -= 0.004  # all pressed 4 mm in
    for _ in range(3):
        c.sweep(p, np.full(4, 50.0), impulse)
    phi = np.linalg.norm(p, axis=1) - 0.03
    assert abs(phi[0] - 0.001) < 4e-4 and abs(phi[2] + 0.001) < 4e-4 and abs(phi[3] - 0.016) < 1e-9
    assert p[1, 0] == pytest.approx(0.016)


@pytest.mark.slow
def test_field_contact_backends_agree():
    if len(BACKENDS) < 2:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(6)
    u = rng.normal(size=(80, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    pos = u * rng.uniform(0.02, 0.04, (80, 1))
    out = []
    for backend in BACKENDS:
        c = _field_contact(backend, 0.05 * u, frequency=2000.0)
        p, impulse = pos + (0.0, 0.0, 0.06), np.zeros_like(pos)
        lists = []
        for step in range(3):  # the list kept, then made anew after a move
            c.begin(p)
            lists.append(c.rebuilds)
            for _ in range(3):
                c.sweep(p, np.full(len(p), 50.0), impulse)
            if step == 1:  # the points moved onto the sphere: some left out come near
                p -= (0.0, 0.0, 0.06)
        out.append((p, impulse, c.reaction.copy(), c.touching, lists))
    for a, b in zip(out[0][:3], out[1][:3]):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)
    assert out[0][3] == out[1][3]
    assert out[0][4] == out[1][4] == [1, 1, 2]


def test_bone_contact_loads_reach_the_bones():
    """knee_flexion with the skin's contact and the bones' (``contact_bones``),
    free, to 0.35 s (the bones and the knee's capsule as obstacles): the fat
    touches the bones (pairs within the contact
    distance), the knee still passes 90 deg (at 0.18 s, as without), and the
    joint's torque parts, the bone contact's reaction among the constraints',
    sum to what MuJoCo received."""
    from hybrid.scene import load_scene
    from hybrid.solvers import make_simulator
    sc = load_scene("knee_flexion").with_overrides(duration=0.35)
    sc = dataclasses.replace(sc, materials=dataclasses.replace(
        sc.materials, tissue_contact=True, contact_bones=True))
    sim = make_simulator(sc)
    assert sim.bone_contact is not None and len(sim.bone_contact.fields) == 7  # 6 bones, capsule
    touched, passed = 0, None
    for i in range(350):
        sim.step()
        touched = max(touched, sim.bone_contact.touching)
        if passed is None and np.degrees(sim.angle) > 90.0:
            passed = sim.time
        if i % 25 == 24:
            knee = sim.frame(with_positions=False)["joints"]["knee"]
            assert abs(knee["unattributed_torque"]) < 1e-9
            assert knee["tissue_torque"] == pytest.approx(sim.joint_qfrc[0], rel=1e-10, abs=1e-10)
    assert touched > 0 and passed is not None and passed < 0.19


@pytest.mark.slow
def test_pair_lists_do_not_change_the_run():
    """The contacts' Verlet lists (the skin's coarse and fine slacks, the
    bones' margin) set only how often the pairs are listed, and the bones'
    slope bounds only which pairs are read: knee_flexion with both contacts,
    free (the shank swinging up at up to ~10 rad/s), runs bit for bit the same
    with the bones' pairs listed and read every projection and the skin's
    with other slacks (before the skin's in-face test was a distance, a list
    1 cm wider moved the knee by 0.04 deg over 0.6 s)."""
    from hybrid.scene import load_scene
    from hybrid.solvers import make_simulator
    sc = load_scene("knee_flexion")
    sc = dataclasses.replace(sc, materials=dataclasses.replace(
        sc.materials, tissue_contact=True, contact_bones=True))
    runs = []
    for skin_slacks, bone_margin in (((None, None), None), ((0.015, 0.04), 0.0)):
        sim = make_simulator(sc)
        if bone_margin is not None:
            sim.tissue_contact.MARGIN, sim.tissue_contact.COARSE = skin_slacks
            sim.bone_contact.MARGIN = bone_margin
            sim.bone_contact._slope[:] = 1e30  # no bound decides a pair: every one read
        for _ in range(250):
            sim.step()
        runs.append((sim.state.vert_pos.copy(), sim.angle, sim.tissue_contact.rebuilds,
                     sim.bone_contact.rebuilds))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1] and np.degrees(runs[0][1]) > 60.0
    assert runs[0][2] != runs[1][2] and runs[0][3] < runs[1][3], runs[0][2:] + runs[1][2:]


def test_crease_section_cuts_a_box_into_its_outline():
    """The section figure's cut (``hybrid.report.crease._cut``): a box cut by a
    plane across it gives segments along its outline in that plane, whose
    lengths sum to the outline's perimeter."""
    import trimesh
    from hybrid.report.crease import _cut
    box = trimesh.creation.box(extents=(0.1, 0.06, 0.04))
    seg = _cut(np.asarray(box.vertices), np.asarray(box.faces), 0.013)
    assert seg.shape[1:] == (2, 2)
    assert np.allclose(np.abs(seg[..., 0]).max(), 0.03) and np.allclose(np.abs(seg[..., 1]).max(), 0.02)
    length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1).sum()
    assert length == pytest.approx(2 * (0.06 + 0.04))
    assert len(_cut(np.asarray(box.vertices), np.asarray(box.faces), 0.2)) == 0  # misses it


@pytest.mark.slow
def test_one_call_stage_and_dense_exclusion_change_nothing():
    """Two shortcuts of the numba backend are exact: a volume stage swept with
    its contacts in one call (:func:`hybrid.elastic.kernels.project_stage`)
    gives the same run as its sweeps called one by one (knee_flexion with both
    contacts, 200 steps: positions, the contacts' counts and the bones'
    reactions to the bit); and the skin's broad phase with its exclusion as a
    dense mask finds the same pairs as with the sorted rows searched."""
    if "numba" not in BACKENDS:
        pytest.skip("numba is not installed")
    from hybrid.elastic.volume import VolumeConstraint
    from hybrid.scene import load_scene
    from hybrid.solvers import make_simulator
    sc = load_scene("knee_flexion")
    sc = dataclasses.replace(sc, materials=dataclasses.replace(
        sc.materials, tissue_contact=True, contact_bones=True))
    runs = []
    for one_call in (True, False):
        sim = make_simulator(sc)
        if not one_call:
            sim.integrator.volume._stage_call = lambda *a: False
        calls = []
        stage = VolumeConstraint._stage_call

        def counted(self, *a, _f=stage, _c=calls):
            done = _f(self, *a)
            _c.append(done)
            return done
        if one_call:
            sim.integrator.volume._stage_call = counted.__get__(sim.integrator.volume)
        for _ in range(200):
            sim.step()
        tc, bc = sim.tissue_contact, sim.bone_contact
        runs.append((sim.state.vert_pos.copy(), tc.touching, tc.deepest, bc.touching,
                     bc.deepest, bc.reaction.copy()))
        if one_call:
            assert calls and all(calls)
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)
    assert runs[0][3] > 0  # the bones' contact acted
    tc = sim.tissue_contact
    pos = sim.state.vert_pos
    assert tc._excl_mask.size  # the knee's surface is small enough for the mask
    dense = tc.near_pairs(pos, tc.COARSE)
    mask, tc._excl_mask = tc._excl_mask, np.zeros((0, 0), np.uint8)
    try:
        searched = tc.near_pairs(pos, tc.COARSE)
        grown = tc.near_pairs(pos, 0.1)  # a wide slack: many pairs, most excluded ones
    finally:
        tc._excl_mask = mask
    for a, b in zip(dense, searched):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(tc.near_pairs(pos, 0.1), grown):
        np.testing.assert_array_equal(a, b)
    assert len(grown[0]) > len(dense[0])
