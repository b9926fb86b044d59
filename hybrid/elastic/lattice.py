"""A synthetic limb-like lattice at the paper's scale, for benchmarks and demos.

A straight cylinder along ``z``: a ring of fat (12 sectors, 8-vertex cells)
around six muscles of 3- to 8-gons running the whole length and a seventh
5-gon over half of it. At ``scale = 1`` it has 45 slice gaps: 292 prisms and
540 fat cells, ~7,500 cell-vertex slots and ~2,700 unique vertices, the size of
the paper's Table 1. ``scale = s`` has ``45 s`` gaps over the same length.

Kinematic vertices: the muscle polygons of the first and last slice (origin
and insertion on bone) and the fat's inner ring at the first and last slice.
No vertex is shared between tissues here; :mod:`hybrid.anatomy` builds the
real, shared-vertex model from slice images.
"""

from __future__ import annotations

import numpy as np

from .model import CellModel, CellModelBuilder

MUSCLE_DENSITY = 1060.0  # kg/m^3 (REFERENCE_DATA: skeletal muscle 1.06 g/cm^3)
FAT_DENSITY = 920.0  # kg/m^3 (adipose tissue 0.92 g/cm^3)

#: muscle cell group id and fat cell group id in ``cell_group``.
GROUP_MUSCLE, GROUP_FAT = 1, 2


def _ring(center_xy, radius, n, z, phase=0.0):
    a = phase + 2 * np.pi * np.arange(n) / n
    return np.stack([center_xy[0] + radius * np.cos(a), center_xy[1] + radius * np.sin(a),
                     np.full(n, z)], axis=1)


def limb_lattice(scale: int = 1, length: float = 0.40, muscle_k: float = 2e3,
                 fat_k: float = 1e3, gravity=(0.0, 0.0, -9.81)) -> CellModel:
    """Build the lattice. ``muscle_k``/``fat_k`` in N/m; ``length`` in m."""
    if int(scale) < 1:
        raise ValueError("scale must be a positive integer")
    ngap = 45 * int(scale)
    zs = np.linspace(0.0, length, ngap + 1)
    b = CellModelBuilder(gravity=gravity)
    dz = length / ngap

    # fat: 12 rays, inner radius 0.055 m, outer 0.07 m
    nray = 12
    fat_ids = []
    for j, z in enumerate(zs):
        end = j in (0, ngap)
        inner = b.add_vertices(_ring((0, 0), 0.055, nray, z), kinematic=end)
        outer = b.add_vertices(_ring((0, 0), 0.070, nray, z))
        fat_ids.append((inner, outer))
    sector_area = 0.5 * (0.070**2 - 0.055**2) * np.sin(2 * np.pi / nray)
    fat_mass = FAT_DENSITY * sector_area * dz
    cells = []
    for j in range(ngap):
        (i0, o0), (i1, o1) = fat_ids[j], fat_ids[j + 1]
        for s in range(nray):
            t = (s + 1) % nray
            # bottom quad counter-clockwise seen from +z: inner s, outer s, outer t, inner t
            cells.append([i0[s], o0[s], o0[t], i0[t], i1[s], o1[s], o1[t], i1[t]])
    b.add_cells(np.array(cells), fat_k, fat_mass, GROUP_FAT)

    # muscles: orders 3..8 around the axis at radius 0.035 m, radius 0.012 m
    specs = [(n, 0, ngap) for n in range(3, 9)] + [(5, 0, ngap // 2)]
    for mi, (order, first, last) in enumerate(specs):
        ang = 2 * np.pi * mi / len(specs)
        rc = 0.035 if mi < 6 else 0.012
        centre = (rc * np.cos(ang), rc * np.sin(ang))
        rr = 0.011 if mi < 6 else 0.008
        area = 0.5 * order * rr**2 * np.sin(2 * np.pi / order)
        rings = [b.add_vertices(_ring(centre, rr, order, zs[j], phase=0.3 * mi),
                                kinematic=j in (first, last))
                 for j in range(first, last + 1)]
        prisms = np.array([np.concatenate([rings[j], rings[j + 1]])
                           for j in range(last - first)])
        b.add_cells(prisms, muscle_k, MUSCLE_DENSITY * area * dz, GROUP_MUSCLE)
    return b.finalize()
