"""Tendon paths (hybrid.muscles.tendons) against finite differences."""

import numpy as np
import pytest

from hybrid.elastic.geometry import cross_rows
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



def _wrapped_knee(rng):
    """A MuJoCo model of a hamstring-like tendon: a site on the thigh (the
    world), round a cylinder on the shank (a hinge at the origin, axis x) on
    the side of a side site, to a site on the shank; and the same as
    :class:`Tendons` (an end node where the thigh's site is, body 1 the
    shank)."""
    import mujoco
    radius = 0.032 + 0.003 * rng.random()
    centre = np.array([0.0, -0.002, -0.02]) + rng.normal(0, 0.001, 3)
    axis = np.array([1.0, 0.1 * rng.normal(), 0.1 * rng.normal()])
    axis /= np.linalg.norm(axis)
    side = np.array([0.0, -0.08, -0.02])
    top = np.array([0.02, -0.02, 0.35]) + rng.normal(0, 0.01, 3)
    bottom = np.array([-0.01, -0.031, -0.048]) + rng.normal(0, 0.002, 3)
    # a cylinder's local z is its axis: the quaternion turning z onto it
    z = np.array([0.0, 0.0, 1.0])
    half = (z + axis) / np.linalg.norm(z + axis)
    quat = np.concatenate([[z @ half], np.cross(z, half)])
    xml = f"""<mujoco><worldbody><site name="top" pos="{' '.join(map(str, top))}"/>
      <body name="shank"><joint name="knee" type="hinge" axis="-1 0 0" range="-0.5 2.5"/>
        <geom name="cyl" type="cylinder" size="{radius} 0.05" pos="{' '.join(map(str, centre))}"
              quat="{' '.join(map(str, quat))}" mass="1" contype="0" conaffinity="0"/>
        <site name="side" pos="{' '.join(map(str, side))}"/>
        <site name="bottom" pos="{' '.join(map(str, bottom))}"/></body></worldbody>
      <tendon><spatial name="t"><site site="top"/><geom geom="cyl" sidesite="side"/>
        <site site="bottom"/></spatial></tendon></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    td = Tendons([0], [0], [0, 1], [1], bottom[None], top[None], nmuscle=1,
                 wraps=[(0, 0, 1, centre, axis, radius, side)])
    return model, td, top


def test_cylinder_wraps_follow_mujocos_tendons():
    """Lengths and moment arms of a tendon round a cylinder equal MuJoCo's
    (``ten_length``, ``ten_moment``) over the whole range, wrapped or not;
    the rate and pulls equal the lengths' derivatives."""
    import mujoco
    rng = np.random.default_rng(3)
    point, axis = np.zeros(3), np.array([-1.0, 0.0, 0.0])
    wrapped = 0
    for trial in range(4):
        model, td, top = _wrapped_knee(rng)
        data = mujoco.MjData(model)
        for q in np.linspace(-0.4, 2.4, 15):
            data.qpos[0] = q
            mujoco.mj_forward(model, data)
            rot = rotation_about(axis, q)
            pts = td.point_rest @ rot.T
            length = td.lengths(top[None], pts)[0]
            assert length == pytest.approx(data.ten_length[0], abs=1e-9)
            _, _, (_, pull_pts) = td.geometry(top[None], np.zeros((1, 3)), pts,
                                              np.zeros_like(pts))
            arm = td.moments(pull_pts, pts, point, axis, np.array([False, True]))[0]
            assert arm == pytest.approx(-np.asarray(data.ten_J).reshape(-1)[0], abs=1e-9)
            wrapped += int(data.ten_wrapnum[0] == 4)
            # the rate and the pulls against central differences
            e = 1e-6
            v_pts = cross_rows(np.broadcast_to(axis, pts.shape), pts)  # turning at 1 rad/s
            _, rate, (pull_node, _) = td.geometry(top[None], np.zeros((1, 3)), pts, v_pts)
            want = (td.lengths(top[None], pts + e * v_pts)
                    - td.lengths(top[None], pts - e * v_pts)) / (2 * e)
            assert rate[0] == pytest.approx(want[0], abs=1e-7)
            for k in range(3):
                d = np.zeros((1, 3))
                d[0, k] = e
                g = (td.lengths(top[None] + d, pts) - td.lengths(top[None] - d, pts)) / (2 * e)
                assert -g[0] == pytest.approx(pull_node[0, k], abs=1e-6)
            f_node, f_pts = td.forces(np.array([100.0]), (pull_node, pull_pts))
            np.testing.assert_allclose(f_node[0] + f_pts.sum(axis=0), 0.0, atol=1e-10)
    assert 10 < wrapped < 4 * 15  # both wrapped and straight configurations were met


def test_a_side_point_inside_the_cylinder_is_refused():
    with pytest.raises(ValueError, match="side point lies inside"):
        Tendons([0], [0], [0, 1], [1], np.zeros((1, 3)), np.ones((1, 3)), nmuscle=1,
                wraps=[(0, 0, 1, np.zeros(3), [1.0, 0, 0], 0.05, [0.0, 0.01, 0.0])])


@pytest.mark.parametrize("backend", ["numpy"] + (["numba"] if __import__(
    "hybrid.elastic.kernels", fromlist=["available"]).available() else []))
def test_moving_points_follow_their_motion(backend):
    """A coupled motion tabulated every 10 deg (a turn about an axis through
    a point): between the samples the points sit where the turn puts them
    (cubic: < 2e-5 m at 0.1 m), their rates are the positions' derivatives,
    beyond the samples they hold the end pose; a motion on a joint the scene
    does not move leaves them at rest; the generalized force is the loads'
    work along their rates."""
    from hybrid.muscles.motions import MovingPoints
    centre, axis = np.array([0.0, 0.02, 0.5]), np.array([0.0, 0.0, 1.0])
    degs = np.arange(-30.0, 61.0, 10.0)

    def turn(q):
        r = rotation_about(axis, q)
        return np.concatenate([r.ravel(), centre - r @ centre])

    motions = [(1, 0, np.radians(degs), np.array([turn(q) for q in np.radians(degs)])),
               (1, -1, np.radians(degs), np.array([turn(q) for q in np.radians(degs)]))]
    rest = np.array([[0.1, 0.0, 0.45], [0.0, -0.08, 0.55], [0.05, 0.05, 0.5], [0.1, 0.0, 0.45]])
    origin = np.tile([0.0, 0.0, 0.52], (4, 1))
    mp = MovingPoints(motions, [0, -1, 0, 1], rest, origin, backend)
    assert list(mp.index) == [0, 2, 3] and list(mp.joint) == [0, 0, -1]
    ref = MovingPoints(motions, [0, -1, 0, 1], rest, origin, "numpy")
    for deg in (-40.0, -30.0, -0.1, 0.0, 33.3, 60.0, 80.0):  # the backends alike
        for a, b in zip(mp.local(np.radians([deg])), ref.local(np.radians([deg]))):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)
    moving = rest[mp.index]
    for deg in (-23.0, 4.0, 17.3, 48.8):
        q = np.radians(deg)
        local, rate = mp.local(np.array([q]))
        want = (moving - centre) @ rotation_about(axis, q).T + centre - origin[:3]
        np.testing.assert_allclose(local[:2], want[:2], atol=2e-5)
        np.testing.assert_allclose(local[2], moving[2] - origin[3], atol=1e-12)  # not moved
        e = 1e-6
        fd = (mp.local(np.array([q + e]))[0] - mp.local(np.array([q - e]))[0]) / (2 * e)
        np.testing.assert_allclose(rate, fd, atol=1e-8)
        assert np.abs(rate[:2]).max() > 0.01 and not rate[2].any()
    local, rate = mp.local(np.radians([75.0]))  # beyond the samples: the end pose held
    np.testing.assert_allclose(local, mp.local(np.radians([60.0]))[0], atol=1e-12)
    assert not rate.any()
    load = np.array([[1.0, 2.0, 0.5], [-3.0, 0.0, 1.0], [5.0, 5.0, 5.0]])
    along = np.array([[0.01, 0.02, 0.0], [0.0, -0.01, 0.03], [1.0, 1.0, 1.0]])
    np.testing.assert_allclose(mp.joint_torques(load, along, 2),
                               [0.01 + 0.04 + 0.03, 0.0], rtol=1e-14)


def test_first_segments_end_where_the_path_leaves_the_end_node():
    """A tendon's first straight segment (the implicit step's lateral anchor)
    points the way the path pulls its end node, and ends at the first via
    point where the path goes straight past the cylinder, at the tangent
    point on the cylinder where it wraps (an affine combination of the
    cylinder's four points)."""
    rng = np.random.default_rng(5)
    axis = np.array([-1.0, 0.0, 0.0])
    seen = set()
    for _ in range(3):
        _, td, top = _wrapped_knee(rng)
        for q in np.linspace(-0.4, 2.4, 15):
            pts = td.point_rest @ rotation_about(axis, q).T
            u, length, index, weight = td.first_segments(top[None], pts)
            # the implicit step's anchor from the path's own cylinders: the same segment
            wraps = td.geometry(top[None], np.zeros((1, 3)), pts, np.zeros_like(pts),
                                anchors=True)[3]
            k, v, pvel = np.zeros((2, 3, 3)), np.zeros((2, 3)), rng.normal(size=pts.shape)
            idx, w = td.anchors([0], top[None], pts, pvel, wraps, k, v, [1])
            np.testing.assert_array_equal(idx, index)
            np.testing.assert_array_equal(w, weight)
            np.testing.assert_allclose(k[1], (np.eye(3) - np.outer(u[0], u[0])) / length[0],
                                       rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(v[1], weight[0] @ pvel[index[0]], atol=1e-12)
            assert not k[0].any() and not v[0].any()  # only the rows named
            (pull_node, _) = td.pulls(top[None], pts)
            np.testing.assert_allclose(u[0], pull_node[0], atol=1e-12)
            anchor = top + length[0] * u[0]
            np.testing.assert_allclose(anchor, weight[0] @ pts[index[0]], atol=1e-12)
            assert weight[0].sum() == pytest.approx(1.0)
            frames = pts[1:].reshape(4, 3)
            c, a = frames[0], (frames[1] - frames[0]) / np.linalg.norm(frames[1] - frames[0])
            off_axis = np.linalg.norm(np.cross(anchor - c, a))
            radius = np.linalg.norm(frames[2] - c)
            if index[0, 0] == 0:  # straight past it: to the via point
                np.testing.assert_allclose(anchor, pts[0], atol=1e-12)
                seen.add("straight")
            else:  # round it: on its surface, the segment tangent there
                assert off_axis == pytest.approx(radius, rel=1e-9)
                radial = anchor - c - ((anchor - c) @ a) * a
                assert abs(radial @ u[0]) < 1e-9 * radius
                seen.add("wrapped")
    assert seen == {"straight", "wrapped"}


@pytest.mark.skipif(not __import__("hybrid.elastic.kernels", fromlist=["available"]).available(),
                    reason="needs numba")
def test_compiled_paths_are_the_numpy_paths_on_the_knee():
    """The numba passes over the segments and cylinders (:func:`tendon_paths`,
    :func:`first_anchors`, :func:`lateral_reaction`) give the numpy
    reference's lengths, rates, pulls, cylinders, anchors and the anchors'
    lateral reactions to round-off on the knee scene's 25 tendons as the
    knee flexes (cylinders wrapped and not)."""
    from hybrid.coupling import HybridSimulator
    from hybrid.scene import load_scene
    sim = HybridSimulator.from_scene(load_scene("knee_flexion"))
    m = sim.sm.muscles
    td, ring = m.tendons, m.tendon_ring
    rng = np.random.default_rng(3)
    wrapped = []
    for i in range(300):
        sim.step()
        if i % 50:
            continue
        x, xv, _ = sim.tendon_points()
        node = ring @ sim.state.vert_pos
        nvel = ring @ sim.state.vert_vel + rng.normal(0, 0.5, (len(td), 3))
        xv = xv + rng.normal(0, 0.5, xv.shape)
        out = {}
        on = m._anchored
        rows = td.end_node[on]
        scale = rng.uniform(0.1, 2.0, len(on))
        for backend in ("numpy", "numba"):
            td.backend = backend
            geo = td.geometry(node, nvel, x, xv, anchors=True)
            wrapped.append(td._paths(node, x)[4][0])
            k, v = np.zeros((len(m.fibres.node_mass), 3, 3)), np.zeros((len(m.fibres.node_mass), 3))
            index, weight = td.anchors(on, node, x, xv, geo[3], k, v, rows)
            loads = np.zeros_like(x)
            td.lateral_loads(m._anchor_ring, sim.state.vert_vel, scale, k, v, rows, index,
                             weight, loads)
            out[backend] = geo + (k, v, index, weight, loads)
        a, b = out["numpy"], out["numba"]
        assert len(on)
        for p, q in [(a[0], b[0]), (a[1], b[1]), *zip(a[2], b[2]), *zip(a[3], b[3]), *zip(
                a[4:], b[4:])]:
            np.testing.assert_allclose(p, q, rtol=0, atol=1e-12)
    wrapped = np.array(wrapped)
    assert td.nwrap >= 4 and wrapped.any() and (~wrapped).any()
