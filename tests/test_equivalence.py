"""The compiled kernels against the numpy reference, through whole coupled
steps: every integrator on the numba backend against the numpy backend, on
scenes that exercise the fibre force, the tendons and the condyle contact
(``knee_flexion``), the tissue contacts, anchored ends and stiff cells under
the multirate step (``knee_flexion_paper_model``) and a kinematic drive
(``fat_sleeve``). The tolerances are here, once, with their reasons."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hybrid.elastic.kernels import available as numba_available
from hybrid.scene import load_scene
from hybrid.solvers import make_simulator

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not numba_available(), reason="numba is not installed")]

STEPS = 30
#: m, the largest difference of a vertex position after :data:`STEPS` steps.
#: The compiled kernels sum each cell's and each vertex's terms in another
#: order than numpy's vectorized reductions: ~1e-16 relative a step, grown by
#: the steps' dynamics to ~1e-14 m (measured 1e-15-1.6e-14).
EXPLICIT_TOL = 1e-13
#: m, the same for the implicit integrator, whose ~10 solve iterations a step
#: carry the round-off further (measured 3e-15-2.8e-13)
IMPLICIT_TOL = 2e-12
#: rad, the joints' angles (measured below 3e-16)
ANGLE_TOL = 1e-14
#: relative, a results frame's torques, arms, tensions and lengths: the
#: trajectories' round-off above, carried through the frame's sums
FRAME_RTOL = 1e-8

CASES = [  # (scene, integrator, overrides, the tissue contacts on)
    ("knee_flexion", "symplectic", {}, False),
    ("knee_flexion", "implicit", {}, False),
    ("knee_flexion", "paper", {"dt": 2e-5, "duration": 0.1}, False),  # forward Euler: tiny steps
    ("knee_flexion", "symplectic", {}, True),
    ("knee_flexion_paper_model", "symplectic", {}, False),  # multirate, 6 stiff substeps, pins
    ("knee_flexion_paper_model", "implicit", {"dt": 2.5e-4, "stiff_substeps": 1}, False),
    ("fat_sleeve", "symplectic", {}, False),
    ("fat_sleeve", "implicit", {}, False),
    ("fat_sleeve", "paper", {"dt": 2e-5, "duration": 0.1}, False),
]


def _scene(name, integrator, overrides, contact, backend):
    sc = load_scene(name).with_overrides(integrator=integrator, backend=backend, **overrides)
    if contact:
        sc = dataclasses.replace(sc, materials=dataclasses.replace(sc.materials,
                                                                   tissue_contact=True))
    # forward Euler below the build-time limit's prediction is what is compared here
    return dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, check_dt=False))


@pytest.mark.parametrize("name, integrator, overrides, contact", CASES,
                         ids=[f"{c[0]}-{c[1]}{'-contact' if c[3] else ''}" for c in CASES])
def test_numba_steps_equal_the_numpy_reference(name, integrator, overrides, contact):
    runs = {}
    for backend in ("numpy", "numba"):
        sim = make_simulator(_scene(name, integrator, overrides, contact, backend))
        assert sim.integrator.backend == backend
        start = sim.state.vert_pos.copy()
        for _ in range(STEPS):
            sim.step()
        runs[backend] = (sim.state.vert_pos.copy(), sim.angles, start, sim.frame())
    (x_np, q_np, start, fr_np), (x_nb, q_nb, _, fr_nb) = runs["numpy"], runs["numba"]
    assert np.abs(x_np - start).max() > 1e-7  # the tissue moved: there is something to compare
    tol = IMPLICIT_TOL if integrator == "implicit" else EXPLICIT_TOL
    assert np.abs(x_np - x_nb).max() <= tol
    assert np.abs(q_np - q_nb).max() <= ANGLE_TOL
    # the results frame's measures (its compiled torques, arms and volumes)
    for key in ("torque", "excursion_arm", "moment_arm", "tension", "fibre_length"):
        a, b = fr_np["muscle"][key], fr_nb["muscle"][key]
        atol = FRAME_RTOL * np.abs(a).max(initial=0.0)
        np.testing.assert_allclose(b, a, rtol=FRAME_RTOL, atol=atol, err_msg=key)
    np.testing.assert_allclose(fr_nb["muscle_volume"], fr_np["muscle_volume"], rtol=1e-12)
    for joint, parts in fr_np["joints"].items():
        for key in ("fat_torque", "constraint_torque", "tissue_torque"):
            a, b = parts[key], fr_nb["joints"][joint][key]
            assert abs(a - b) <= FRAME_RTOL * max(abs(a), 1e-3), (joint, key, a, b)
