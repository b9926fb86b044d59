"""From a label volume to tissue cells (paper section 2.2).

Per sampled slice (every ``slice_step``-th):

1. each bone and muscle region is polygonized by rays from its centre
   (:mod:`hybrid.anatomy.polygon`); the ray angles are fixed per tissue, so
   vertex j of one slice corresponds to vertex j of the next;
2. the fat ring is polygonized by rays from the centre of the slice's bone
   region: a skin vertex and an inner vertex per ray;
3. vertices of *different* tissues closer than ``merge_distance`` merge into
   one at their centroid (greedily, closest pairs first; a merged vertex never
   holds two vertices of one tissue, bones never merge with each other, and a
   muscle merges only with its own origin and insertion bones: one passing
   another bone slides past it, as the hamstrings pass the femur).

Cells: one prism per muscle per pair of adjacent sampled slices, one 8-vertex
cell per fat sector per pair. Vertices riding on a bone: those merged with a
bone vertex, and each muscle's end polygons (upper end on the origin bone,
lower end on the insertion bone).

The per-slice work loops over tissues in Python: this is model building, not a
time step. Each polygonization is vectorized over its rays.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from ..progress import each
from ..rules import Maybe, Number, rules_of
from ..rules import field as _f
from .mesh import Mesh
from .polygon import PolygonError, polygon, ring
from .table import MAX_RAYS, TissueTable
from .tissue import (
    FAT_FREE, FAT_SHARED_BONE, FAT_SHARED_MUSCLE, MUSCLE_END, MUSCLE_SHARED_BONE,
    MUSCLE_SHARED_FAT, MUSCLE_SHARED_MUSCLE, SKIN, TissueModel,
)
from .volume import LabelVolume, check_against_table

DEFAULT_MUSCLE_ORDER = 6
DEFAULT_BONE_ORDER = 12
DEFAULT_FAT_RAYS = 12


@dataclasses.dataclass(frozen=True)
class BuildSettings:
    """Resolution and merging settings.

    Attributes:
        slice_step: use every k-th slice (the paper: ~25 mm apart, k = 5 on the
            phantom's 5 mm slices).
        fat_rays: rays of the fat ring (None: the table's order or 12).
        muscle_order: override every muscle's polygon order (None: the table's).
        merge_distance: vertices of different tissues closer than this merge, m.
    """

    slice_step: int = _f(5, Number(1, 50, integer=True))
    fat_rays: int | None = _f(None, Maybe(Number(3, MAX_RAYS, integer=True)))
    muscle_order: int | None = _f(None, Maybe(Number(3, 8, integer=True)))
    merge_distance: float = _f(0.006, Number(0.0, 0.05, unit="m"))

    def __post_init__(self):
        for name, rule in rules_of(BuildSettings).items():
            object.__setattr__(self, name, rule.check(getattr(self, name), name))


def _order_from_shape(mask: np.ndarray) -> int:
    """3-8 from the region's elongation: round regions get more vertices."""
    rows, cols = np.nonzero(mask)
    if len(rows) < 5:
        return 4
    ev = np.linalg.eigvalsh(np.cov(np.stack([cols, rows])))
    aspect = np.sqrt(max(ev[1], 1e-12) / max(ev[0], 1e-12))
    return int(np.clip(round(8 - 2 * (aspect - 1)), 4, 8))


def clean_region(mask: np.ndarray) -> np.ndarray:
    """Segmentation clean-up before ray casting: a 3x3 binary opening removes
    one-pixel spurs and bridges, then the largest connected piece is kept.
    A region too thin to survive the opening is used as it is."""
    opened = ndimage.binary_opening(mask)
    if not opened.any():
        opened = mask
    lab, n = ndimage.label(opened)
    if n > 1:
        sizes = np.bincount(lab.ravel())[1:]
        opened = lab == (1 + int(np.argmax(sizes)))
    return opened


def region_centre(mask: np.ndarray) -> tuple[float, float]:
    """The region's centroid ``(col, row)``, or, where the centroid falls outside
    the region (a crescent), the interior point farthest from its boundary."""
    rows, cols = np.nonzero(mask)
    c = (cols.mean(), rows.mean())
    if mask[int(round(c[1])), int(round(c[0]))]:
        return c
    dist = ndimage.distance_transform_edt(mask)
    r, q = np.unravel_index(np.argmax(dist), dist.shape)
    return (float(q), float(r))


def _check_contiguous(volume: LabelVolume, table: TissueTable) -> dict:
    """Slices where each tissue appears; muscles must appear in one unbroken run."""
    present = {}
    for t in table.tissues:
        ks = np.flatnonzero((volume.labels == t.label).any(axis=(1, 2)))
        if t.kind == "muscle" and len(ks) and ks[-1] - ks[0] + 1 != len(ks):
            gaps = np.setdiff1d(np.arange(ks[0], ks[-1] + 1), ks)
            raise ValueError(f"muscle {t.name!r} is missing from slices {gaps[:5].tolist()} "
                             f"between its first slice {ks[0]} and last {ks[-1]}: a muscle must "
                             f"appear in contiguous slices; fix the segmentation")
        present[t.name] = set(ks.tolist())
    return present


def build_tissues(volume: LabelVolume, table: TissueTable,
                  settings: BuildSettings = BuildSettings(), progress: bool = False) -> TissueModel:
    """Polygonize, make cells, merge shared vertices, classify. See the module doc.
    ``progress``: a bar over the sampled slices on a terminal."""
    check_against_table(volume, table)
    present = _check_contiguous(volume, table)
    ks = np.arange(0, volume.nslice, settings.slice_step)
    names = [t.name for t in table.tissues]
    tissue_index = {n: i for i, n in enumerate(names)}
    bones = table.bones
    bone_index = {b.name: i for i, b in enumerate(bones)}
    fat = table.fat
    fat_label = fat.label if fat else None
    fat_rays = settings.fat_rays or (fat.order if fat and fat.order else DEFAULT_FAT_RAYS)
    bone_labels = np.array([b.label for b in bones])
    for m in table.muscles:
        sampled = [k for k in ks if k in present[m.name]]
        if len(sampled) < 2:
            raise ValueError(f"muscle {m.name!r} appears in fewer than 2 of the sampled slices "
                             f"(every {settings.slice_step}th); use a smaller slice_step "
                             f"(--slice-step)")
    orders = {}
    # per-slice vertex records: (tissue index, role, j, x, y); role: 0 polygon,
    # 1 fat inner, 2 fat outer (skin)
    slices = []
    px = volume.spacing[[2, 1]]
    for k in each(ks, "slices", "slice", progress):
        sl = volume.labels[k]
        z = float(volume.slice_z(k))
        recs = []
        polys = {}
        bone_mask = np.isin(sl, bone_labels)
        has_fat = fat_label is not None and np.any(sl == fat_label)
        if has_fat and not bone_mask.any():
            raise ValueError(f"slice {k} (z = {z:.3f} m) has fat but no bone: the fat ring's "
                             f"rays start at the bone centre; label the bone in that slice or "
                             f"leave the slice out")
        for t in table.tissues:
            if t.kind == "fat" or k not in present[t.name]:
                continue
            mask = clean_region(sl == t.label)
            centre = region_centre(mask)
            if t.kind == "muscle":
                n = settings.muscle_order or t.order or orders.get(t.name) or _order_from_shape(mask)
            else:
                n = t.order or DEFAULT_BONE_ORDER
            orders.setdefault(t.name, n)
            n = orders[t.name]
            try:
                p = polygon(mask, centre, n, name=f"{t.kind} {t.name!r}, slice {k}")
            except PolygonError as e:
                raise PolygonError(str(e)) from None
            xy = volume.pixel_to_xy(p)
            polys[t.name] = xy
            ti = tissue_index[t.name]
            recs += [(ti, 0, j, x, y) for j, (x, y) in enumerate(xy)]
        if has_fat:
            rows, cols = np.nonzero(bone_mask)
            inner_mask = (sl != 0) & (sl != fat_label)
            inner, outer = ring(inner_mask, sl != 0, (cols.mean(), rows.mean()), fat_rays,
                                name=f"fat, slice {k}")
            ti = tissue_index[fat.name]
            recs += [(ti, 1, j, x, y) for j, (x, y) in enumerate(volume.pixel_to_xy(inner))]
            recs += [(ti, 2, j, x, y) for j, (x, y) in enumerate(volume.pixel_to_xy(outer))]
        slices.append((k, z, recs, polys))
    del px
    return _assemble(table, slices, settings, tissue_index, bone_index)


def _merge_slice(recs, kinds, distance, attach=None):
    """Clusters of record indices (greedy, closest first, one vertex per tissue).

    ``attach``: tissue index -> set of bone tissue indices a muscle may merge
    with (its origin and insertion bones); a muscle passing another bone
    slides past it instead of being glued to it.
    """
    n = len(recs)
    parent = list(range(n))
    members = [{recs[i][0]} for i in range(n)]
    if n == 0 or distance <= 0:
        return parent
    xy = np.array([[r[3], r[4]] for r in recs])
    pairs = cKDTree(xy).query_pairs(distance, output_type="ndarray")
    if len(pairs):
        d = np.linalg.norm(xy[pairs[:, 0]] - xy[pairs[:, 1]], axis=1)
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0], d))]

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b in pairs:
        ra, rb = recs[a], recs[b]
        if ra[0] == rb[0] or ra[1] == 2 or rb[1] == 2:  # same tissue, or skin
            continue
        if kinds[ra[0]] == "bone" and kinds[rb[0]] == "bone":
            continue
        fa, fb = find(a), find(b)
        if fa == fb or members[fa] & members[fb]:
            continue
        if attach is not None:
            merged = members[fa] | members[fb]
            bones = {t for t in merged if kinds[t] == "bone"}
            if bones and any(kinds[t] == "muscle" and not bones <= attach.get(t, set())
                             for t in merged):
                continue
        parent[fb] = fa
        members[fa] |= members[fb]
    return [find(i) for i in range(n)]


def _assemble(table, slices, settings, tissue_index, bone_index) -> TissueModel:
    tissues = table.tissues
    kinds = [t.kind for t in tissues]
    pos, vbone, vclass, vmembers, shared = [], [], [], [], {}
    lookup = []  # per slice: dict (tissue, role, j) -> global vertex id
    attach = {tissue_index[t.name]: {tissue_index[b] for b in (t.origin, t.insertion) if b}
              for t in tissues if t.kind == "muscle"}
    for k, z, recs, _ in slices:
        roots = _merge_slice(recs, kinds, settings.merge_distance, attach)
        cluster = {}
        for i, r in enumerate(roots):
            cluster.setdefault(r, []).append(i)
        ids = {}
        for group in cluster.values():
            vid = len(pos)
            xy = np.mean([[recs[i][3], recs[i][4]] for i in group], axis=0)
            pos.append((xy[0], xy[1], z))
            member_kinds = {kinds[recs[i][0]] for i in group}
            bone = -1
            cls = 0
            for i in group:
                ti, role = recs[i][0], recs[i][1]
                ids[(ti, role, recs[i][2])] = vid
                if kinds[ti] == "bone":
                    bone = bone_index[tissues[ti].name]
                elif kinds[ti] == "fat":
                    if role == 2:
                        cls |= SKIN
                    elif "bone" in member_kinds:
                        cls |= FAT_SHARED_BONE
                    elif "muscle" in member_kinds:
                        cls |= FAT_SHARED_MUSCLE
                    else:
                        cls |= FAT_FREE
                else:
                    n_muscle = sum(kinds[recs[j][0]] == "muscle" for j in group)
                    if n_muscle > 1:
                        cls |= MUSCLE_SHARED_MUSCLE
                    if "fat" in member_kinds:
                        cls |= MUSCLE_SHARED_FAT
                    if "bone" in member_kinds:
                        cls |= MUSCLE_SHARED_BONE
            vbone.append(bone)
            vclass.append(cls)
            vmembers.append(len(group))
            if len(group) > 1:
                shared[vid] = sorted(tissues[recs[i][0]].name for i in group)
        lookup.append(ids)
    vbone = np.array(vbone, np.int64)
    vclass = np.array(vclass, np.int64)

    cell_verts, cell_tissue, cell_axis = [], [], []
    fat = table.fat
    for t in tissues:
        ti = tissue_index[t.name]
        if t.kind == "muscle":
            where = [s for s in range(len(slices)) if t.name in slices[s][3]]
            lo, hi = where[0], where[-1]
            n = len(slices[lo][3][t.name])
            c_lo = np.mean(slices[lo][3][t.name], axis=0)
            c_hi = np.mean(slices[hi][3][t.name], axis=0)
            axis = np.array([c_hi[0] - c_lo[0], c_hi[1] - c_lo[1], slices[hi][1] - slices[lo][1]])
            axis /= np.linalg.norm(axis)
            for s in where[:-1]:
                bot = [lookup[s][(ti, 0, j)] for j in range(n)]
                top = [lookup[s + 1][(ti, 0, j)] for j in range(n)]
                cell_verts.append(np.array(bot + top, np.int64))
                cell_tissue.append(ti)
                cell_axis.append(axis)
            for s, bone in ((lo, t.insertion), (hi, t.origin)):
                if bone is None:  # a free end (a tendon's junction)
                    continue
                for j in range(n):
                    v = lookup[s][(ti, 0, j)]
                    vclass[v] |= MUSCLE_END
                    if vbone[v] < 0:
                        vbone[v] = bone_index[bone]
        elif t.kind == "fat":
            nray = max(key[2] for key in lookup[0] if key[0] == ti) + 1 if lookup else 0
            for s in range(len(slices) - 1):
                a, b = lookup[s], lookup[s + 1]
                if (ti, 1, 0) not in a or (ti, 1, 0) not in b:
                    continue
                for j in range(nray):
                    q = (j + 1) % nray
                    cell_verts.append(np.array(
                        [a[(ti, 1, j)], a[(ti, 2, j)], a[(ti, 2, q)], a[(ti, 1, q)],
                         b[(ti, 1, j)], b[(ti, 2, j)], b[(ti, 2, q)], b[(ti, 1, q)]], np.int64))
                    cell_tissue.append(ti)
                    cell_axis.append(np.array([0.0, 0.0, 1.0]))
    pos = np.array(pos, float)
    used = np.unique(np.concatenate(cell_verts)) if cell_verts else np.zeros(0, np.int64)
    remap = np.full(len(pos), -1, np.int64)
    remap[used] = np.arange(len(used))
    cell_verts = [remap[c] for c in cell_verts]
    shared = {int(remap[v]): m for v, m in shared.items() if remap[v] >= 0}
    return TissueModel(
        table=table,
        vert_pos=pos[used],
        vert_bone=vbone[used],
        vert_class=vclass[used],
        vert_members=np.array(vmembers, np.int64)[used],
        cell_verts=cell_verts,
        cell_tissue=np.array(cell_tissue, np.int64),
        cell_axis=np.array(cell_axis).reshape(-1, 3),
        slice_z=np.array([s[1] for s in slices]),
        bone_meshes=_bone_meshes(table, slices),
        shared_members=shared,
        slice_index=np.array([s[0] for s in slices], np.int64),
        slice_polygons=[{n: p for n, p in s[3].items()} for s in slices],
        fat_rings=[_fat_ring(s[2], tissue_index[fat.name]) if fat else None for s in slices],
    )


def _fat_ring(recs, ti):
    """``(inner (n, 2), outer (n, 2))`` fat-ring vertices of a slice before merging."""
    inner = [(r[2], r[3], r[4]) for r in recs if r[0] == ti and r[1] == 1]
    outer = [(r[2], r[3], r[4]) for r in recs if r[0] == ti and r[1] == 2]
    if not inner:
        return None
    return (np.array([p[1:] for p in sorted(inner)]), np.array([p[1:] for p in sorted(outer)]))


def stack_mesh(rings: list[np.ndarray]) -> Mesh:
    """Closed surface through stacked polygons ``[(n, 3), ...]`` (bottom to top) with caps."""
    n = len(rings[0])
    verts = np.concatenate(rings + [r.mean(axis=0, keepdims=True) for r in (rings[0], rings[-1])])
    faces = []
    for s in range(len(rings) - 1):
        for j in range(n):
            q = (j + 1) % n
            a, b, c, d = s * n + j, s * n + q, (s + 1) * n + q, (s + 1) * n + j
            faces += [(a, b, c), (a, c, d)]
    bot, top = len(verts) - 2, len(verts) - 1
    last = (len(rings) - 1) * n
    for j in range(n):
        q = (j + 1) % n
        faces.append((bot, q, j))
        faces.append((top, last + j, last + q))
    return Mesh(verts, np.array(faces))


def _bone_meshes(table, slices) -> dict:
    meshes = {}
    for b in table.bones:
        rings = [np.column_stack([s[3][b.name], np.full(len(s[3][b.name]), s[1])])
                 for s in slices if b.name in s[3]]
        if len(rings) >= 2:
            meshes[b.name] = stack_mesh(rings)
        elif len(rings) == 1:  # a bone in one sampled slice: a thin slab 1 mm thick
            r = rings[0]
            meshes[b.name] = stack_mesh([r - [0, 0, 5e-4], r + [0, 0, 5e-4]])
    return meshes
