"""Hill-type muscle on the cells: the fibre force along the path, its implicit
parts, the volume constraint, and what reaches the bones."""

import dataclasses

import numpy as np
import pytest

from conftest import column_model
from hybrid.elastic import VolumeConstraint, make_control, make_integrator, make_state
from hybrid.elastic.kernels import available
from hybrid.muscles.fibres import V_MAX, FibrePaths, HillParameters
from hybrid.muscles.hill import (active_force_length, force_velocity_inverse,
                                 passive_force_length)

BACKENDS = ["numpy"] + (["numba"] if available() else [])


@pytest.mark.parametrize("backend", BACKENDS)
def test_volume_projection_restores_volumes_and_keeps_momentum(backend):
    m = column_model(ncell=6, n_gon=6)
    rng = np.random.default_rng(1)
    pos = m.vert_rest + rng.normal(0, 1e-3, m.vert_rest.shape)
    pos[m.kin_vert] = m.vert_rest[m.kin_vert]
    vc = VolumeConstraint(m, np.arange(m.ncell), iterations=3, backend=backend)
    assert vc.ncolour >= 2  # neighbours share vertices: not all in one colour
    before = np.abs(vc.volumes(pos) / vc.v0 - 1).max()
    p = pos.copy()
    impulse = vc.project(p)
    assert before > 0.05 and np.abs(vc.volumes(p) / vc.v0 - 1).max() < 1e-5
    # with the default tolerance a cell within 0.01 % is left: every cell ends inside it
    q = pos.copy()
    loose = VolumeConstraint(m, np.arange(m.ncell), iterations=3, backend=backend, tol=1e-4)
    loose.project(q)
    assert np.abs(loose.volumes(q) / loose.v0 - 1).max() < loose.tol
    np.testing.assert_array_equal(p[m.kin_vert], pos[m.kin_vert])  # bones do not move
    # free vertices moved by impulse / m; the kinematic ones take the reaction
    free = m.free_vert
    np.testing.assert_allclose(impulse[free] / m.vert_mass[free, None], p[free] - pos[free],
                               rtol=1e-9, atol=1e-15)
    assert np.abs(impulse.sum(axis=0)).max() < 1e-12 * np.abs(impulse).max()


def test_volume_projection_backends_agree():
    if len(BACKENDS) < 2:
        pytest.skip("numba is not installed")
    m = column_model(ncell=5, n_gon=5)
    pos = m.vert_rest + np.random.default_rng(2).normal(0, 1e-3, m.vert_rest.shape)
    out = []
    for b in BACKENDS:
        p = pos.copy()
        out.append((p, VolumeConstraint(m, np.arange(m.ncell), 2, b).project(p)))
    np.testing.assert_allclose(out[0][0], out[1][0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(out[0][1], out[1][1], rtol=0, atol=1e-18)


def test_over_relaxed_sweeps_keep_soft_tissue_nearer_its_volume():
    """Each cell's correction times ``relaxation`` (SOR). On soft tissue
    stepped in time (a column of 12 cells, k = 50 N/m, under gravity,
    shaken), where the elastic forces and the projection meet every step,
    1.25 keeps every cell nearer its volume than plain Gauss-Seidel with the
    same sweeps (measured: 2.8 against 4.0 % with one, 0.81 against 1.12 %
    with two; the knee's 5 and 3 sweeps: 2.1 against 4.4 % for a muscle
    cell). A single projection from far off converges faster without it;
    the backends agree and momentum is kept either way; outside (0, 2) it is
    refused."""
    m = column_model(ncell=12, n_gon=6, k=50.0, gravity=(0, 0, -9.81), cell_mass=0.01)
    cells = np.arange(m.ncell)
    for sweeps in (1, 2):
        worst = {}
        for w in (1.0, 1.25):
            vc = VolumeConstraint(m, cells, sweeps, relaxation=w)
            integ = make_integrator("symplectic", m, 1e-3, volume=vc)
            st = make_state(m)
            ctrl = make_control(m, st)
            st.vert_vel[m.free_vert] += np.random.default_rng(0).normal(0, 0.05,
                                                                        (len(m.free_vert), 3))
            worst[w] = 0.0
            for _ in range(400):
                integ.step(st, ctrl)
                worst[w] = max(worst[w], np.abs(vc.volumes(st.vert_pos) / vc.v0 - 1).max())
        assert worst[1.25] < 0.85 * worst[1.0], (sweeps, worst)
    pos = m.vert_rest + np.random.default_rng(6).normal(0, 1.5e-3, m.vert_rest.shape)
    pos[m.kin_vert] = m.vert_rest[m.kin_vert]
    out = []
    for b in BACKENDS:
        p = pos.copy()
        impulse = VolumeConstraint(m, cells, 2, b, relaxation=1.25).project(p)
        assert np.abs(impulse.sum(axis=0)).max() < 1e-12 * np.abs(impulse).max()
        out.append(p)
    np.testing.assert_allclose(out[0], out[-1], rtol=0, atol=1e-15)
    for bad in (0.0, 2.0):
        with pytest.raises(ValueError, match="relaxation"):
            VolumeConstraint(m, cells, 2, relaxation=bad)


def test_per_cell_sweep_counts():
    """A count per cell: the uniform array is the scalar, bit for bit; mixed
    counts (the knee's 5 for muscle, 3 for fat cells) give the same on both
    backends, and the cells swept most end nearest their volume."""
    m = column_model(ncell=6, n_gon=5)
    pos = m.vert_rest + np.random.default_rng(4).normal(0, 2e-3, m.vert_rest.shape)
    pos[m.kin_vert] = m.vert_rest[m.kin_vert]
    cells = np.arange(m.ncell)
    for b in BACKENDS:
        p, q = pos.copy(), pos.copy()
        VolumeConstraint(m, cells, 3, b).project(p)
        VolumeConstraint(m, cells, np.full(m.ncell, 3), b).project(q)
        np.testing.assert_array_equal(p, q)
    mixed = np.array([6, 1, 6, 1, 6, 1])
    out = []
    for b in BACKENDS:
        p = pos.copy()
        vc = VolumeConstraint(m, cells, mixed, b)
        assert vc.iterations == 6
        out.append((p, vc.project(p)))
    for p, _ in out[1:]:
        np.testing.assert_allclose(p, out[0][0], rtol=0, atol=1e-15)
    err = np.abs(m.volumes(out[0][0]) / m.cell_volume - 1)
    assert err[mixed == 6].max() < 1e-4 < err[mixed == 1].max()
    with pytest.raises(ValueError, match="one per cell"):
        VolumeConstraint(m, cells, np.ones(3, int))


def test_fibre_force_is_minus_tension_times_the_path_gradient():
    """``-T dL/dx`` with L the regularised centroid path, checked against
    central differences; it sums to zero over the muscle (an internal force
    but for what the ends pass on)."""
    m = column_model(ncell=4, n_gon=4, fixed_bottom=False)
    pos = m.vert_rest + np.random.default_rng(3).normal(0, 2e-3, m.vert_rest.shape)
    fib = FibrePaths(m, np.zeros(m.ncell, np.int64), 1)

    def soft_length(x):
        p = fib.ring @ x
        d = p[fib.seg_b] - p[fib.seg_a]
        return np.sqrt((d * d).sum(axis=1) + fib.seg_eps**2).sum()

    _, _, path = fib.geometry(pos, np.zeros_like(pos))
    f = fib.vertex_forces(fib.node_forces(np.array([3.0]), path))
    e = 1e-7
    num = np.zeros_like(pos)
    for v in range(m.nvert):  # a test, not a time step
        for j in range(3):
            a, b = pos.copy(), pos.copy()
            a[v, j] += e
            b[v, j] -= e
            num[v, j] = -3.0 * (soft_length(a) - soft_length(b)) / (2 * e)
    np.testing.assert_allclose(f, num, atol=1e-6 * np.abs(num).max())
    assert np.abs(f.sum(axis=0)).max() < 1e-12


def _shorten_against_load(backend, load_frac=0.8, f0=100.0, l_opt=0.2, dt=1e-4, steps=600):
    """One prism cell (the muscle) on a fixed base, fully active, its top ring
    pulled away by a constant load: returns (times, lengths, rates, model)."""
    m = column_model(ncell=1, n_gon=4, k=1.0, cell_mass=0.01, height=0.05)
    fib = FibrePaths(m, np.zeros(1, np.int64), 1, solved=[0], backend=backend)
    rest = fib.lengths(m.vert_rest)
    hill = HillParameters(np.array([f0]), np.array([l_opt]), rest, np.ones(1))
    integ = make_integrator("symplectic", m, dt, backend=backend)
    state = make_state(m)
    ctrl = make_control(m, state)
    top = np.flatnonzero(m.vert_rest[:, 2] > 0.04)
    load = np.zeros((m.nvert, 3))
    load[top, 2] = load_frac * f0 / len(top)
    out = []
    for i in range(steps):
        length, rate, path = fib.geometry(state.vert_pos, state.vert_vel)
        tension, c, k = hill.tension(np.ones(1), length, rate)
        ctrl.vert_force = fib.vertex_forces(fib.node_forces(tension, path)) + load
        integ.step(state, ctrl)
        fib.implicit_step(path, tension, c, k, dt, state.vert_pos, state.vert_vel)
        out.append((state.time, length[0], rate[0]))
    return np.array(out), hill, state


@pytest.mark.parametrize("backend", BACKENDS)
def test_shortening_against_a_constant_load_reaches_the_force_velocity_speed(backend):
    """Fully active, f_L ~ 1 (the fibres are long against the shortening),
    the load 0.8 F0: the muscle shortens at the speed where
    F0 (f_V(v) f_L + f_PE) = load, within 10 %; the force-velocity damping
    (~1,000 N s/m on 12 g) is implicit, so 0.1 ms steps hold it."""
    out, hill, _ = _shorten_against_load(backend)
    t, length, rate = out.T
    late = t > t[-1] - 0.02
    v = np.mean(np.gradient(length, t)[late])
    l_norm, _ = hill.normalised(length[late].mean(), 0.0)
    want_fv = (0.8 - passive_force_length(l_norm)) / active_force_length(l_norm)
    want = force_velocity_inverse(want_fv) * V_MAX * hill.l_opt[0]
    assert v < 0 and abs(v / want - 1) < 0.10


def test_fibre_implicit_step_backends_agree():
    if len(BACKENDS) < 2:
        pytest.skip("numba is not installed")
    a = _shorten_against_load("numpy", steps=200)
    b = _shorten_against_load("numba", steps=200)
    np.testing.assert_allclose(a[2].vert_pos, b[2].vert_pos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a[0], b[0], rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_isometric_force_reaches_both_bones_and_follows_force_length():
    """Knee held at 0 and 30 deg, hamstrings fully active: each muscle's force
    on its insertion bones equals its origin's within 5 % and its fibre force
    within 10 % (it flows through its own cells; the neighbours' merged
    vertices do not short-circuit it), and the fibre force is F0 (f_L + f_PE)
    at the normalised length recomputed here from the vertex positions."""
    from hybrid.report.isometric import hold_scene
    from hybrid.solvers import make_simulator
    for angle in (0.0, 30.0):
        sim = make_simulator(hold_scene("knee_flexion", angle, 0.3, 0.25))
        for _ in range(550):
            sim.step()
        fr = sim.frame(with_positions=False)["muscle"]
        m = sim.sm.muscles
        fib = m.fibres
        p = fib.ring @ sim.state.vert_pos
        seg = np.linalg.norm(p[fib.seg_b] - p[fib.seg_a], axis=1)
        length = np.bincount(fib.seg_muscle, seg, m.nmuscle)
        if m.tendons is not None:  # and the tendons' paths past the bellies
            td = m.tendons
            pts = sim.tendon_points()[0]
            length += np.bincount(td.muscle, td.lengths(m.tendon_ring @ sim.state.vert_pos, pts)
                                  - td.rest_length, m.nmuscle)
        for i in m.active:
            f = fr["tension"][i]
            assert abs(fr["force_at_insertion"][i] / fr["force_at_origin"][i] - 1) < 0.05
            assert abs(fr["force_at_insertion"][i] / f - 1) < 0.10
            h = m.hill
            ln = h.norm_rest[i] + (length[i] - h.l_rest[i]) / h.l_opt[i]
            want = h.f0[i] * (active_force_length(ln) + passive_force_length(ln))
            assert f == pytest.approx(want, rel=0.05)
        # measured 4,340 N at 0 deg (near their optimal lengths) and 2,210 N at 30
        # (the semimembranosus' 6.9-cm fibres down to 0.53 of it)
        assert fr["tension"][m.active].sum() > (3000 if angle == 0.0 else 1500)


@pytest.mark.slow
def test_knee_keeps_muscle_and_fat_volumes():
    """Flexing to the end stop (0.4 s): every muscle's volume within 1 % of
    its rest volume, every muscle cell within 3 %, every fat cell within 5 %
    (the volume constraint: the scene's 5 muscle and 3 fat sweeps a step,
    over-relaxed by 1.25)."""
    from hybrid.coupling import HybridSimulator
    from hybrid.scene import load_scene
    sim = HybridSimulator.from_scene(load_scene("knee_flexion").with_overrides(duration=0.4))
    cm, m = sim.sm.cell, sim.sm.muscles
    fat = sim.sm.cell_kind == "fat"
    v0, mv0 = cm.volumes(cm.vert_rest), m.volumes(cm.vert_rest)
    worst_muscle = worst_cell = worst_fat = 0.0
    for i in range(400):
        sim.step()
        if i % 5 == 4:
            worst_muscle = max(worst_muscle, np.abs(m.volumes(sim.state.vert_pos) / mv0 - 1).max())
            j = np.abs(cm.volumes(sim.state.vert_pos) / v0 - 1)
            worst_cell = max(worst_cell, j[~fat].max())
            worst_fat = max(worst_fat, j[fat].max())
    assert np.degrees(sim.angle) > 100
    assert worst_muscle < 0.01 and worst_cell < 0.03 and worst_fat < 0.05


def test_without_the_constraint_the_volumes_drift():
    """The same run with ``volume_constraint = "none"``: the test above can fail."""
    from hybrid.coupling import HybridSimulator
    from hybrid.scene import load_scene
    # without the constraint some cells turn inside out by 0.27 s: part of the
    # drift this shows, so the run goes on through them
    sc = load_scene("knee_flexion").with_overrides(duration=0.3, allow_inverted=True)
    sc = dataclasses.replace(sc, materials=dataclasses.replace(sc.materials,
                                                               volume_constraint="none"))
    sim = HybridSimulator.from_scene(sc)
    assert sim.integrator.volume is None
    cm = sim.sm.cell
    fat = np.flatnonzero(sim.sm.cell_kind == "fat")
    v0 = cm.volumes(cm.vert_rest)[fat]
    for _ in range(300):
        sim.step()
    assert np.abs(cm.volumes(sim.state.vert_pos)[fat] / v0 - 1).max() > 0.05


def test_hill_parameters_come_from_the_table():
    from hybrid.build import assemble
    from hybrid.scene import load_scene
    sm = assemble(load_scene("knee_flexion_drawn"))  # the drawn table's Rajagopal/Ward values
    m = sm.muscles
    f0 = dict(zip(m.names, m.hill.f0))
    assert f0["semimembranosus"] == 2201.0 and f0["biceps_femoris_long"] == 1313.0
    assert f0["vastus_lateralis"] == 0.0  # not active: no fibre force
    assert m.hill.l_opt[m.names.index("semitendinosus")] == 0.193
    assert sm.pins is None  # rigid ends with the Hill model ("auto")


def test_excursion_arm_is_minus_dl_dtheta_of_the_path():
    """The recorded excursion moment arm against central differences: turn the
    shank's and foot's vertices (riding ones by their bone, free ones by their
    frame body) and tendon points by +-dtheta about the knee axis (the thigh's
    held), the points on the knee's coupled motions along them too, and
    measure the muscle-tendon path lengths; 0 for a muscle that does not
    cross the knee (it turns whole)."""
    from hybrid.report.isometric import hold_scene
    from hybrid.simulation import rotation_about
    from hybrid.solvers import make_simulator
    sim = make_simulator(hold_scene("knee_flexion", 30.0, 0.2, 0.05))
    for _ in range(250):
        sim.step()
    fr = sim.frame(with_positions=False)["muscle"]
    sm, m = sim.sm, sim.sm.muscles
    x = sim.state.vert_pos
    distal = np.flatnonzero(sm.first_joint.distal[sm.vert_frame_body])
    (p,), (axis,) = sim.joint_frames()
    td = m.tendons
    pts, _, own = sim.tendon_points()
    moved = sm.first_joint.distal[td.point_body]
    own_at, own_rate = own[0]
    assert len(own_at) > 20  # the knee-crossing paths' far-side points
    e = 1e-6
    lengths = []
    for sign in (1, -1):
        r = rotation_about(axis, sign * e)
        y, q = x.copy(), pts.copy()
        y[distal] = p + (x[distal] - p) @ r.T
        q[moved] = p + (pts[moved] - p) @ r.T
        q[own_at] += sign * e * own_rate
        lengths.append(m.path_lengths(y, q))
    want = np.where(m.crosses[:, 0], -(lengths[0] - lengths[1]) / (2 * e), 0.0)
    np.testing.assert_allclose(fr["excursion_arm"][:, 0], want, atol=1e-6)
    assert (fr["excursion_arm"][m.active, 0] > 0.02).all()  # hamstrings: 2-6 cm
    quads = [m.names.index(n) for n in ("vastus_lateralis", "rectus_femoris")]
    assert td is not None and (fr["excursion_arm"][quads, 0] < -0.02).all()  # via the tendon
    assert not m.crosses[m.names.index("soleus"), 0]


@pytest.mark.slow
def test_rest_fibre_length_from_the_table(tmp_path):
    """``rest_fibre_length_norm`` sets the operating point at the volume's pose
    (the phantom leaves it at 1); a bad value is refused naming the key."""
    import json
    from hybrid.anatomy import parse_table
    from hybrid.anatomy.phantom import phantom_paths
    from hybrid.build import hill_parameters
    data = json.loads(phantom_paths()[1].read_text())
    row = next(r for r in data["tissues"] if r["name"] == "biceps_femoris_short")
    row["rest_fibre_length_norm"] = 1.2
    table = parse_table(data)
    assert table.get("biceps_femoris_short").rest_fibre_length_norm == 1.2
    row["rest_fibre_length_norm"] = 3.0
    with pytest.raises(ValueError, match="rest_fibre_length_norm"):
        parse_table(data)
    from hybrid.scene import load_scene
    from hybrid.build import assemble
    sm = assemble(load_scene("knee_flexion_drawn"))  # on the drawn phantom's table
    m = sm.muscles
    assert (m.hill.norm_rest[m.active] == 1.0).all()  # the phantom's hamstrings: none given
    tm = dataclasses.replace(sm.tissue, table=table)
    h = hill_parameters(tm, m.names, [m.names[i] for i in m.active], sm.cell, sm.cell_index,
                        m.hill.l_rest)
    assert h.norm_rest[m.names.index("biceps_femoris_short")] == 1.2
    l, _ = h.normalised(m.hill.l_rest, np.zeros(m.nmuscle))
    assert l[m.names.index("biceps_femoris_short")] == pytest.approx(1.2)


def test_compiled_path_fibre_force_and_slot_forces_agree_with_numpy():
    """The numba backend's fibre path (positions, directions, ``dL/dx``,
    lengths and rates), fibre force (``F0 (a f_L f_V + f_PE)`` and its
    slopes), spread onto the vertices, and measured slot forces against
    their numpy references, on the knee scene mid-flexion (its tendons and
    merged vertices included); the force and the spread to the bit."""
    if len(BACKENDS) < 2:
        pytest.skip("numba is not installed")
    from hybrid.scene import load_scene
    from hybrid.solvers import make_simulator
    sim = make_simulator(load_scene("knee_flexion"))
    for _ in range(60):
        sim.step()
    st, m = sim.state, sim.sm.muscles
    f = m.fibres
    assert f.backend == "numba"
    got = (f.geometry(st.vert_pos, st.vert_vel), f.gradient(st.vert_pos), f.lengths(st.vert_pos))
    f.backend = "numpy"
    try:
        ref = (f.geometry(st.vert_pos, st.vert_vel), f.gradient(st.vert_pos),
               f.lengths(st.vert_pos))
        spread_ref = f.vertex_forces(ref[0][2]["g"])
    finally:
        f.backend = "numba"
    for a, b in zip(got[0][:2], ref[0][:2]):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    assert set(got[0][2]) == set(ref[0][2]) == {"g", "u", "length", "pos", "vel"}
    for key in got[0][2]:
        np.testing.assert_allclose(got[0][2][key], ref[0][2][key], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(got[1], ref[1], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(got[2], ref[2], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(f.vertex_forces(ref[0][2]["g"]), spread_ref)
    # the fibre force over lengths, rates and activations a run meets and beyond
    rng = np.random.default_rng(3)
    n = 500
    hill = HillParameters(rng.uniform(100, 3000, n), rng.uniform(0.05, 0.2, n),
                          rng.uniform(0.1, 0.4, n), rng.uniform(0.8, 1.2, n))
    hill.l_opt[:3] = 0.0  # no optimal length: 1 m stands in, as in the reference
    length, rate = hill.l_rest * rng.uniform(0.3, 1.8, n), rng.uniform(-3.0, 3.0, n)
    act = rng.uniform(0.0, 1.0, n)
    for a, b in zip(hill.evaluate(act, length, rate, "numba"), hill.evaluate(act, length, rate)):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=0)
    for sf in (m._slot_forces, sim.sm.fat_slot_forces):
        got_f = sf(st.vert_pos, st.cell_rot, sim.control.slot_rest)
        kernels, sf._kernels = sf._kernels, None
        try:
            ref_f = sf(st.vert_pos, st.cell_rot, sim.control.slot_rest)
        finally:
            sf._kernels = kernels
        assert kernels is not None and len(ref_f) > 100
        np.testing.assert_allclose(got_f, ref_f, rtol=1e-12, atol=1e-12 * np.abs(ref_f).max())


def test_every_muscle_starts_at_its_tables_normalised_fibre_length():
    """At rest (before a step) the recorded normalised fibre length of every
    muscle, passive ones included, is the tissue table's rest value (MyoLeg's
    at its standing pose) plus, for a pulling muscle, the slack its belly
    takes up when taut (``taut_slack`` over its optimal length: its fibre
    length counts from the taut length), and its optimal
    fibre length the table's: the passive muscles' lengths are reported on
    the model's scale too."""
    from hybrid.anatomy import source_table
    from hybrid.build.muscles import taut_slack
    from hybrid.solvers import make_simulator
    from hybrid.scene import load_scene
    sim = make_simulator(load_scene("knee_flexion"))
    m, table = sim.sm.muscles, source_table("myoleg")
    norm = sim.frame(with_positions=False)["muscle"]["fibre_length_norm"]
    table_rest = np.array([table.get(n).rest_fibre_length_norm or 1.0 for n in m.names])
    extra = (norm - table_rest) * m.hill.l_opt  # m: the slack taken up
    taut = m.hill.f0 > 0
    np.testing.assert_allclose(extra[~taut], 0.0, atol=1e-12)
    np.testing.assert_allclose(extra[taut], (m.rest_length - m.hill.l_rest)[taut], atol=1e-12)
    assert not taut_slack(m, m.hill.l_rest, m.model.vert_rest).any()  # nothing left slack
    # the long hamstrings' bellies are slack at rest (the semimembranosus' by cm)
    assert 0.02 < extra[m.names.index("semimembranosus")] < 0.05
    for i, name in enumerate(m.names):
        t = table.get(name)
        assert m.hill.l_opt[i] == pytest.approx(t.optimal_fibre_length or m.rest_length[i]), name
    assert (m.hill.f0 == 0).any()  # the scene has passive muscles: the check covers them


def test_a_pulling_belly_pulled_taut_reads_the_tables_normalised_length():
    """Fully active with the knee held straight, each hamstring's belly
    straightens onto its taut path: its normalised fibre length is the
    table's standing value (MyoLeg's) to 0.02, where its slack path read up
    to 0.26 more before the pull (``taut_slack``)."""
    from hybrid.anatomy import source_table
    from hybrid.report.isometric import measure_hold
    table = source_table("myoleg")
    rows = [r for r in measure_hold("knee_flexion", 0.0, settle=0.3, hold=0.3)
            if r["muscle"] != "total"]
    assert len(rows) == 4
    for r in rows:
        assert r["fibre_norm"] == pytest.approx(table.get(r["muscle"]).rest_fibre_length_norm,
                                                abs=0.02), r["muscle"]


@pytest.mark.slow
def test_with_myolegs_curves_the_isometric_torque_is_myolegs(tmp_path):
    """The knee held at 0, 60 and 90 deg, the hamstrings fully active, with
    ``[materials] force_curves = "myoleg"`` (MyoLeg's MuJoCo curves on our
    fibres): each muscle's torque is MyoLeg's own (its muscles posed
    statically) within 5 % of the total's peak, and the total within 3 %
    (measured 0.6 % / 1.1 % / 0.3 %): the paths, moment arms and taut
    fibre lengths are MyoLeg's, the default curves (De Groote's) alone part
    from it past 45 deg. Refused on an anatomy whose table has no curves."""
    from hybrid.data import scene_dir
    from hybrid.report.isometric import _myoleg_torques, measure_hold
    from hybrid.scene import load_scene
    from hybrid.solvers import make_simulator
    pytest.importorskip("myo_sim")
    text = (scene_dir() / "knee_flexion.toml").read_text()
    text = text.replace('muscle_model = "hill"', 'muscle_model = "hill"\nforce_curves = "myoleg"')
    path = tmp_path / "knee_myoleg_curves.toml"
    path.write_text(text)
    rows = [r for a in (0.0, 60.0, 90.0) for r in measure_hold(str(path), a)]
    _myoleg_torques(str(path), rows)
    totals = [r for r in rows if r["muscle"] == "total"]
    peak = max(r["myoleg_torque_nm"] for r in totals)
    for r in totals:
        assert r["torque_nm"] == pytest.approx(r["myoleg_torque_nm"], abs=0.03 * peak), r
    for r in rows:
        if r["muscle"] != "total":
            assert abs(r["torque_nm"] - r["myoleg_torque_nm"]) < 0.05 * peak, r
    drawn = tmp_path / "drawn.toml"
    drawn.write_text((scene_dir() / "knee_flexion_drawn.toml")
                     .read_text().replace('muscle_model = "hill"',
                                          'muscle_model = "hill"\nforce_curves = "myoleg"'))
    with pytest.raises(ValueError, match="force_curves = 'myoleg' needs each pulling muscle"):
        make_simulator(load_scene(str(drawn)))


def test_chain_solve_is_the_dense_block_tridiagonal_solve(rng):
    """The implicit step's chain solver (a path's nodes in a chain: block
    elimination down it, two right-hand sides at once) against numpy's dense
    solve of the same block-tridiagonal system; and the chain test itself."""
    from hybrid.elastic.kernels.jit import available
    from hybrid.muscles import fibres
    if not available():
        pytest.skip("numba not installed")
    k = 9
    diag = rng.normal(size=(k, 3, 3))
    diag = np.einsum("kij,klj->kil", diag, diag) + 3.0 * np.eye(3)  # SPD blocks
    upper = 0.4 * rng.normal(size=(k, 3, 3))
    dense = np.zeros((3 * k, 3 * k))
    for i in range(k):
        dense[3 * i:3 * i + 3, 3 * i:3 * i + 3] = diag[i]
        if i + 1 < k:
            dense[3 * i:3 * i + 3, 3 * i + 3:3 * i + 6] = upper[i]
            dense[3 * i + 3:3 * i + 6, 3 * i:3 * i + 3] = upper[i].T
    rhs = rng.normal(size=(k, 3, 2))
    x = rhs.copy()
    fibres._chain_solve(diag.copy(), upper, x, k, np.zeros((k, 3, 3)), np.zeros((3, 3)))
    ref = np.linalg.solve(dense, rhs.reshape(3 * k, 2)).reshape(k, 3, 2)
    assert np.allclose(x, ref, rtol=0, atol=1e-12)
    la, lb = np.array([0, 1, 2, 0]), np.array([1, 2, 3, 3])
    assert fibres._is_chain(la, lb, 0, 3) and not fibres._is_chain(la, lb, 0, 4)


def test_chain_and_dense_implicit_solves_agree():
    """The implicit kernel's two solves on the same muscles: the knee's
    pulling paths as they are (chains: the block solve) and with each
    muscle's nodes renumbered so no segment joins consecutive ones (the
    dense solve), from the same state: the same velocities, forces, extra
    tensions and rates to round-off."""
    if not available():
        pytest.skip("numba not installed")
    from hybrid.muscles import fibres as F
    from hybrid.scene import load_scene
    from hybrid.solvers import make_simulator
    sim = make_simulator(load_scene("knee_flexion"))
    for _ in range(60):  # the hamstrings pulling, the knee moving
        sim.step()
    fp, st = sim.sm.muscles.fibres, sim.state
    _, _, path = fp.geometry(st.vert_pos, st.vert_vel)
    kk = fp._kernel
    lay = F.FibreLayout(*kk["layout"])
    order, node_adr, seg_adr = lay.order, lay.node_adr, lay.seg_adr
    nodes, la, lb = lay.nodes.copy(), lay.seg_la.copy(), lay.seg_lb.copy()
    for j in range(len(order)):  # evens first, then odds: neighbours never consecutive
        n0, n1 = node_adr[j], node_adr[j + 1]
        perm = np.r_[np.arange(0, n1 - n0, 2), np.arange(1, n1 - n0, 2)]
        new = np.empty_like(perm)
        new[perm] = np.arange(len(perm))
        nodes[n0:n1] = lay.nodes[n0:n1][perm]
        s = slice(seg_adr[j], seg_adr[j + 1])
        la[s], lb[s] = new[lay.seg_la[s]], new[lay.seg_lb[s]]
        assert not F._is_chain(la, lb, seg_adr[j], seg_adr[j + 1])
    dense = lay._replace(nodes=nodes, seg_la=la, seg_lb=lb)
    m = sim.sm.muscles.nmuscle
    tension = np.full(m, 400.0)
    loads = F.FibreLoads(path["g"], np.ascontiguousarray(path["u"][kk["segs"]]),
                         np.ascontiguousarray(path["length"][kk["segs"]]), np.zeros(m),
                         np.zeros(m), tension, np.full(m, 30.0), np.full(m, 2000.0))
    nnode = len(path["g"])
    anchor = (np.zeros((nnode, 3, 3)), np.zeros((nnode, 3)))
    out = []
    for layout in (lay, dense):
        pos, vel = st.vert_pos.copy(), st.vert_vel.copy()
        ef, et, rate = np.zeros((nnode, 3)), np.zeros(m), np.zeros(m)
        F.implicit_kernel(tuple(layout), tuple(loads), 1e-3, pos, vel, ef, et, rate, *anchor)
        out.append((pos, vel, ef, et, rate))
    for a, b in zip(*out):
        assert np.allclose(a, b, rtol=1e-9, atol=1e-12)
    assert np.abs(out[0][1] - st.vert_vel).max() > 0  # the solve moved the vertices
