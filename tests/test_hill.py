"""Hill-type muscle building blocks: De Groote 2016 curves and Thelen 2003
activation dynamics (exact update)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hybrid.elastic.kernels import resolve_backend
from hybrid.muscles.hill import (
    ActivationDynamics, active_force_length, force_velocity, force_velocity_inverse,
    passive_force_length,
)


def test_curves_equal_opensims_degroote_fregly_2016():
    osim = pytest.importorskip("opensim")
    m = osim.DeGrooteFregly2016Muscle()
    for l in np.linspace(0.25, 1.9, 34):
        assert active_force_length(l) == pytest.approx(m.calcActiveForceLengthMultiplier(l),
                                                       abs=1e-12)
        assert passive_force_length(l) == pytest.approx(m.calcPassiveForceMultiplier(l),
                                                        abs=1e-12)
    for v in np.linspace(-1.0, 1.0, 21):
        assert force_velocity(v) == pytest.approx(m.calcForceVelocityMultiplier(v), abs=1e-12)


def test_curve_landmarks():
    """Closed-form landmarks, independent of OpenSim."""
    assert active_force_length(1.0) == pytest.approx(1.0, abs=1e-12)
    l = np.linspace(0.4, 1.8, 2801)
    # the three-term fit peaks just past the optimal length (at 1.0133, 1.0011)
    assert l[np.argmax(active_force_length(l))] == pytest.approx(1.0, abs=0.02)
    assert active_force_length(l).max() < 1.002
    assert active_force_length(0.45) < 0.15 and active_force_length(1.8) < 0.1
    assert passive_force_length(0.2) == 0.0 and passive_force_length(0.1) == 0.0
    assert passive_force_length(1.6) == pytest.approx(1.0, abs=1e-12)  # F0 at e0 = 0.6
    assert force_velocity(0.0) == pytest.approx(1.0, abs=1e-12)
    assert force_velocity(-1.0) == pytest.approx(0.0, abs=1e-12)
    assert 1.5 < force_velocity(1.0) < 2.0  # eccentric enhancement
    v = np.linspace(-1, 1, 41)
    assert np.all(np.diff(force_velocity(v)) > 0)
    assert np.allclose(force_velocity_inverse(force_velocity(v)), v, atol=1e-12)


BACKENDS = ["numpy"] + (["numba"] if resolve_backend("auto") == "numba" else [])


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("a0, u", [(0.0, 1.0), (0.05, 0.7), (1.0, 0.0), (0.8, 0.2),
                                   (0.4, 0.4), (0.01, 0.02)])
def test_activation_step_is_exact_for_any_step(a0, u, backend):
    ad = ActivationDynamics()
    for h in (1e-4, 1e-3, 1e-2, 0.1):
        sol = solve_ivp(lambda t, a: ad.rate(a, u), (0, h), [a0], rtol=1e-12, atol=1e-14,
                        method="DOP853")
        assert ad.step(np.array([a0]), np.array([u]), h, backend)[0] == pytest.approx(
            sol.y[0, -1], abs=1e-11)
    # one long step equals many short ones (no step-size dependence)
    a = np.array([a0])
    for _ in range(100):
        a = ad.step(a, np.array([u]), 1e-3, backend)
    assert a[0] == pytest.approx(ad.step(np.array([a0]), np.array([u]), 0.1, backend)[0],
                                 abs=1e-12)


def test_activation_step_backends_agree():
    """The compiled step (its Lambert W by Halley's iteration) against the
    numpy one (scipy's), over activations, excitations past both ends and
    step sizes: to round-off."""
    if len(BACKENDS) < 2:
        pytest.skip("numba is not installed")
    ad = ActivationDynamics(a_min=0.01)
    rng = np.random.default_rng(0)
    a, u = rng.uniform(0.01, 1.0, 5000), rng.uniform(-0.2, 1.2, 5000)
    u[:50] = a[:50]  # held
    for h in (1e-5, 1e-3, 0.05, 1.0):
        np.testing.assert_allclose(ad.step(a, u, h, "numba"), ad.step(a, u, h), rtol=0,
                                   atol=2e-15)


def test_activation_follows_its_time_constants():
    """Near a = 0 the rise has the time constant 0.5 tau_act, near a = 1 the
    fall 0.5 tau_deact (Thelen's tau(a)); rising is faster than falling."""
    ad = ActivationDynamics(tau_act=0.01, tau_deact=0.04)
    h = 1e-9
    # initial slopes: (u - a) / (tau_act (0.5 + 1.5 a)) at a = 0, u = 1
    assert ad.step(np.array([0.0]), np.array([1.0]), h)[0] / h == pytest.approx(
        1.0 / (0.01 * 0.5), rel=1e-5)
    # (u - a) (0.5 + 1.5 a) / tau_deact at a = 1, u = 0: -2 / 0.04
    assert (1.0 - ad.step(np.array([1.0]), np.array([0.0]), h)[0]) / h == pytest.approx(
        2.0 / 0.04, rel=1e-5)
    t = np.linspace(0, 0.2, 2001)
    rise = np.array([ad.step(np.array([0.0]), np.array([1.0]), s)[0] for s in t])
    fall = np.array([ad.step(np.array([1.0]), np.array([0.0]), s)[0] for s in t])
    t90_rise = t[np.argmax(rise >= 0.9)]
    t10_fall = t[np.argmax(fall <= 0.1)]
    assert 0.01 < t90_rise < 0.05 and t10_fall > 2 * t90_rise
    assert np.all(np.diff(rise) >= 0) and np.all(np.diff(fall) <= 0)
    assert rise[-1] <= 1.0 and fall[-1] >= 0.0


def test_activation_is_vectorized_and_clips_excitation():
    ad = ActivationDynamics(a_min=0.01)
    a = ad.step(np.array([0.2, 0.5, 0.9]), np.array([1.5, 0.5, -1.0]), 0.01)
    assert a[1] == 0.5 and 0.2 < a[0] < 1.0 and 0.01 <= a[2] < 0.9
    with pytest.raises(ValueError, match="time constants"):
        ActivationDynamics(tau_act=0.0)


def test_curve_slopes_are_the_curves_derivatives():
    from hybrid.muscles.hill import (active_force_length_slope, force_velocity_slope,
                                     passive_force_length_slope)
    e = 1e-6
    for f, df, lo, hi in ((active_force_length, active_force_length_slope, 0.1, 1.9),
                          (passive_force_length, passive_force_length_slope, 0.25, 1.9),
                          (force_velocity, force_velocity_slope, -0.95, 0.95)):
        x = np.linspace(lo, hi, 101)
        np.testing.assert_allclose(df(x), (f(x + e) - f(x - e)) / (2 * e), atol=1e-7)
    assert passive_force_length_slope(0.1) == 0.0  # held at 0 below l = 0.2


def test_mujoco_curves_equal_mujocos_own():
    """``force_curves = "myoleg"``: MuJoCo's active force-length and
    force-velocity product (``mju_muscleGain``) and passive curve
    (``mju_muscleBias``) to round-off at random lengths, velocities and
    parameters, across every piece; their slopes the curves' derivatives
    (central differences away from the pieces' joints); numpy and the
    compiled kernel the same numbers."""
    import mujoco
    from hybrid.muscles.fibres import HillParameters
    from hybrid.muscles.hill import mujoco_curves_and_slopes
    rng = np.random.default_rng(5)
    n = 500
    curves = np.c_[rng.uniform(0.0, 0.8, n), rng.uniform(1.2, 3.5, n), rng.uniform(0.5, 2.0, n),
                   rng.uniform(1.2, 1.8, n)]
    l, v = rng.uniform(-0.2, 4.0, n), rng.uniform(-1.5, 1.5, n)
    fl, dfl, fpe, dfpe, fv, dfv = mujoco_curves_and_slopes(l, v, curves)
    gain, bias = np.empty(n), np.empty(n)
    for i in range(n):  # F0 = 1, L0 = 1 (range [0, 1] over lengths [0, 1]), vmax 10
        prm = np.array([0.0, 1.0, 1.0, 1.0, curves[i, 0], curves[i, 1], 10.0, curves[i, 2],
                        curves[i, 3]])
        gain[i] = -mujoco.mju_muscleGain(l[i], 10.0 * v[i], np.array([0.0, 1.0]), 1.0, prm)
        bias[i] = -mujoco.mju_muscleBias(l[i], np.array([0.0, 1.0]), 1.0, prm)
    np.testing.assert_allclose(fl * fv, gain, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(fpe, bias, rtol=1e-12, atol=1e-15)
    assert (fl > 0).sum() > 100 and (fpe > 0).sum() > 100 and (fv > 1).sum() > 50
    h = 1e-6
    up, dn = (mujoco_curves_and_slopes(l + s, v + s, curves) for s in (h, -h))
    lmin, lmax = curves[:, 0], curves[:, 1]
    joints_l = np.c_[lmin, 0.5 * (lmin + 1), np.ones(n), 0.5 * (1 + lmax), lmax]
    smooth_l = np.abs(l[:, None] - joints_l).min(axis=1) > 1e-3
    smooth_v = np.abs(v[:, None] - np.c_[-np.ones(n), np.zeros(n), curves[:, 3] - 1]).min(
        axis=1) > 1e-3
    for k, slope, ok in ((0, dfl, smooth_l), (2, dfpe, smooth_l), (4, dfv, smooth_v)):
        np.testing.assert_allclose((up[k] - dn[k])[ok] / (2 * h), slope[ok], rtol=1e-5,
                                   atol=1e-6)
    hill = HillParameters(np.full(n, 1000.0), np.full(n, 0.1), np.full(n, 0.2), np.ones(n),
                          curves)
    a, length, rate = rng.uniform(0, 1, n), rng.uniform(0.1, 0.4, n), rng.uniform(-1, 1, n)
    ref = hill.tension(a, length, rate)
    if resolve_backend("auto") == "numba":
        for got, want in zip(hill.evaluate(a, length, rate, "numba"), ref):
            np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-12)
