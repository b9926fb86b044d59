"""Stability on stiff and extreme cases: each runs stably or stops with a clear
error (a validation error at build time, the typed divergence error while
running); never NaN, never a hang. The fast subset of ``hybrid report stability``."""

import dataclasses

import numpy as np
import pytest

from conftest import column_model
from hybrid.build import assemble, check_time_step
from hybrid.elastic import (
    CellModelBuilder, elastic_energy, kinetic_energy, make_control,
    make_integrator, make_state, stable_dt,
)
from hybrid.report.runs import RunSpec, measure
from hybrid.report.stability import cell_spec, predicted_limit
from hybrid.scene import load_scene


def outcome(spec):
    r = measure(spec)
    if r["status"] == "ok":
        assert np.all(np.isfinite(r["angle"])) and np.all(np.isfinite(r["skin"]))
    return r


def test_implicit_holds_k_1e9_at_dt_1e2_on_the_small_scene():
    r = outcome(cell_spec("single_muscle", "implicit", 1e9, 1e-2, 50))
    assert r["status"] == "ok", r["error"]


@pytest.mark.parametrize("integrator", ["paper", "symplectic"])
def test_explicit_past_the_predicted_limit_diverges_with_the_typed_error(integrator):
    k = 1e6
    limit = predicted_limit("single_muscle", "symplectic", k)
    r = outcome(cell_spec("single_muscle", integrator, k, 5 * limit, 200))
    assert r["status"] == "diverged"
    assert "simulation diverged" in r["error"] and "step" in r["error"]
    # with the build-time check on, the same run is refused with the limit named
    spec = dataclasses.replace(cell_spec("single_muscle", integrator, k, 5 * limit, 200),
                               check_dt=True)
    r = measure(spec)
    assert r["status"] == "refused" and "past what the" in r["error"]
    assert ("its stable step is" if integrator == "symplectic" else
            "forward Euler is unstable") in r["error"]


def test_paper_parameters_scene_stops_with_the_typed_error():
    """Table 2 taken literally puts 1 kg on every node: ~7 t of tissue on a
    1 kg shank. The tissue alone is stable at 1 ms (limit 1.6 ms), but its
    reaction reaches the light bone explicitly (first-order splitting) and the
    coupled system blows up within a few steps: the typed error says so."""
    r = outcome(RunSpec("paper_parameters", "hybrid", "symplectic", 1e-3, steps=30,
                        duration=0.03))
    assert r["status"] == "diverged", r
    assert "simulation diverged (runaway) at step" in r["error"] and "cells [" in r["error"]
    with pytest.raises(ValueError, match="forward Euler is unstable|past what the paper"):
        sc = load_scene("paper_parameters").with_overrides(integrator="paper")
        sc = dataclasses.replace(sc, materials=dataclasses.replace(sc.materials, damping=0.0))
        check_time_step(assemble(sc))


def extreme(**activation):
    # at 1 ms with 4 substeps, four times the scene's step: the cases stress it
    sc = load_scene("single_muscle").with_overrides(dt=0.001, substeps=4)
    return dataclasses.replace(sc, activation=dataclasses.replace(sc.activation, **activation))


@pytest.mark.parametrize("activation", [
    {"floor": 0.5},  # contraction to half the rest length
    {"ramp": 0.0},  # full activation switched on in one step
    {"ramp": 0.0, "c": 0.99, "floor": 0.5},  # both, ten times the paper's rate
])
def test_extreme_contractions_hold(activation):
    """Each runs its 0.3 s to the end stop (~130 deg) with finite tissue (a
    divergence would raise the typed error and fail the test)."""
    from hybrid.solvers import make_simulator
    sim = make_simulator(extreme(**activation).with_overrides(duration=0.3))
    for _ in range(300):
        sim.step()
    assert np.all(np.isfinite(sim.state.vert_pos))
    assert np.radians(120.0) < sim.angle < np.radians(140.0)


def test_knee_driven_into_its_limit_at_high_speed():
    from hybrid.solvers import make_simulator
    sc = extreme(ramp=0.0, c=0.99)
    sc = sc.with_joint("knee", range_deg=(-5.0, 20.0))
    sim = make_simulator(sc.with_overrides(duration=0.3))
    peak, speed = -np.inf, 0.0
    for _ in range(300):
        sim.step()
        peak = max(peak, sim.angle)
        speed = max(speed, abs(sim.velocity))
    assert speed > 5.0  # rad/s: it hit the limit fast
    assert peak < np.radians(20.0 + 3.0)  # the soft limit lets it in by under 3 degrees


def test_inverted_or_flat_cells_are_refused_at_build():
    from conftest import prism_points
    for pts, cell in ((prism_points(4), [3, 2, 1, 0, 7, 6, 5, 4]),
                      (prism_points(4, height=1e-12), list(range(8)))):
        b = CellModelBuilder()
        b.add_vertices(pts)
        b.add_cell(cell, 1.0, 1.0)
        with pytest.raises(ValueError, match="inverted|flat"):
            b.finalize()


def test_mass_ratio_of_a_million():
    b = CellModelBuilder(gravity=(0, 0, -9.81))
    m = column_model(ncell=3, n_gon=4)
    mass = np.full(m.nvert, 1e-3)
    mass[-1] = 1e3  # 1e6 times the others
    v = b.add_vertices(m.vert_rest, mass=mass, kinematic=m.vert_kinematic)
    for c in range(m.ncell):
        b.add_cell(v[m.cell_vertices(c)], 50.0, 0.0)
    model = b.finalize()
    for name, dt in (("symplectic", 0.9 * stable_dt(model, "symplectic", exact=True)),
                     ("implicit", 1e-2)):
        state, ctrl = make_state(model), make_control(model)
        integ = make_integrator(name, model, dt, damping=1.0, check=None)
        for _ in range(300):
            integ.step(state, ctrl)
        assert np.all(np.isfinite(state.vert_pos))


def test_stiffness_1e10_with_dt_1e2():
    model = column_model(ncell=3, n_gon=6, k=1e10, gravity=(0, 0, -9.81))
    state, ctrl = make_state(model), make_control(model)
    integ = make_integrator("implicit", model, 1e-2)
    for _ in range(50):
        integ.step(state, ctrl)
    assert np.abs(state.vert_pos - model.vert_rest).max() < 1e-6
    sc = load_scene("single_muscle")
    sc = dataclasses.replace(sc, materials=dataclasses.replace(
        sc.materials, preset="paper", paper_muscle_k=1e10)).with_overrides(dt=1e-2, substeps=1)
    with pytest.raises(ValueError, match="past what the symplectic integrator can hold"):
        check_time_step(assemble(sc))


@pytest.mark.slow
def test_very_long_run_does_not_gain_energy():
    model = column_model(ncell=3, n_gon=4)
    state, ctrl = make_state(model), make_control(model)
    rng = np.random.default_rng(5)
    state.vert_vel[model.free_vert] = 0.05 * rng.standard_normal((len(model.free_vert), 3))
    dt = 0.3 * stable_dt(model, "symplectic", exact=True)
    integ = make_integrator("symplectic", model, dt)
    energies = []
    for i in range(100_000):
        integ.step(state, ctrl)
        if i % 500 == 0:
            energies.append(kinetic_energy(model, state)
                            + elastic_energy(model, state.vert_pos, ctrl.slot_rest, state.cell_rot))
    e = np.array(energies)
    n = len(e) // 10
    # no upward drift beyond the symplectic bound 2 h w E0 (test_elastic_dynamics)
    from hybrid.elastic import max_frequency
    bound = 2 * dt * max_frequency(model, exact=True) * e[0]
    assert e[-n:].mean() <= e[:n].mean() + 0.1 * bound


def test_error_sweep_plans_the_multirate_step_on_the_knee():
    from hybrid.report.error_runtime import plan
    from hybrid.report.runs import build_scene, variant
    _, _, hill = plan("knee_flexion")  # soft cells: nothing to subcycle
    assert not [r for r in hill if r.stiff_substeps > 1]
    _, _, runs = plan("knee_flexion_paper_model")
    mr = [r for r in runs if r.stiff_substeps > 1]
    assert {r.solver for r in mr} == {"hybrid", "pure"}
    for r in mr:  # the stiff substep stays 1/6 ms
        assert r.dt / r.stiff_substeps == pytest.approx(1e-3 / 6)
        assert build_scene(r).simulation.stiff_substeps == r.stiff_substeps
    # every other run is uniform, whatever the scene file says
    assert all(build_scene(r).simulation.stiff_substeps == 1 for r in runs if r not in mr)
    assert variant("symplectic", 10, 6) == "symplectic multirate"
    assert variant("implicit", 3, 1) == "implicit it3" and variant("paper") == "paper"
    assert variant("symplectic", riding="start") == "symplectic start velocity"
    assert variant("implicit", 3, riding="extrapolated") == "implicit it3 extrapolated"


def test_report_times_fall_between_steps_that_do_not_divide_them():
    """A step that does not divide the report interval is sampled between the
    two steps round each report time (rounding to the nearest step shifted
    the instants by up to half a step: at 1.5 ms and 3 ms the knee's sweep
    compared one and three shared instants and reported 0.5 and 0.09 deg)."""
    from hybrid.report.runs import _report_steps
    for dt in (1e-3, 1.25e-3, 1.5e-3, 3e-3, 4e-3, 1 / 80000):
        times, lo, hi, w = _report_steps(int(round(0.3 / dt)), dt, 0.01)
        np.testing.assert_allclose(times, 0.01 * np.arange(1, 31), atol=1e-12)
        np.testing.assert_allclose((lo + w * (hi - lo)) * dt, times, atol=1e-12)
        assert np.all((hi - lo <= 1) & (w > 0) & (w <= 1))
        assert np.all((hi == lo) == (np.abs(times / dt - np.round(times / dt)) < 1e-6))
    # a run that stops early samples what it reached
    times, *_ = _report_steps(150, 1.5e-3, 0.01)
    assert times[-1] == pytest.approx(0.22)


@pytest.mark.slow
def test_multirate_knee_at_rest_undamped_keeps_its_energy():
    """The knee with its calibrated (stiff) hamstrings held, no damping, no
    gravity, perturbed: a symplectic step keeps the energy bounded. Without the
    ring of neighbour cells in the stiff part the multirate step's impulses
    resonated with the stiff modes and it blew up after ~4 s."""
    import dataclasses
    from hybrid.coupling import HybridSimulator
    from hybrid.elastic import kinetic_energy
    from hybrid.scene import load_scene
    sc = load_scene("knee_flexion_paper_model")
    sc = dataclasses.replace(
        sc, materials=dataclasses.replace(sc.materials, damping=0.0),
        activation=dataclasses.replace(sc.activation, start=1e3),  # stiff, not contracting
        body=dataclasses.replace(sc.body, gravity=False)).with_joint("knee", damping=0.0)
    sim = HybridSimulator.from_scene(sc)
    assert sim.integrator.stiff.sum() > 58  # the hamstrings and their ring
    free = sim.sm.cell.free_vert
    sim.state.vert_pos[free] += 2e-4 * np.random.default_rng(0).standard_normal((len(free), 3))
    energy = []
    for i in range(4500):
        sim.step()
        if i % 100 == 0:
            energy.append(kinetic_energy(sim.sm.cell, sim.state))
    energy = np.array(energy)
    assert energy[-10:].max() < 1.5 * energy[:10].max()


def _knee_angles(dt: float, riding: str, until: float = 0.15) -> np.ndarray:
    """knee_flexion's angle (deg) every 10 ms to ``until`` s."""
    from hybrid.solvers import make_simulator
    sc = load_scene("knee_flexion").with_overrides(dt=dt)
    sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation,
                                                                riding_velocity=riding))
    sim = make_simulator(sc)
    every, out = int(round(0.01 / dt)), []
    for i in range(int(round(until / dt))):
        sim.step()
        if (i + 1) % every == 0:
            out.append(sim.angle)
    return np.degrees(out)


@pytest.mark.slow
def test_extrapolated_riding_velocity_removes_the_coupling_lead():
    """The knee's first 0.15 s at 1 and 0.5 ms against the same at 0.125 ms:
    with the riding vertices on the bones' start velocities the tissue's
    inertia reacts a step late and the knee runs ahead, the lead growing
    (measured 0.24 deg at 0.15 s at 1 ms, 0.17 at 0.5 ms: first order); on
    the extrapolated velocity (the default) the lead is gone: the error is
    smaller (0.16 deg, behind) and falls faster than the step (0.03 deg at
    0.5 ms), the higher order that simulation.py's docstring claims."""
    fine = _knee_angles(1.25e-4, "extrapolated")
    ext = _knee_angles(1e-3, "extrapolated") - fine
    ext_half = _knee_angles(5e-4, "extrapolated") - fine
    start = _knee_angles(1e-3, "start") - fine
    assert np.all(np.diff(start[4:]) > 0) and start[-1] > 0.2  # the lead grows
    assert np.abs(ext).max() < start[-1], (ext, start)
    # past the ramp (50 ms), halving the step cuts the error by more than 3
    # (a first-order error would halve)
    assert np.abs(ext[4:]).max() > 3 * np.abs(ext_half[4:]).max(), (ext, ext_half)


def test_step_size_report_measures_the_shipped_step_against_finer_ones(tmp_path):
    """``hybrid report step-size`` on 50 ms of co_contraction: a row per
    coarser step, each against dt / 8; the angle errors fall as the step
    halves (first order: at least 1.5x a halving), the cells' volume
    changes too; the table says which meet the targets; an unknown scene is
    refused before any run."""
    import concurrent.futures as cf

    from hybrid.report.step_size import run_step_size
    with cf.ThreadPoolExecutor(2) as ex:
        rows = run_step_size(("co_contraction",), tmp_path, duration=0.05, executor=ex,
                             progress=False)
    assert [r["dt"] for r in rows] == pytest.approx([1e-3, 5e-4, 2.5e-4])
    err = [r["angle_max_deg"] for r in rows]
    assert err[0] > 1.5 * err[1] > 2.25 * err[2] > 0
    assert rows[0]["muscle_cell_pct"] > rows[2]["muscle_cell_pct"] > 0
    assert all(r["meets"] for r in rows)  # co-contracted and held: within 0.01 deg
    table = (tmp_path / "step_size.md").read_text()
    assert "| co_contraction | 1 |" in table and table.count("| yes |") == 3
    assert "* co_contraction: 1 ms" in table
    from hybrid.report.step_size import largest_meeting
    rows[1] = dict(rows[1], meets=False)  # dt/2 failing: only dt/4 counts
    assert largest_meeting(rows) == {"co_contraction": pytest.approx(2.5e-4)}
    assert (tmp_path / "step_size.csv").read_text().count("\n") == 4
    with pytest.raises(ValueError, match="no_such_scene"):
        run_step_size(("no_such_scene",), tmp_path / "x", duration=0.05, progress=False)
