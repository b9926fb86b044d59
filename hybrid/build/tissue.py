"""The cells a scene simulates: the anatomy's tissue model, the muscles and
fat chosen, their materials (stiffness, density, volume penalty), and which
vertices ride on which bone."""

from __future__ import annotations

import numpy as np

from ..anatomy import BuildSettings, TissueModel, source
from ..anatomy import cache
from ..anatomy import tissue as T
from ..scene import Scene
from .muscles import SPECIFIC_TENSION


def tissues(scene: Scene):
    """``(anatomy source, tissue model)`` of a scene (:mod:`hybrid.anatomy.sources`;
    the model from the cache where it has it, :mod:`hybrid.anatomy.cache`)."""
    a = scene.anatomy
    src = source(a.source)
    settings = BuildSettings(slice_step=a.slice_step, fat_rays=a.fat_rays,
                             merge_distance=a.merge_distance)
    return src, cache.tissues(src, settings)


def choose(selection, every_word: str, every: list, scene: Scene, what: str) -> list:
    """A muscle selection: ``every_word`` (all of ``every``), "none", or names."""
    if selection == every_word:
        return list(every)
    if selection == "none":
        return []
    unknown = [m for m in selection if m not in every]
    if unknown:
        raise ValueError(f"scene {scene.name!r}: {what} {unknown}; the choice is "
                         f"{', '.join(every) or 'none'}")
    return list(selection)


def select_cells(tm: TissueModel, scene: Scene) -> np.ndarray:
    a = scene.anatomy
    chosen = choose(a.muscles, "all", [m.name for m in tm.table.muscles], scene,
                     "[anatomy] muscles: unknown muscle(s)")
    cells = [tm.tissue_cells(m) for m in chosen]
    if a.fat:
        if tm.table.fat is None:
            raise ValueError(f"scene {scene.name!r}: [anatomy] fat = true, but the anatomy has "
                             f"no fat; set fat = false")
        cells.append(tm.kind_cells("fat"))
    if not cells:
        raise ValueError(f"scene {scene.name!r}: [anatomy] muscles and fat select neither "
                         f"muscles nor fat: nothing to simulate")
    return np.sort(np.concatenate(cells)), chosen


def cell_heights(tm: TissueModel, cells) -> np.ndarray:
    h = np.empty(len(cells))
    for i, c in enumerate(cells):
        v = tm.vert_pos[tm.cell_verts[c]]
        n = len(v) // 2
        h[i] = np.linalg.norm(v[n:].mean(0) - v[:n].mean(0))
    return h


def materials(tm, scene, cells, chosen, active):
    """Per-cell stiffness (N/m) and density (kg/m^3) or node mass; info for the record."""
    mat = scene.materials
    kinds = np.array([tm.table.tissues[i].kind for i in tm.cell_tissue[cells]])
    names = np.array([tm.table.tissues[i].name for i in tm.cell_tissue[cells]])
    n = np.array([len(tm.cell_verts[c]) for c in cells])
    vol = tm.cell_volumes()[cells]
    info = {}
    if mat.preset == "paper":
        k = np.where(kinds == "fat", mat.paper_fat_k, mat.paper_muscle_k)
        mass = mat.paper_node_mass * n
        return k, mass / vol, np.zeros(len(cells)), info
    h = cell_heights(tm, cells)
    is_active = np.isin(names, active)
    e_active = mat.active_modulus_pa
    if mat.muscle_model == "hill":  # the fibre force is not in the cells
        e_active = mat.passive_modulus_pa
    elif e_active == "calibrate" and len(active):
        f = scene.activation.floor
        total_f, total_a = 0.0, 0.0
        for m in active:
            sel = names == m
            area = vol[sel].sum() / h[sel].sum()  # mean cross-section, m^2
            total_a += area
            t = tm.table.get(m)  # eq. (4) is calibrated on PCSA x specific tension
            total_f += SPECIFIC_TENSION * (t.pcsa if t.pcsa else area)
        e_active = total_f / (total_a * (1.0 - f)) if f < 1 else mat.passive_modulus_pa
        info["max_isometric_force_n"] = total_f
    elif e_active == "calibrate":
        e_active = mat.passive_modulus_pa
    info["active_modulus_pa"] = float(e_active)
    modulus = np.where(kinds == "fat", mat.fat_modulus_pa,
                       np.where(is_active, e_active, mat.passive_modulus_pa))
    # a prism's end face holds n/2 vertices: k = 2 E A / ((n/2) h) with A = V / h
    k = 4.0 * modulus * vol / (n * h**2)
    rho = np.where(kinds == "fat", mat.fat_density, mat.muscle_density)
    ratio = np.where(kinds == "muscle", mat.muscle_volume_ratio, mat.fat_volume_ratio)
    kvol = np.where(ratio > 0, ratio * k / grad_norm2(tm, cells), 0.0)
    return k, rho, kvol, info


def grad_norm2(tm: TissueModel, cells) -> np.ndarray:
    """``(len(cells),)`` ``sum_i |dV/dx_i|^2`` of each cell at rest, m^4 (the
    cells of one size at once: the same sums in the same order as cell by
    cell)."""
    from ..elastic.geometry import local_boundary_triangles
    out = np.empty(len(cells))
    sizes = np.array([len(tm.cell_verts[c]) for c in cells], np.int64)
    for n in np.unique(sizes):  # a few cell sizes
        rows = np.flatnonzero(sizes == n)
        p = tm.vert_pos[np.array([tm.cell_verts[cells[i]] for i in rows])]  # (m, n, 3)
        tri = local_boundary_triangles(int(n))
        a, b, cc = p[:, tri[:, 0]], p[:, tri[:, 1]], p[:, tri[:, 2]]
        g = np.zeros_like(p)
        np.add.at(g, (slice(None), tri[:, 0]), np.cross(b, cc))
        np.add.at(g, (slice(None), tri[:, 1]), np.cross(cc, a))
        np.add.at(g, (slice(None), tri[:, 2]), np.cross(a, b))
        ones3, ones_n = np.ones(3), np.ones(int(n))
        for k, i in enumerate(rows):  # the reduction as it was, cell by cell
            out[i] = float((g[k] / 6.0) ** 2 @ ones3 @ ones_n)
    return out


def fat_on_bones(tm: TissueModel, vert_bone: np.ndarray) -> np.ndarray:
    """Every inner (non-skin) fat vertex rides on the nearest bone of its slice."""
    out = vert_bone.copy()
    fat_verts = np.unique(np.concatenate([tm.cell_verts[c] for c in tm.kind_cells("fat")]))
    inner = fat_verts[(tm.vert_class[fat_verts] & T.SKIN) == 0]
    bones = [b.name for b in tm.table.bones]
    for v in inner[out[inner] < 0]:  # build time only
        s = int(np.argmin(np.abs(tm.slice_z - tm.vert_pos[v, 2])))
        best, dist = -1, np.inf
        for bi, b in enumerate(bones):
            poly = tm.slice_polygons[s].get(b)
            if poly is not None:
                d = np.linalg.norm(poly.mean(0) - tm.vert_pos[v, :2])
                if d < dist:
                    best, dist = bi, d
        out[v] = best
    return out


def release_near_joint(tm: TissueModel, vert_bone: np.ndarray, z_joint: float,
                        band: float) -> np.ndarray:
    """Vertices shared with a bone within ``band`` (m) of the hinge's level stop
    riding on it (muscle origins and insertions keep riding).

    A cell that crosses the joint line with vertices tied to the bones on both
    sides would brace the joint like a splint: the paper's own artifact
    ("inner fat and some muscle points are tied rigidly to bone", the skin
    sinking behind the knee). Releasing them lets the tissue over the joint
    slide and fold.
    """
    out = vert_bone.copy()
    near = np.abs(tm.vert_pos[:, 2] - z_joint) < band
    keep = (tm.vert_class & T.MUSCLE_END) > 0
    out[near & ~keep] = -1
    return out


