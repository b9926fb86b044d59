"""Tissue damping acts on motion relative to the bones: a limb moving rigidly
loses no energy to it, deformation is still damped."""

import dataclasses

import numpy as np
import pytest

from hybrid.elastic import kinetic_energy, make_control, make_integrator, make_state
from hybrid.elastic.geometry import cross_rows
from hybrid.scene import load_scene
from hybrid.solvers import make_simulator

from conftest import column_model


def _rigid_field(x, omega, v0, centre):
    return v0 + cross_rows(np.broadcast_to(omega, x.shape), x - centre)


@pytest.mark.slow
@pytest.mark.parametrize("integrator, extra", [
    ("symplectic", {}), ("symplectic", {"backend": "numba", "stiff_substeps": 3}),
    ("symplectic", {"backend": "numpy", "stiff_substeps": 3}), ("implicit", {}),
])
def test_rigid_motion_keeps_its_energy_only_with_the_reference_field(integrator, extra):
    """A free column spinning and drifting: with ``damping_vel`` equal to its
    rigid velocity field nothing is lost over a few steps (to the first order of
    the step, the field held over it); with absolute damping it loses ~2 alpha h
    of its energy per step."""
    if extra.get("backend") == "numba":
        pytest.importorskip("numba")
    m = column_model(ncell=4, n_gon=4, k=50.0, fixed_bottom=False)
    h, alpha = 1e-4, 20.0
    if extra.get("stiff_substeps"):
        extra = {**extra, "stiff": np.array([True, False, False, True])}
    results = {}
    for relative in (True, False):
        integ = make_integrator(integrator, m, h, damping=alpha, **extra)
        st = make_state(m)
        centre = m.vert_mass @ st.vert_pos / m.vert_mass.sum()
        omega, v0 = np.array([0.0, 0.0, 2.0]), np.array([0.1, 0.0, 0.0])
        st.vert_vel[:] = _rigid_field(st.vert_pos, omega, v0, centre)
        ctrl = make_control(m, st)
        e0 = kinetic_energy(m, st)
        for i in range(20):
            if relative:
                c = centre + v0 * (i * h)
                ctrl.damping_vel = _rigid_field(st.vert_pos, omega, v0, c)
            integ.step(st, ctrl)
        results[relative] = kinetic_energy(m, st) / e0
    assert abs(results[True] - 1.0) < 2e-3
    assert results[False] == pytest.approx(np.exp(-2 * alpha * 20 * h), rel=2e-2)


def test_deformation_is_still_damped():
    """A stretched column vibrating about rest: damped at the same rate whether
    the reference is the (zero) rigid motion or absent."""
    m = column_model(ncell=4, n_gon=4, k=50.0)
    energies = []
    for ref in (None, np.zeros((m.nvert, 3))):
        integ = make_integrator("symplectic", m, 1e-4, damping=50.0)
        st = make_state(m, m.vert_rest * [1.0, 1.0, 1.2])
        ctrl = make_control(m, make_state(m))
        ctrl.damping_vel = ref
        kin = []
        for _ in range(3000):
            integ.step(st, ctrl)
            kin.append(kinetic_energy(m, st))
        energies.append(np.array(kin))
    assert np.array_equal(energies[0], energies[1])
    assert energies[0][-500:].max() < 0.05 * energies[0][:500].max()


def test_a_rigidly_driven_shank_is_not_dragged_by_the_tissue_damping():
    """The knee driven at 6.3 rad/s, no muscle active: the moment of the damping
    forces about the knee axis, sampled over the swing, is a small fraction of
    what absolute (mass-proportional) damping applies in the same states (~10 N
    m: the drag the issue measured on the swinging shank, on the drawn
    phantom)."""
    sc = load_scene("knee_flexion_drawn")
    sc = dataclasses.replace(
        sc, activation=dataclasses.replace(sc.activation, muscles="none")).with_joint(
        "knee", drive="kinematic", drive_deg=((0.0, 0.0), (0.25, 90.0), (1.0, 90.0)))
    sim = make_simulator(sc.with_overrides(duration=0.25))
    sm, st = sim.sm, sim.state
    alpha = sim.integrator.damping
    free = ~sm.cell.vert_kinematic
    m = sm.cell.vert_mass[free, None]
    relative, absolute = [], []
    for _ in range(240):
        sim.step()
        if sim.time > 0.1:
            r = st.vert_pos[free] - sm.first_joint.point
            ref = sim.control.damping_vel[free]
            for out, f in ((relative, -alpha * m * (st.vert_vel[free] - ref)),
                           (absolute, -alpha * m * st.vert_vel[free])):
                out.append(cross_rows(r, f).sum(axis=0) @ sm.first_joint.axis)
    relative, absolute = np.abs(relative).mean(), np.abs(absolute).mean()
    print(f"damping moment {relative:.3f} N m; absolute damping {absolute:.2f} N m")
    assert absolute > 5.0
    assert relative < 0.1 * absolute


def test_world_damping_is_the_old_absolute_drag():
    """``damping_relative_to = "world"`` leaves ``damping_vel`` unset: the
    integrators damp the absolute velocity (the previous behaviour)."""
    sc = load_scene("single_muscle")
    w = dataclasses.replace(sc, materials=dataclasses.replace(
        sc.materials, damping_relative_to="world"))
    a, b = make_simulator(sc), make_simulator(w)
    for _ in range(5):
        a.step()
        b.step()
    assert a.control.damping_vel is not None and b.control.damping_vel is None


def test_compiled_reference_field_equals_numpy():
    kernels = pytest.importorskip("hybrid.elastic.kernels")
    if kernels.rigid_velocities is None:
        pytest.skip("numba not installed")
    from hybrid.elastic.geometry import rigid_velocities
    rng = np.random.default_rng(3)
    pos, body = rng.normal(size=(400, 3)), rng.integers(0, 5, 400)
    vel, omega, origin = (rng.normal(size=(5, 3)) for _ in range(3))
    out = np.empty((400, 3))
    kernels.rigid_velocities(pos, body, vel, omega, origin, out)
    assert np.allclose(out, rigid_velocities(pos, body, vel, omega, origin), atol=1e-14)
