"""Tendon paths (hybrid.muscles.tendons) against finite differences."""

import numpy as np
import pytest

from hybrid.muscles.tendons import Tendons
from hybrid.simulation import rotation_about


def two_tendons():
    """Muscle 0: end node, then two points; muscle 2: end node, one point."""
    rest_node = np.array([[0.0, 0.0, 0.6], [0.05, 0.0, 0.3]])
    pts = np.array([[0.0, 0.04, 0.55], [0.0, 0.03, 0.47], [0.05, -0.05, 0.05]])
    return Tendons([0, 2], [4, 7], [0, 2, 3], [1, 1, 2], pts, rest_node, nmuscle=3), pts, rest_node


def test_lengths_rates_and_pulls_are_the_polylines():
    td, pts, node = two_tendons()
    rng = np.random.default_rng(0)
    x_pts = pts + rng.normal(0, 0.005, pts.shape)
    x_node = node + rng.normal(0, 0.005, node.shape)
    v_pts, v_node = rng.normal(0, 0.1, pts.shape), rng.normal(0, 0.1, node.shape)
    lengths = td.lengths(x_node, x_pts)
    want0 = (np.linalg.norm(x_pts[0] - x_node[0]) + np.linalg.norm(x_pts[1] - x_pts[0]))
    np.testing.assert_allclose(lengths, [want0, np.linalg.norm(x_pts[2] - x_node[1])],
                               rtol=1e-14)
    np.testing.assert_allclose(td.rest_length, td.lengths(node, pts), rtol=0)
    excess, rate, (pull_node, pull_pts) = td.geometry(x_node, v_node, x_pts, v_pts)
    np.testing.assert_allclose(excess[[0, 2]], lengths - td.rest_length, rtol=1e-14)
    assert excess[1] == 0.0 and rate[1] == 0.0  # muscle 1 has no tendon
    # the rate and the pulls against central differences of the lengths
    e = 1e-6
    np.testing.assert_allclose(
        rate[[0, 2]], (td.lengths(x_node + e * v_node, x_pts + e * v_pts)
                       - td.lengths(x_node - e * v_node, x_pts - e * v_pts)) / (2 * e),
        rtol=1e-6)
    for i in range(len(pts)):
        for k in range(3):
            d = np.zeros_like(pts)
            d[i, k] = e
            g = (td.lengths(x_node, x_pts + d) - td.lengths(x_node, x_pts - d)) / (2 * e)
            assert -g[td.point_tendon[i]] == pytest.approx(pull_pts[i, k], rel=1e-6, abs=1e-9)
    for t in range(2):
        for k in range(3):
            d = np.zeros_like(node)
            d[t, k] = e
            g = (td.lengths(x_node + d, x_pts) - td.lengths(x_node - d, x_pts)) / (2 * e)
            assert -g[t] == pytest.approx(pull_node[t, k], rel=1e-6, abs=1e-9)
    f_node, f_pts = td.forces(np.array([100.0, 0.0, 50.0]), (pull_node, pull_pts))
    # the pulls of a tendon sum to zero over its points and its end node
    np.testing.assert_allclose(f_node[0] + f_pts[:2].sum(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(f_node[1] + f_pts[2], 0.0, atol=1e-12)


def test_moments_are_minus_dl_dtheta():
    """Turning the bodies a joint moves (body 1 here) by +-dtheta about its
    axis changes the tendon's length by -moments dtheta."""
    td, pts, node = two_tendons()
    point, axis = np.array([0.0, 0.0, 0.52]), np.array([-1.0, 0.0, 0.0])
    moved = np.array([False, True, False])
    _, _, (_, pull_pts) = td.geometry(node, node, pts, pts)
    arm = td.moments(pull_pts, pts, point, axis, moved)
    e = 1e-6
    lengths = []
    for s in (1, -1):
        q = pts.copy()
        on = moved[td.point_body]
        q[on] = point + (pts[on] - point) @ rotation_about(axis, s * e).T
        lengths.append(td.lengths(node, q))
    want = np.zeros(3)
    want[[0, 2]] = -(lengths[0] - lengths[1]) / (2 * e)
    np.testing.assert_allclose(arm, want, atol=1e-9)
    assert arm[0] < -0.02  # a quadriceps-like line in front of the knee: extension

