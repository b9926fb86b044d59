"""Eq. (3): restoring forces and the rotation, anchored to analytic truth."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from conftest import prism_points, single_cell_model, tet_points
from hybrid.elastic import (
    ForceEvaluator, make_state, polar_rotation_svd, refine_rotations, rotation_residual,
)
from hybrid.elastic.lattice import limb_lattice


def random_rotation(rng):
    return polar_rotation_svd(rng.standard_normal((1, 3, 3)))[0]


def cell_points(n_gon, seed):
    rng = np.random.default_rng(seed)
    if n_gon == 2:  # stands for a tetrahedron
        p = tet_points()
    else:
        p = prism_points(n_gon, phase=rng.uniform(0, 1))
    return p + 0.001 * rng.standard_normal(p.shape)


def forces_at(model, pos, iterations=3):
    state = make_state(model, pos)  # exact (SVD) rotation, then refined
    ev = ForceEvaluator(model)
    return ev.evaluate(pos, model.slot_rest, state.cell_rot, iterations)


cells = st.tuples(st.sampled_from([2, 3, 4, 5, 6, 7, 8]), st.integers(0, 2**31 - 1))


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(cells)
def test_rigid_motion_gives_zero_force(cell):
    n_gon, seed = cell
    rng = np.random.default_rng(seed + 1)
    model = single_cell_model(cell_points(n_gon, seed))
    q = random_rotation(rng)
    moved = model.vert_rest @ q.T + rng.uniform(-1, 1, 3)
    f = forces_at(model, moved).vert_force
    # force scale k * size = 100 N/m * 0.01 m = 1 N; round-off only
    assert np.abs(f).max() < 1e-10


@settings(max_examples=60, deadline=None)
@given(cells, st.floats(0.0, 0.5))
def test_deformed_cell_has_zero_net_force_and_moment(cell, amount):
    n_gon, seed = cell
    rng = np.random.default_rng(seed + 2)
    model = single_cell_model(cell_points(n_gon, seed))
    size = model.cell_size[0]
    pos = model.vert_rest @ random_rotation(rng).T + amount * size * rng.standard_normal(
        model.vert_rest.shape)
    res = forces_at(model, pos, iterations=4)
    f = res.vert_force
    centroid = pos.mean(axis=0)
    moment = np.cross(pos - centroid, f).sum(axis=0)
    scale = model.cell_k[0] * size
    assert np.abs(f.sum(axis=0)).max() < 1e-12 * scale * len(pos)
    assert np.abs(moment).max() < 1e-9 * scale * size


def test_forces_equal_slot_by_slot_definition(rng):
    """The fused sparse evaluation equals k (Q R0_i - r_i) summed per vertex."""
    from hybrid.elastic import slot_deviation
    model = limb_lattice(1)
    pos = model.vert_rest + 1e-3 * rng.standard_normal(model.vert_rest.shape)
    res = forces_at(model, pos, iterations=1)
    dev = slot_deviation(model, pos, model.slot_rest, res.cell_rot)
    expect = model.scatter @ (model.slot_k[:, None] * dev)
    assert np.abs(res.vert_force - expect).max() < 1e-9 * np.abs(expect).max()


def test_rotation_matches_polar_decomposition(rng):
    # general matrices with det > 0 and a rotation part within 90 degrees of the start
    q = polar_rotation_svd(rng.standard_normal((200, 3, 3)))
    s = np.eye(3) + 0.4 * rng.standard_normal((200, 3, 3))
    s = 0.5 * (s + s.transpose(0, 2, 1)) + 0.5 * np.eye(3)
    a = q @ s
    keep = np.linalg.det(a) > 0
    a, q = a[keep], polar_rotation_svd(a[keep])
    start = polar_rotation_svd(np.eye(3) + 0.3 * rng.standard_normal((len(a), 3, 3))) @ q
    found = refine_rotations(start, a, 12)
    # reference: the polar rotation via SVD, A = U S V^T, Q = U V^T
    u, _, vt = np.linalg.svd(a)
    np.testing.assert_allclose(found, u @ vt, atol=1e-10)
    assert rotation_residual(found, a).max() < 1e-10


def test_rotation_is_proper_for_reflected_and_flat_cells(rng):
    flip = np.diag([1.0, 1.0, -1.0])
    reflected = polar_rotation_svd(rng.standard_normal((50, 3, 3))) @ flip
    flat = rng.standard_normal((50, 3, 3))
    flat[:, :, 2] = 0.0  # rank 2
    collapsed = np.zeros((5, 3, 3))
    for a in (reflected, flat, collapsed):
        start = np.tile(np.eye(3), (len(a), 1, 1))
        found = refine_rotations(start, a, 30)
        assert np.all(np.isfinite(found))
        np.testing.assert_allclose(np.linalg.det(found), 1.0, atol=1e-12)
        np.testing.assert_allclose(found @ found.transpose(0, 2, 1),
                                   np.broadcast_to(np.eye(3), found.shape), atol=1e-12)
    # a flat cell's rotation is still the best one: compare with the SVD answer
    found = refine_rotations(polar_rotation_svd(flat + 0.05 * rng.standard_normal(flat.shape)),
                             flat, 10)
    best = polar_rotation_svd(flat)
    np.testing.assert_allclose(np.einsum("nij,nij->n", found, flat),
                               np.einsum("nij,nij->n", best, flat), rtol=1e-10)
    # a collapsed cell keeps its previous rotation
    prev = polar_rotation_svd(rng.standard_normal((5, 3, 3)))
    np.testing.assert_allclose(refine_rotations(prev, collapsed, 3), prev, atol=1e-15)


def test_volume_term_force_is_minus_energy_gradient_and_balanced(rng):
    from conftest import prism_points
    from hybrid.elastic import CellModelBuilder
    from hybrid.elastic.volume import VolumeTerm
    b = CellModelBuilder()
    v = b.add_vertices(prism_points(5))
    b.add_cell(v, 1.0, 0.01, volume_stiffness=1e9)
    m = b.finalize()
    vt = VolumeTerm(m)
    x = m.vert_rest * 1.1 + 1e-4 * rng.standard_normal(m.vert_rest.shape)
    f, e = vt.forces(x)
    eps = 1e-8
    num = np.zeros_like(x)
    for i in range(x.size):
        xp = x.copy().ravel()
        xp[i] += eps
        xm = x.copy().ravel()
        xm[i] -= eps
        num.ravel()[i] = -(vt.forces(xp.reshape(-1, 3))[1] - vt.forces(xm.reshape(-1, 3))[1]) / (2 * eps)
    np.testing.assert_allclose(f, num, rtol=1e-5, atol=1e-9 * np.abs(f).max())
    assert np.abs(f.sum(axis=0)).max() < 1e-12 * np.abs(f).max() * len(x)
    moment = np.cross(x - x.mean(0), f).sum(axis=0)
    assert np.abs(moment).max() < 1e-12 * np.abs(f).max()


def test_anchor_reaction_balances_its_pull():
    from conftest import column_model
    from hybrid.elastic import make_control, make_integrator, make_state
    from hybrid.elastic.anchors import Anchors
    model = column_model(ncell=2, n_gon=4, fixed_bottom=True, gravity=(0, 0, -9.81))
    top = model.free_vert[-4:]
    anchors = Anchors([top], [500.0], model.nvert)
    for name in ("symplectic", "implicit"):
        state, ctrl = make_state(model), make_control(model)
        ctrl.anchor_target = model.vert_rest[top].mean(axis=0, keepdims=True) + [0, 0, 0.002]
        integ = make_integrator(name, model, 2e-4, damping=80.0, anchors=anchors)
        for _ in range(4000):
            integ.step(state, ctrl)
        # at rest: weight = pull of the bone below + pull of the anchor above
        weight = model.vert_mass[model.free_vert].sum() * np.array([0, 0, -9.81])
        total = state.kin_force.sum(axis=0) + state.anchor_force.sum(axis=0)
        np.testing.assert_allclose(total, weight, rtol=1e-5, atol=1e-8)
        assert state.anchor_force[0, 2] < 0  # the anchor is pulled down
