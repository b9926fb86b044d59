"""A simulator's whole state: taken, pickled, restored; the run goes on bit
for bit, in the same simulator or a new one built from the same scene."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

from hybrid.scene import load_scene
from hybrid.simstate import SimState
from hybrid.solvers import make_simulator


def _flat(frame: dict) -> dict:
    """A results frame's arrays by key path."""
    out = {}
    for k, v in frame.items():
        if isinstance(v, dict):
            out.update({f"{k}/{kk}": vv for kk, vv in _flat(v).items()})
        else:
            out[k] = np.array(v)  # a copy
    return out


def _run(sim, n: int) -> list:
    out = []
    for _ in range(n):
        sim.step()
        out.append(_flat(sim.frame()))
    return out


def _same(a: list, b: list) -> None:
    assert len(a) == len(b)
    for fa, fb in zip(a, b):
        assert fa.keys() == fb.keys()
        for k in fa:
            np.testing.assert_array_equal(fa[k], fb[k], err_msg=k)


@pytest.fixture(scope="module")
def knee_with_contact():
    """knee_flexion with both tissue contacts on (the skin's and the bones')."""
    sc = load_scene("knee_flexion")
    return dataclasses.replace(sc, materials=dataclasses.replace(sc.materials,
                                                                 tissue_contact=True))


@pytest.mark.parametrize("solver", ["hybrid", "pure"])
def test_restored_state_continues_bit_for_bit(knee_with_contact, solver):
    scene = knee_with_contact.with_overrides(solver=solver)
    sim = make_simulator(scene)
    _run(sim, 25)  # the hamstrings pulling, the knee moving, the contacts' lists made
    state = sim.get_state()
    assert isinstance(state, SimState) and state.time == pytest.approx(0.025)
    at_snapshot = _flat(sim.frame())
    blob = pickle.dumps(state)
    ahead = _run(sim, 30)
    assert state.time == pytest.approx(0.025)  # an independent copy: untouched by the steps
    sim.set_state(pickle.loads(blob))
    _same([_flat(sim.frame())], [at_snapshot])  # a frame is a function of the state
    _same(_run(sim, 30), ahead)
    fresh = make_simulator(scene)  # another simulator of the same scene, from the state
    fresh.set_state(state)
    assert fresh.time == pytest.approx(0.025) and fresh.steps == 25
    _same(_run(fresh, 30), ahead)


def test_forked_simulators_share_nothing():
    """A state set into a second simulator shares no array with the first:
    stepping one leaves the other where it was (a fork for a sweep)."""
    scene = load_scene("single_muscle")
    base = make_simulator(scene)
    _run(base, 20)
    other = make_simulator(scene)
    other.set_state(base.get_state())
    before = _flat(base.frame())
    _run(other, 10)
    _same([_flat(base.frame())], [before])
    assert other.time > base.time
    twin = make_forked(base)
    _same(_run(twin, 10), _run(base, 10))


def make_forked(sim):
    """A new simulator of ``sim``'s scene at ``sim``'s state."""
    twin = make_simulator(sim.sm.scene)
    twin.set_state(sim.get_state())
    return twin


def test_a_state_that_does_not_fit_is_refused():
    sim = make_simulator(load_scene("single_muscle"))
    with pytest.raises(TypeError, match="takes a SimState"):
        sim.set_state({"time": 0.0})
    state = sim.get_state()
    pure = make_simulator(load_scene("single_muscle").with_overrides(solver="pure"))
    with pytest.raises(ValueError, match="does not fit this pure simulator"):
        pure.set_state(state)
