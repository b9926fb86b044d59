"""The numba backend against the numpy reference, the stiff/soft partition and
the multirate symplectic step, anchored to the plain symplectic step."""

import numpy as np
import pytest

from hybrid.elastic import (
    Anchors, CellModelBuilder, DivergenceError, ForceEvaluator, make_control, make_integrator,
    make_state, stable_dt,
)
from hybrid.elastic.contact import CylinderContact
from hybrid.elastic.integrators import MultirateSymplectic, SymplecticEuler
from hybrid.elastic.kernels import available
from hybrid.elastic.partition import STIFF_THRESHOLD, cell_frequencies, stiff_cells, submodel

needs_numba = pytest.mark.skipif(not available(), reason="numba is not installed")


def two_stiffness_column(ncell=8, n_gon=5, k_soft=50.0, k_stiff=2e4, stiff=(5, 6),
                         kvol_ratio=2.0, gravity=(0, 0, -9.81), fixed_bottom=True):
    """A stack of n-gon prisms (bottom ring kinematic), cells ``stiff`` k_stiff,
    the rest k_soft, each with a volume term ``kvol_ratio`` times its shape stiffness."""
    b = CellModelBuilder(gravity=gravity)
    a = 2 * np.pi * np.arange(n_gon) / n_gon
    r, h = 0.01, 0.01
    rings = []
    for j in range(ncell + 1):
        wobble = 0.0005 * np.sin(3 * a + j)  # not too regular
        pts = np.stack([(r + wobble) * np.cos(a), (r + wobble) * np.sin(a),
                        np.full(n_gon, j * h)], 1)
        rings.append(b.add_vertices(pts, kinematic=fixed_bottom and j == 0))
    for j in range(ncell):
        k = k_stiff if j in stiff else k_soft
        # |dV/dx|^2 of a prism ~ (area / 2)^2 per vertex: a volume mode ~ kvol_ratio k
        g2 = 2 * n_gon * (0.5 * np.pi * r * r / n_gon * 2) ** 2
        b.add_cell(np.concatenate([rings[j], rings[j + 1]]), k, 0.01,
                   volume_stiffness=kvol_ratio * k / g2)
    return b.finalize()


def perturbed(model, amount=4e-4, seed=0):
    rng = np.random.default_rng(seed)
    state = make_state(model)
    state.vert_pos[model.free_vert] += amount * rng.standard_normal((len(model.free_vert), 3))
    return state


# -- partition ---------------------------------------------------------------

def test_submodel_keeps_masses_flags_and_splits_the_forces():
    model = two_stiffness_column()
    rng = np.random.default_rng(3)
    pos = model.vert_rest + 5e-4 * rng.standard_normal(model.vert_rest.shape)
    stiff = np.zeros(model.ncell, bool)
    stiff[[5, 6]] = True
    whole = ForceEvaluator(model, "numpy").evaluate(pos, model.slot_rest,
                                                     make_state(model, pos).cell_rot, 3)
    total = np.zeros_like(pos)
    for cells in (stiff, ~stiff):
        part = submodel(model, cells)
        m = part.model
        np.testing.assert_array_equal(m.vert_mass, model.vert_mass[part.verts])
        np.testing.assert_array_equal(m.vert_kinematic, model.vert_kinematic[part.verts])
        np.testing.assert_array_equal(m.cell_k, model.cell_k[part.cells])
        x = pos[part.verts]
        res = ForceEvaluator(m, "numpy", part.slots).evaluate(
            x, model.slot_rest, make_state(m, x).cell_rot, 3)
        total[part.verts] += res.vert_force
    np.testing.assert_allclose(total, whole.vert_force, rtol=0, atol=1e-12)


def test_stiff_cells_are_those_past_the_step_on_their_own():
    model = two_stiffness_column()
    w = cell_frequencies(model)
    is_stiff = np.isin(np.arange(model.ncell), [5, 6])
    dt = STIFF_THRESHOLD / np.sqrt(w[~is_stiff].max() * w[is_stiff].min())  # between them
    mask = stiff_cells(model, dt, layers=0)
    assert mask.tolist() == [j in (5, 6) for j in range(model.ncell)]
    assert np.all(w[mask] * dt > STIFF_THRESHOLD) and np.all(w[~mask] * dt <= STIFF_THRESHOLD)
    # the default adds the ring of cells sharing their vertices (the column: 4 and 7)
    assert stiff_cells(model, dt).tolist() == [j in (4, 5, 6, 7) for j in range(model.ncell)]
    assert stiff_cells(model, dt, layers=2).tolist() == [j >= 3 for j in range(model.ncell)]
    with pytest.raises(ValueError, match="dt must be"):
        stiff_cells(model, 0.0)


# -- the numba backend ----------------------------------------------------------

@needs_numba
@pytest.mark.parametrize("goal_only", [False, True])
def test_numba_forces_equal_numpy_forces(goal_only):
    from hybrid.elastic.lattice import limb_lattice
    rng = np.random.default_rng(5)
    for model in (two_stiffness_column(), limb_lattice(1)):
        pos = model.vert_rest + 0.3 * model.cell_size.min() * rng.standard_normal(
            model.vert_rest.shape)
        # rest shapes stay centred per cell (the contract of slot_rest)
        rest = np.array(model.slot_rest) * rng.uniform(0.8, 1.2, model.ncell)[model.slot_cell,
                                                                                None]
        rot = make_state(model, pos).cell_rot
        a = ForceEvaluator(model, "numpy").evaluate(pos, rest, rot, 2, goal_only=goal_only)
        b = ForceEvaluator(model, "numba").evaluate(pos, rest, rot, 2, goal_only=goal_only)
        scale = np.abs(a.vert_force).max()
        assert np.abs(a.vert_force - b.vert_force).max() < 1e-12 * scale
        np.testing.assert_allclose(b.cell_rot, a.cell_rot, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.cell_cov, a.cell_cov, rtol=0,
                                   atol=1e-12 * np.abs(a.cell_cov).max())


@needs_numba
def test_numba_contact_equals_numpy_contact():
    rng = np.random.default_rng(2)
    pos = rng.uniform(-0.05, 0.05, (400, 3))
    verts = np.arange(0, 400, 3)
    k = rng.uniform(1, 10, len(verts))
    args = ((0.0, 0.01, 0.0), (1.0, 0.2, 0.0), 0.03, 0.02, verts, k)
    a = CylinderContact(*args, backend="numpy").forces(pos)
    b = CylinderContact(*args, backend="numba").forces(pos)
    assert np.count_nonzero(a.any(axis=1)) > 10  # some are inside
    np.testing.assert_allclose(b, a, rtol=1e-13, atol=1e-15)


def test_unknown_backend_is_clear():
    with pytest.raises(ValueError, match="unknown backend 'fortran'"):
        ForceEvaluator(two_stiffness_column(), "fortran")


# -- the multirate step -----------------------------------------------------------

def run(integ, model, steps, seed=0, anchors=False):
    state, ctrl = perturbed(model, seed=seed), make_control(model)
    if anchors:
        ctrl.anchor_target = integ.anchors.mean @ model.vert_rest
        ctrl.anchor_vel = np.tile([0.0, 0.02, 0.0], (integ.anchors.n, 1))
    for i in range(steps):
        if anchors:  # targets at each step's start, moving on
            ctrl.anchor_target = integ.anchors.mean @ model.vert_rest + i * integ.dt * \
                ctrl.anchor_vel
        integ.step(state, ctrl)
    return state


@pytest.mark.parametrize("backend", ["numpy", pytest.param("numba", marks=needs_numba)])
def test_multirate_with_one_substep_is_symplectic_euler(backend):
    model = two_stiffness_column()
    dt = 0.5 * stable_dt(model, "symplectic", exact=True)
    a = run(SymplecticEuler(model, dt, damping=3.0, backend="numpy"), model, 300)
    b = run(MultirateSymplectic(model, dt, damping=3.0, stiff_substeps=1, backend=backend,
                                stiff=np.arange(model.ncell) >= 5), model, 300)
    np.testing.assert_allclose(b.vert_pos, a.vert_pos, rtol=0, atol=1e-13)
    np.testing.assert_allclose(b.kin_force, a.kin_force, rtol=1e-10, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["numpy", pytest.param("numba", marks=needs_numba)])
def test_multirate_holds_past_the_uniform_limit_without_energy_drift(backend):
    model = two_stiffness_column(gravity=(0, 0, 0))
    dt = 4 * stable_dt(model, "symplectic", exact=True)  # 4x past the whole model's limit
    with pytest.raises(DivergenceError):
        run(make_integrator("symplectic", model, dt, backend=backend), model, 2000)
    integ = make_integrator("symplectic", model, dt, stiff_substeps=8, backend=backend)
    assert isinstance(integ, MultirateSymplectic) and integ.stiff.sum() == 4  # 2 + their ring
    w_soft, w_stiff = integ.frequencies()
    assert w_soft * dt < 2 and w_stiff * dt / 8 < 2
    state, ctrl = perturbed(model), make_control(model)
    from hybrid.elastic import elastic_energy, kinetic_energy
    energy = []
    for i in range(10000):
        integ.step(state, ctrl)
        if i % 250 == 0:
            energy.append(kinetic_energy(model, state) + elastic_energy(
                model, state.vert_pos, ctrl.slot_rest, state.cell_rot))
    energy = np.array(energy)
    # symplectic: the energy oscillates about its start value, no growth
    assert np.all(np.isfinite(energy))
    assert energy.max() < 1.3 * energy[0] and energy[-5:].mean() < 1.1 * energy[:5].mean()


@pytest.mark.slow
def test_multirate_converges_at_first_order_to_the_fine_uniform_step():
    model = two_stiffness_column()
    duration = 0.02
    n = 40000  # dt 5e-7 s, far below the multirate steps' own substeps
    ref = run(SymplecticEuler(model, duration / n), model, n).vert_pos
    errors = []
    stiff = np.isin(np.arange(model.ncell), [5, 6])  # the same partition at every dt
    for dt in (duration / 40, duration / 80, duration / 160):
        integ = make_integrator("symplectic", model, dt, stiff_substeps=16, backend="numpy",
                                stiff=stiff)
        errors.append(np.abs(run(integ, model, int(round(duration / dt))).vert_pos - ref).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 0.7) & (orders < 1.4)), (errors, orders)


@needs_numba
def test_multirate_backends_agree_with_anchors_contact_and_moving_kinematics():
    model = two_stiffness_column()
    top = np.flatnonzero(model.vert_rest[:, 2] > 0.075)  # the ring on the stiff cell 6
    mid = np.flatnonzero(np.abs(model.vert_rest[:, 2] - 0.03) < 1e-9)
    anchors = Anchors([top, mid], [500.0, 20.0], model.nvert)
    free = ~model.vert_kinematic
    dt = 2 * stable_dt(model, "symplectic", exact=True)
    out = {}
    for backend in ("numpy", "numba"):
        contact = CylinderContact((0.0, 0.0, 0.04), (1.0, 0.0, 0.0), 0.012, 0.02,
                                  np.flatnonzero(free), np.full(free.sum(), 2.0),
                                  backend=backend)
        integ = make_integrator("symplectic", model, dt, stiff_substeps=6, damping=2.0,
                                anchors=anchors, contact=contact, backend=backend)
        state = perturbed(model, seed=4)
        ctrl = make_control(model, state)
        ctrl.anchor_vel = np.array([[0.0, 0.05, 0.0], [0.01, 0.0, 0.0]])
        for i in range(400):
            ctrl.anchor_target = anchors.mean @ model.vert_rest + (i * dt) * ctrl.anchor_vel
            ctrl.kin_vel[:] = [0.0, 0.0, 0.02]  # the base rises
            ctrl.kin_pos[:] = model.vert_rest[model.kin_vert] + ((i + 1) * dt) * ctrl.kin_vel
            integ.step(state, ctrl)
        out[backend] = (state.vert_pos.copy(), state.kin_force.copy(),
                        state.anchor_force.copy(), state.contact_force.copy())
    (xa, ka, aa, ca), (xb, kb, ab, cb) = out["numpy"], out["numba"]
    assert np.abs(ca).max() > 0  # the contact acted
    np.testing.assert_allclose(xb, xa, rtol=0, atol=1e-11)
    for a, b in ((ka, kb), (aa, ab), (ca, cb)):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-8 * np.abs(a).max())


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["numpy", pytest.param("numba", marks=needs_numba)])
def test_multirate_free_body_conserves_momentum(backend):
    model = two_stiffness_column(fixed_bottom=False, gravity=(0, 0, 0))
    dt = 3 * stable_dt(model, "symplectic", exact=True)
    integ = make_integrator("symplectic", model, dt, stiff_substeps=8, backend=backend)
    state, ctrl = perturbed(model, seed=9), make_control(model)
    p0 = model.vert_mass @ state.vert_vel
    for _ in range(2000):
        integ.step(state, ctrl)
    scale = model.vert_mass @ np.abs(state.vert_vel)  # kg m/s
    assert scale.max() > 1e-6  # it moves
    # internal forces only: round-off (the volume term's, from absolute positions)
    np.testing.assert_allclose(model.vert_mass @ state.vert_vel, p0, atol=1e-9 * scale.max())


def test_multirate_frequencies_see_a_stiff_cell_left_in_the_soft_part():
    model = two_stiffness_column()
    dt = 4 * stable_dt(model, "symplectic", exact=True)
    good = MultirateSymplectic(model, dt, stiff_substeps=8)
    bad = MultirateSymplectic(model, dt, stiff_substeps=8,
                              stiff=np.isin(np.arange(model.ncell), [5]))  # cell 6 left out
    assert good.frequencies()[0] * dt < 2 < bad.frequencies()[0] * dt


def test_multirate_settings_are_checked():
    model = two_stiffness_column()
    with pytest.raises(ValueError, match="needs the symplectic integrator"):
        make_integrator("implicit", model, 1e-3, stiff_substeps=4)
    with pytest.raises(ValueError, match="stiff_substeps must be >= 1"):
        MultirateSymplectic(model, 1e-3, stiff_substeps=0)
    with pytest.raises(ValueError, match="bool mask"):
        MultirateSymplectic(model, 1e-3, stiff_substeps=2, stiff=np.ones(3, bool))


def test_multirate_divergence_names_the_multirate_remedy():
    model = two_stiffness_column(gravity=(0, 0, 0))
    dt = 4 * stable_dt(model, "symplectic", exact=True)
    integ = make_integrator("symplectic", model, dt, stiff_substeps=2)  # too few
    assert integ.frequencies()[1] * dt / 2 > 2
    with pytest.raises(DivergenceError, match=r"2 stiff substeps \(4 stiff cells\).*add "
                                              r"stiff_substeps"):
        run(integ, model, 3000)


@needs_numba
def test_numba_runaway_measure_equals_the_numpy_one():
    from hybrid.elastic.kernels import worst_step_ratio2
    model = two_stiffness_column()
    rng = np.random.default_rng(8)
    old = model.vert_rest + 1e-3 * rng.standard_normal(model.vert_rest.shape)
    pos = old + 2e-3 * rng.standard_normal(old.shape)
    disp = pos - old
    mean = np.add.reduceat(disp[model.slot_vert], model.cell_adr) / model.cell_nvert[:, None]
    rel = disp - mean[model.vert_cell0]
    ref = (np.einsum("ij,ij->i", rel, rel) * model.vert_inv_size2).max()
    got = worst_step_ratio2(pos, old, model.slot_vert, model.cell_adr, model.cell_nvert,
                            model.vert_cell0, model.vert_inv_size2)
    assert got == pytest.approx(ref, rel=1e-12)
    pos[3, 1] = np.nan
    assert np.isnan(worst_step_ratio2(pos, old, model.slot_vert, model.cell_adr,
                                      model.cell_nvert, model.vert_cell0, model.vert_inv_size2))
