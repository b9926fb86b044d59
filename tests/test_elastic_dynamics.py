"""Integrators: analytic frequencies, energy, stability, convergence order."""

import numpy as np
import pytest

from conftest import column_model, prism_points, tet_points
from hybrid.elastic import (
    INTEGRATORS, CellModelBuilder, DivergenceCheck, DivergenceError, angular_momentum,
    elastic_energy,
    kinetic_energy, linear_momentum, make_control, make_integrator, make_state,
    max_frequency, stable_dt,
)


def one_free_vertex(points, free, k=100.0, m=0.01):
    """All vertices kinematic but ``free``, which carries point mass ``m``; cell massless."""
    b = CellModelBuilder()
    n = len(points)
    kin = np.ones(n, bool)
    kin[free] = False
    b.add_vertices(points, mass=np.where(kin, 0.0, m), kinematic=kin)
    b.add_cell(range(n), k, 0.0)
    return b.finalize()


def measured_frequency(model, direction, integrator="symplectic", dt=4e-5, steps=10000,
                       damping=0.0):
    """Displace the free vertex by 1e-5 m along ``direction``; fit omega from zero crossings."""
    f = model.free_vert[0]
    state = make_state(model)
    state.vert_pos[f] += 1e-5 * direction
    ctrl = make_control(model)
    integ = make_integrator(integrator, model, dt, damping=damping)
    x = np.empty(steps)
    for i in range(steps):
        integ.step(state, ctrl)
        x[i] = (state.vert_pos[f] - model.vert_rest[f]) @ direction
    cross = np.flatnonzero(np.sign(x[1:]) != np.sign(x[:-1]))
    # linear interpolation of crossing times
    tc = (cross + x[cross] / (x[cross] - x[cross + 1]) + 1) * dt
    period = 2 * (tc[-1] - tc[0]) / (len(tc) - 1)
    return 2 * np.pi / period, x


@pytest.mark.parametrize("shape", ["tetrahedron", "cube"])
def test_small_oscillation_frequency_matches_hand_derivation(shape):
    """Moving one vertex along its centroid ray (no rotation is excited) gives an
    energy k/2 sum_i |d_i|^2 = k/2 u^2 (1 - 1/n): omega = sqrt(k (1 - 1/n) / m)."""
    k, m = 100.0, 0.01
    if shape == "tetrahedron":
        pts, free = tet_points(), 3
    else:
        pts, free = prism_points(4, radius=0.01, height=0.01 * np.sqrt(2)), 6
    model = one_free_vertex(pts, free, k, m)
    n = len(pts)
    direction = pts[free] - pts.mean(axis=0)
    direction /= np.linalg.norm(direction)
    omega, _ = measured_frequency(model, direction)
    assert omega == pytest.approx(np.sqrt(k * (1 - 1 / n) / m), rel=1e-4)


def test_mass_proportional_damping_decays_at_half_alpha():
    k, m, alpha = 100.0, 0.01, 5.0
    model = one_free_vertex(tet_points(), 3, k, m)
    d = tet_points()[3] - tet_points().mean(0)
    d /= np.linalg.norm(d)
    omega, x = measured_frequency(model, d, damping=alpha, steps=15000)
    peaks = np.abs(x)
    t = np.arange(1, len(x) + 1) * 4e-5
    # envelope: compare maxima over the first and last tenths of the run
    n = len(x) // 10
    i0, i1 = np.argmax(peaks[:n]), len(x) - n + np.argmax(peaks[-n:])
    rate = np.log(peaks[i0] / peaks[i1]) / (t[i1] - t[i0])
    assert rate == pytest.approx(alpha / 2, rel=0.02)
    assert omega == pytest.approx(np.sqrt(k * 0.75 / m - alpha**2 / 4), rel=1e-3)


def perturbed(model, amount=5e-4, seed=0):
    state = make_state(model)
    rng = np.random.default_rng(seed)
    f = model.free_vert
    state.vert_vel[f] = amount * 100 * rng.standard_normal((len(f), 3))
    return state


def total_energy(model, state, ctrl):
    return kinetic_energy(model, state) + elastic_energy(
        model, state.vert_pos, ctrl.slot_rest, state.cell_rot)


def test_symplectic_energy_is_bounded_without_drift():
    """Symplectic Euler conserves a modified energy E~ with |E - E~| <= h w E per
    mode (E~ = E + (h/2) k x v for an oscillator), so |E(t) - E(0)| <= 2 h w_max E(0)."""
    model = column_model(ncell=4, n_gon=5)
    dt = 0.2 * stable_dt(model, "symplectic", exact=True)
    state, ctrl = perturbed(model), make_control(model)
    integ = make_integrator("symplectic", model, dt, rotation_iterations=2)
    e0 = total_energy(model, state, ctrl)
    energies = []
    for i in range(20000):
        integ.step(state, ctrl)
        if i % 20 == 0:
            energies.append(total_energy(model, state, ctrl))
    e = np.array(energies)
    bound = 2 * dt * max_frequency(model, exact=True) * e0
    assert np.abs(e - e0).max() <= bound
    n = len(e) // 10
    assert abs(e[-n:].mean() - e[:n].mean()) <= 0.1 * bound  # no secular drift


def test_free_body_conserves_momentum():
    model = column_model(ncell=3, n_gon=4, fixed_bottom=False)
    for name in INTEGRATORS:
        state = perturbed(model, seed=3)
        state.vert_vel -= linear_momentum(model, state) / model.total_mass()
        ctrl = make_control(model)
        p0 = linear_momentum(model, state)
        l0 = angular_momentum(model, state)
        integ = make_integrator(name, model, 1e-4, max_iterations=50, tol=1e-14) \
            if name == "implicit" else make_integrator(name, model, 1e-5)
        for _ in range(200):
            integ.step(state, ctrl)
        # Forces sum to zero per cell up to round-off; the implicit scheme's
        # velocity (x' - x) / h also carries the linear solve's round-off, of
        # order eps |x| / h per vertex and step.
        eps, steps = np.finfo(float).eps, 200
        per_step = eps * model.total_mass() * np.abs(state.vert_pos).max() / integ.dt
        assert np.abs(linear_momentum(model, state) - p0).max() < 10 * steps * per_step
        if name == "symplectic":
            # forces are central per cell up to the rotation's convergence
            assert np.abs(angular_momentum(model, state) - l0).max() < 1e-6 * np.abs(l0).max()


def test_implicit_is_stable_when_very_stiff():
    model = column_model(ncell=4, n_gon=6, k=1e9, gravity=(0, 0, -9.81))
    state, ctrl = perturbed(model), make_control(model)
    integ = make_integrator("implicit", model, 0.01)
    for _ in range(100):
        integ.step(state, ctrl)
    assert np.all(np.isfinite(state.vert_pos))
    # settles at a static sag of order m g / k: far below a micrometre
    assert np.abs(state.vert_pos - model.vert_rest).max() < 1e-6
    assert stable_dt(model, "symplectic") < 1e-4  # the explicit schemes could not


@pytest.mark.parametrize("name, factor", [("symplectic", 1.3), ("paper", 0.5)])
def test_explicit_past_the_limit_raises_divergence(name, factor):
    model = column_model(ncell=4, n_gon=4)
    dt = factor * stable_dt(model, "symplectic", exact=True)
    state, ctrl = perturbed(model), make_control(model)
    integ = make_integrator(name, model, dt)
    with pytest.raises(DivergenceError) as err:
        for _ in range(5000):
            integ.step(state, ctrl)
    assert err.value.step > 0 and err.value.time > 0
    assert err.value.reason in ("runaway", "inverted", "non-finite")
    assert "dt" in str(err.value) and "implicit" in str(err.value)
    # it crosses process boundaries whole (a report's worker runs hand it back)
    import pickle
    back = pickle.loads(pickle.dumps(err.value))
    assert str(back) == str(err.value) and back.cells == err.value.cells
    assert (back.step, back.reason) == (err.value.step, err.value.reason)


def test_symplectic_below_the_predicted_limit_is_stable():
    model = column_model(ncell=4, n_gon=4)
    dt = 0.9 * stable_dt(model, "symplectic", exact=True)
    assert stable_dt(model, "symplectic") <= stable_dt(model, "symplectic", exact=True)
    state, ctrl = perturbed(model, amount=1e-5), make_control(model)
    integ = make_integrator("symplectic", model, dt)
    for _ in range(5000):
        integ.step(state, ctrl)
    assert np.abs(state.vert_pos - model.vert_rest).max() < 1e-3


def trajectory(name, model, dt, duration):
    state, ctrl = perturbed(model, seed=7), make_control(model)
    settings = dict(max_iterations=100, tol=1e-14) if name == "implicit" else {}
    integ = make_integrator(name, model, dt, rotation_iterations=3, **settings)
    for _ in range(int(round(duration / dt))):
        integ.step(state, ctrl)
    return state.vert_pos.copy()


def test_integrators_converge_to_one_trajectory_at_first_order():
    model = column_model(ncell=3, n_gon=4, gravity=(0, 0, -9.81))
    duration = 0.01
    ref = trajectory("symplectic", model, 5e-7, duration)
    for name in INTEGRATORS:
        errs = [np.abs(trajectory(name, model, dt, duration) - ref).max()
                for dt in (4e-5, 2e-5, 1e-5)]
        orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
        assert np.all((orders > 0.8) & (orders < 1.25)), (name, errs, orders)
        assert errs[-1] < 1e-5  # m: all three approach the same motion


def test_reaction_on_kinematic_vertices_carries_the_weight():
    g = np.array([0, 0, -9.81])
    model = column_model(ncell=3, n_gon=5, k=200.0, gravity=g)
    state, ctrl = make_state(model), make_control(model)
    integ = make_integrator("implicit", model, 1e-3, damping=50.0, max_iterations=30)
    for _ in range(3000):
        integ.step(state, ctrl)
    free_mass = model.vert_mass[model.free_vert].sum()
    np.testing.assert_allclose(state.kin_force.sum(axis=0), free_mass * g, rtol=1e-6,
                               atol=1e-9)


def test_runs_are_bit_identical():
    model = column_model(ncell=3, n_gon=6, gravity=(0, 0, -9.81))
    for name in INTEGRATORS:
        a = trajectory(name, model, 1e-4, 0.01)
        b = trajectory(name, model, 1e-4, 0.01)
        assert np.array_equal(a, b)


def test_bad_integrator_settings_are_clear():
    model = column_model()
    with pytest.raises(ValueError, match="unknown integrator 'rk4'"):
        make_integrator("rk4", model, 1e-3)
    with pytest.raises(ValueError, match="dt must be"):
        make_integrator("symplectic", model, -1.0)
    with pytest.raises(ValueError, match="bad setting"):
        make_integrator("symplectic", model, 1e-3, max_iterations=3)


def test_implicit_solve_backends_agree():
    """The implicit step's global solve: SuperLU's own (numpy backend) and the
    compiled substitutions through the same factor (numba) give the same
    trajectory to round-off."""
    from hybrid.elastic.kernels import available
    if not available():
        pytest.skip("numba is not installed")
    model = column_model(ncell=6, n_gon=6, k=500.0, gravity=(0, 0, -9.81))
    out = []
    for backend in ("numpy", "numba"):
        integ = make_integrator("implicit", model, 2e-3, max_iterations=3, backend=backend)
        assert (integ._lu_arrays is not None) == (backend == "numba")
        state = make_state(model)
        control = make_control(model, state)
        state.vert_vel[model.free_vert] += np.random.default_rng(1).normal(
            0, 0.1, (len(model.free_vert), 3))
        for _ in range(100):
            integ.step(state, control)
        out.append(state.vert_pos.copy())
    assert np.abs(out[0] - model.vert_rest).max() > 1e-3  # it moved
    np.testing.assert_allclose(out[1], out[0], rtol=0, atol=1e-12)


def test_inside_out_is_a_reflected_fit_without_volume():
    """The inversion check refuses a cell turned inside out (mirrored: its
    fit a reflection, its volume negative) and lets one whose fit flipped
    while it kept its volume go on (shape matching still pulls that one to
    the nearest rotation: the deep-flexion crease shears fat cells so)."""
    from hybrid.elastic.diagnostics import check_step
    from hybrid.elastic.forces import ForceEvaluator
    model = column_model(ncell=3, n_gon=4)
    state, ctrl = make_state(model), make_control(model)
    ev = ForceEvaluator(model, "numpy")
    check = DivergenceCheck(every=1)

    def cov_at(pos):
        return ev.evaluate(pos, ctrl.slot_rest, state.cell_rot, 2).cell_cov

    rest = model.vert_rest.copy()
    state.vert_pos[:] = rest
    check_step(model, check, state, rest, cov_at(rest), "implicit", 1e-3)  # at rest: fine
    flipped = -cov_at(rest)  # every fit a reflection, every volume as at rest
    check_step(model, check, state, rest, flipped, "implicit", 1e-3)
    mirrored = rest * np.array([-1.0, 1.0, 1.0])  # inside out: reflected and negative
    state.vert_pos[:] = mirrored
    with pytest.raises(DivergenceError) as err:
        check_step(model, check, state, mirrored, cov_at(mirrored), "implicit", 1e-3)
    assert err.value.reason == "inverted" and len(err.value.cells) == model.ncell
    check_step(model, DivergenceCheck(every=1, allow_inverted=True), state, mirrored,
               cov_at(mirrored), "implicit", 1e-3)
