"""The tissue-model cache (hybrid.anatomy.cache): the same model as a build,
a damaged or stale entry built again, never trusted."""

import dataclasses

import numpy as np
import pytest

from hybrid.anatomy import cache
from hybrid.anatomy.sources import source
from hybrid.build import assemble
from hybrid.build.tissue import tissues
from hybrid.scene import load_scene
from hybrid.solvers import make_simulator


@pytest.fixture
def fresh(tmp_path, monkeypatch):
    """An empty cache directory of the test's own; counts the real builds."""
    monkeypatch.setenv("HYBRID_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("HYBRID_CACHE", raising=False)
    built = []
    original = type(source("myoleg")).tissues

    def counting(self, settings):
        built.append(settings)
        return original(self, settings)
    monkeypatch.setattr(type(source("myoleg")), "tissues", counting)
    return tmp_path / "cache", built


def entries(where):
    return sorted(where.glob("*.tissues"))


def test_a_cached_model_is_the_built_one_and_runs_the_same(fresh):
    where, built = fresh
    sc = load_scene("knee_flexion").with_overrides(duration=0.02)
    _, first = tissues(sc)
    assert len(built) == 1 and len(entries(where)) == 1
    _, second = tissues(sc)
    assert len(built) == 1  # read back, not built
    for name in ("vert_pos", "vert_bone", "vert_class", "cell_tissue", "cell_axis", "slice_z"):
        assert np.array_equal(getattr(first, name), getattr(second, name)), name
    runs = []
    for _ in range(2):  # the second run's model from the cache
        sim = make_simulator(sc)
        for _ in range(20):
            sim.step()
        runs.append(sim.state.vert_pos.copy())
    assert np.array_equal(runs[0], runs[1]) and len(built) == 1


@pytest.mark.parametrize("damage", ["truncated", "flipped byte", "garbage", "other key"])
def test_a_damaged_entry_is_built_again_and_replaced(fresh, damage):
    where, built = fresh
    sc = load_scene("knee_flexion")
    tissues(sc)
    entry, = entries(where)
    blob = entry.read_bytes()
    if damage == "truncated":
        entry.write_bytes(blob[: len(blob) // 2])
    elif damage == "flipped byte":
        entry.write_bytes(blob[:-10] + bytes([blob[-10] ^ 0xFF]) + blob[-9:])
    elif damage == "garbage":
        entry.write_bytes(b"not a cache entry")
    else:  # a whole entry, but of another model
        entry.write_bytes(blob.replace(entry.stem.encode(), b"0" * 64, 1))
    _, model = tissues(sc)
    assert len(built) == 2 and model.vert_pos.shape[1] == 3
    assert entry.read_bytes() == blob  # replaced by a good one


def test_other_settings_or_files_are_other_entries(fresh, tmp_path):
    where, built = fresh
    sc = load_scene("knee_flexion")
    tissues(sc)
    coarse = dataclasses.replace(sc, anatomy=dataclasses.replace(
        sc.anatomy, slice_step=sc.anatomy.slice_step + 1))
    tissues(coarse)
    assert len(built) == 2 and len(entries(where)) == 2
    paths = source("myoleg").paths()
    copy = tmp_path / "table.json"
    copy.write_bytes(paths[1].read_bytes() + b" ")
    assert cache.key((paths[0], copy), "s") != cache.key(paths, "s")


def test_off_or_unwritable_builds_every_time(fresh, monkeypatch, tmp_path):
    where, built = fresh
    sc = load_scene("knee_flexion")
    monkeypatch.setenv("HYBRID_CACHE", "off")
    tissues(sc)
    tissues(sc)
    assert len(built) == 2 and not where.exists()
    monkeypatch.delenv("HYBRID_CACHE")
    blocked = tmp_path / "file"
    blocked.write_text("x")
    monkeypatch.setenv("HYBRID_CACHE_DIR", str(blocked / "sub"))  # under a file
    assert assemble(sc.with_overrides(duration=0.01)).cell.ncell > 0
    assert len(built) == 3
