"""The builder validates cells and masses, and the rest-shape tools keep volume."""

import numpy as np
import pytest

from conftest import column_model, prism_points, tet_points
from hybrid.elastic import CellModelBuilder, CellScaler, axial_scale, make_control
from hybrid.elastic.geometry import signed_volumes


def build(points, cell, k=1.0, mass=1.0, vmass=0.0, kinematic=False):
    b = CellModelBuilder()
    b.add_vertices(points, mass=vmass, kinematic=kinematic)
    b.add_cell(cell, k, mass)
    return b.finalize()


def test_volumes_and_masses_of_simple_cells():
    cube = prism_points(4, radius=np.sqrt(0.5), height=1.0, phase=np.pi / 4)
    m = build(cube, range(8), mass=8.0)
    assert m.cell_volume[0] == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(m.vert_mass, 1.0)  # 8 kg over 8 slots
    t = build(tet_points(1.0), range(4))
    assert t.cell_volume[0] == pytest.approx(1.0 / (6.0 * np.sqrt(2.0)), rel=1e-12)


def test_shared_vertex_mass_is_sum_of_slots():
    m = column_model(ncell=2, n_gon=3, cell_mass=0.6)
    # middle ring belongs to 2 cells: 2 * 0.6 / 6 each; the top ring to one cell
    np.testing.assert_allclose(m.vert_mass[3:6], 0.2)
    np.testing.assert_allclose(m.vert_mass[6:9], 0.1)
    assert m.total_mass() == pytest.approx(1.2)


@pytest.mark.parametrize("cell, message", [
    ([3, 2, 1, 0, 7, 6, 5, 4], "inverted"),  # bottom listed clockwise
    ([0, 1, 2, 3, 4, 5, 6, 6], "repeated"),
    ([0, 1, 2, 3, 4], "4 vertices"),
    ([0, 1, 2, 3, 4, 5, 6, 9], "out of range"),
])
def test_bad_topology_is_rejected(cell, message):
    with pytest.raises(ValueError, match=message):
        build(prism_points(4), cell)


def test_flat_and_degenerate_cells_are_rejected():
    flat = prism_points(4, height=0.0)
    with pytest.raises(ValueError, match="cell 0.*flat or zero volume"):
        build(flat, range(8))
    with pytest.raises(ValueError, match="coincide"):
        build(np.zeros((4, 3)), range(4))


@pytest.mark.parametrize("k", [0.0, -1.0, np.inf, np.nan])
def test_bad_stiffness_is_rejected(k):
    with pytest.raises(ValueError, match="cell 0: stiffness"):
        build(prism_points(4), range(8), k=k)


def test_massless_free_vertex_is_rejected():
    with pytest.raises(ValueError, match="zero mass"):
        build(prism_points(4), range(8), mass=0.0)
    # fine when the massless vertices are kinematic
    m = build(prism_points(4), range(8), mass=0.0, kinematic=True)
    assert m.nkin == 8


def test_axial_scale_is_eq4_and_keeps_volume(rng):
    m = column_model(ncell=1, n_gon=6)
    axis = np.tile([0.0, 0.0, 1.0], (m.nslot, 1))
    for c in (0.5, 0.9, 0.998, 1.3):
        new = axial_scale(m.slot_rest, axis, c)
        np.testing.assert_allclose(new[:, 2], c * m.slot_rest[:, 2], atol=1e-15)
        np.testing.assert_allclose(new[:, :2], np.sqrt(1 / c) * m.slot_rest[:, :2], atol=1e-15)
        vol = signed_volumes(new, m.tri_vert, m.tri_cell, 1)
        assert vol[0] == pytest.approx(m.cell_volume[0], rel=1e-12)
    # an oblique axis keeps volume too
    tilt = np.tile(rng.standard_normal(3), (m.nslot, 1))
    tilt /= np.linalg.norm(tilt, axis=1, keepdims=True)
    vol = signed_volumes(axial_scale(m.slot_rest, tilt, 0.7), m.tri_vert, m.tri_cell, 1)
    assert vol[0] == pytest.approx(m.cell_volume[0], rel=1e-12)
    with pytest.raises(ValueError):
        axial_scale(m.slot_rest, axis, 0.0)


def test_cell_scaler_writes_control_from_original_rest():
    m = column_model(ncell=3, n_gon=4)
    ctrl = make_control(m)
    scaler = CellScaler(m, [1], [[0, 0, 2.0]])
    v0 = ctrl.rest_version
    scaler.apply(ctrl, 0.9)
    scaler.apply(ctrl, 0.8)  # not compounded: total factor 0.8
    s = slice(m.cell_adr[1], m.cell_adr[1] + 8)
    np.testing.assert_allclose(ctrl.slot_rest[s, 2], 0.8 * m.slot_rest[s, 2])
    np.testing.assert_array_equal(ctrl.slot_rest[:8], m.slot_rest[:8])
    assert ctrl.rest_version == v0 + 2


def test_cell_scaler_skips_a_write_that_changes_nothing():
    m = column_model(ncell=2, n_gon=4)
    ctrl = make_control(m)
    scaler = CellScaler(m, [1], [[0, 0, 1.0]])
    scaler.apply(ctrl, 0.7)
    v = ctrl.rest_version
    scaler.apply(ctrl, 0.7)  # held at the same factor: nothing to do
    assert ctrl.rest_version == v
    ctrl.slot_rest[:] = m.slot_rest  # someone else wrote (and says so)
    ctrl.rest_changed()
    scaler.apply(ctrl, 0.7)
    assert ctrl.rest_version == v + 2
    s = slice(m.cell_adr[1], m.cell_adr[1] + 8)
    np.testing.assert_allclose(ctrl.slot_rest[s], axial_scale(m.slot_rest[s], [[0, 0, 1.0]] * 8,
                                                              0.7))
    other = make_control(m)  # another control gets its own write
    scaler.apply(other, 0.7)
    np.testing.assert_array_equal(other.slot_rest, ctrl.slot_rest)
