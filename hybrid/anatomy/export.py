"""Exports for people and other tools: surface meshes and a slice overlay image.

* :func:`export_meshes` writes every muscle, the skin and every bone as a mesh
  file (OBJ, PLY or GLB through trimesh).
* :func:`slice_overlay` draws chosen slices of the label volume with the
  polygons of the construction over them (like the paper's Fig. 3), so a
  person can see that the polygons follow the tissues.
"""

from __future__ import annotations

import pathlib

import mediapy
import numpy as np

from .surface import muscle_mesh, skin_mesh
from .tissue import TissueModel
from .volume import LabelVolume

MESH_FORMATS = ("ply", "obj", "glb")


def _meshes(tm: TissueModel) -> dict:
    """``{file stem: mesh}``: every bone, every muscle present and the skin."""
    meshes = {f"bone_{n}": m for n, m in tm.bone_meshes.items()}
    present = {tm.table.tissues[i].name for i in np.unique(tm.cell_tissue)}
    for m in tm.table.muscles:
        if m.name in present:
            meshes[f"muscle_{m.name}"] = muscle_mesh(tm, m.name)
    if len(tm.kind_cells("fat")):
        meshes["skin"] = skin_mesh(tm)
    return meshes


def export_names(tm: TissueModel, fmt: str = "ply") -> list[pathlib.Path]:
    """The file names :func:`export_meshes` writes (to check them first)."""
    return [pathlib.Path(f"{name}.{fmt}") for name in _meshes(tm)]


def export_meshes(tm: TissueModel, out_dir, fmt: str = "ply") -> list[pathlib.Path]:
    """Write ``bone_<name>``, ``muscle_<name>`` and ``skin`` meshes; returns the paths."""
    if fmt not in MESH_FORMATS:
        raise ValueError(f"mesh format must be one of {MESH_FORMATS}, got {fmt!r}")
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, mesh in _meshes(tm).items():
        path = out / f"{name}.{fmt}"
        mesh.export(path)
        written.append(path)
    return written


def _palette(n: int) -> np.ndarray:
    """Deterministic distinct-ish colours for labels 0..n-1 (0 black)."""
    i = np.arange(n)
    hue = (i * 0.618034) % 1.0
    rgb = np.stack([np.abs(hue * 6 - 3) - 1, 2 - np.abs(hue * 6 - 2), 2 - np.abs(hue * 6 - 4)], 1)
    rgb = 0.35 + 0.45 * np.clip(rgb, 0, 1)
    out = (rgb * 255).astype(np.uint8)
    out[0] = 0
    return out


def _draw_polyline(img: np.ndarray, pts: np.ndarray, colour, closed: bool = True) -> None:
    """Draw straight segments between ``pts (n, 2)`` (col, row) into ``img``."""
    seq = np.concatenate([pts, pts[:1]]) if closed else pts
    h, w = img.shape[:2]
    for a, b in zip(seq[:-1], seq[1:]):
        n = int(np.ceil(np.abs(b - a).max())) + 1
        t = np.linspace(0, 1, n)[:, None]
        p = np.rint(a + (b - a) * t).astype(int)
        ok = (p[:, 0] >= 0) & (p[:, 0] < w) & (p[:, 1] >= 0) & (p[:, 1] < h)
        img[p[ok, 1], p[ok, 0]] = colour


def slice_overlay(volume: LabelVolume, tm: TissueModel, path, slices=None, zoom: int = 2) -> pathlib.Path:
    """PNG of a few slices side by side, labels coloured, polygons drawn over them.

    ``slices``: positions in ``tm.slice_index`` (default: four spread along the
    limb). Anterior is up in each panel, lateral to the right.
    """
    if slices is None:
        slices = np.linspace(1, len(tm.slice_index) - 2, 4).round().astype(int)
    pal = _palette(int(volume.labels.max()) + 1)
    fat = tm.table.fat
    if fat is not None:
        pal[fat.label] = (235, 215, 150)
    # crop every panel to the limb's extent in the chosen slices
    occupied = (volume.labels[tm.slice_index[list(slices)]] != 0).any(axis=0)
    rows, cols = np.nonzero(occupied)
    r0, r1 = max(rows.min() - 4, 0), rows.max() + 5
    c0, c1 = max(cols.min() - 4, 0), cols.max() + 5
    panels = []
    for s in slices:
        k = tm.slice_index[s]
        img = np.repeat(np.repeat(pal[volume.labels[k]], zoom, 0), zoom, 1)

        def to_px(xy):
            return ((xy - volume.origin[:2]) / volume.spacing[[2, 1]] + 0.5) * zoom - 0.5

        for name, poly in tm.slice_polygons[s].items():
            kind = tm.table.get(name).kind
            _draw_polyline(img, to_px(poly), (255, 255, 255) if kind == "muscle" else (30, 30, 30))
        ring = tm.fat_rings[s]
        if ring is not None:
            inner, outer = (to_px(r) for r in ring)
            _draw_polyline(img, inner, (200, 60, 40))
            _draw_polyline(img, outer, (200, 60, 40))
            for a, b in zip(inner, outer):
                _draw_polyline(img, np.array([a, b]), (200, 60, 40), closed=False)
        img = img[r0 * zoom:r1 * zoom, c0 * zoom:c1 * zoom]
        panels.append(img[::-1])  # rows grow anteriorly: flip so anterior is up
    sheet = np.concatenate([np.pad(p, ((4, 4), (4, 4), (0, 0)), constant_values=255)
                            for p in panels], axis=1)
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mediapy.write_image(path, sheet)
    return path
