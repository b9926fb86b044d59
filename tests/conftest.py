"""Shared test helpers: small cells built by hand."""

import os
import tempfile

import numpy as np
import pytest

# the tests' tissue-model cache: their own, never the user's (hybrid.anatomy.cache)
os.environ.setdefault("HYBRID_CACHE_DIR", tempfile.mkdtemp(prefix="hybrid-test-cache-"))

from hybrid.elastic import CellModelBuilder


def prism_points(n: int, radius: float = 0.01, height: float = 0.01, phase: float = 0.0):
    """``(2 n, 3)`` vertices of a regular n-gon prism (bottom CCW seen from +z)."""
    a = phase + 2 * np.pi * np.arange(n) / n
    ring = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros(n)], axis=1)
    top = ring + [0.0, 0.0, height]
    return np.concatenate([ring, top])


def tet_points(edge: float = 0.01):
    """Regular tetrahedron, positively oriented, apex (vertex 3) on +z."""
    base = prism_points(3, radius=edge / np.sqrt(3))[:3]
    apex = np.array([[0.0, 0.0, edge * np.sqrt(2.0 / 3.0)]])
    return np.concatenate([base, apex])


def single_cell_model(points, k=100.0, mass=0.01, kinematic=False, gravity=(0, 0, 0)):
    b = CellModelBuilder(gravity=gravity)
    v = b.add_vertices(points, kinematic=kinematic)
    b.add_cell(v, k, mass)
    return b.finalize()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def column_model(ncell=4, n_gon=4, k=50.0, cell_mass=0.01, gravity=(0, 0, 0),
                 fixed_bottom=True, radius=0.01, height=0.01):
    """A stack of ``ncell`` n-gon prisms along +z sharing faces; bottom ring kinematic."""
    b = CellModelBuilder(gravity=gravity)
    a = 2 * np.pi * np.arange(n_gon) / n_gon
    rings = []
    for j in range(ncell + 1):
        pts = np.stack([radius * np.cos(a), radius * np.sin(a), np.full(n_gon, j * height)], 1)
        rings.append(b.add_vertices(pts, kinematic=fixed_bottom and j == 0))
    for j in range(ncell):
        b.add_cell(np.concatenate([rings[j], rings[j + 1]]), k, cell_mass)
    return b.finalize()


def short_run(tmp_path_factory, scene: str, duration: float, stem: str | None = None):
    """A results file (``STEM.h5``, default the scene's name) of the first
    ``duration`` s of a shipped scene."""
    from hybrid.run import run_scene
    from hybrid.scene import load_scene
    path = tmp_path_factory.mktemp("run") / f"{stem or scene}.h5"
    run_scene(load_scene(scene).with_overrides(duration=duration), out=path, progress=False)
    return path
