"""The paper's two colour maps, per fat cell, from positions alone.

* Skin area change (Fig. 8): the area of each fat cell's skin face relative to
  the first frame, ``A / A0 - 1``. White = unchanged, blue = grown, red =
  shrunk, saturation by magnitude on a symmetric scale ``+-AREA_SCALE``.
* Fat deformation degree (eq. 5, Fig. 9): ``d = (1/N) sum_i |Q R0_i - r_i|``,
  Q the cell's best rotation (exact, SVD), in metres. White = 0, deeper red =
  larger, up to ``DEFORMATION_SCALE``.

Values map to a texture coordinate ``u`` in ``[0.5/256, 1 - 0.5/256]`` (outside
that range MuJoCo's texture wraps), on 256x1 colour-map textures.
"""

from __future__ import annotations

import numpy as np

from ..elastic.rotation import polar_rotation_svd

AREA_SCALE = 0.3  #: +-30 % area change saturates the colour
DEFORMATION_SCALE = 0.005  #: 5 mm mean deviation saturates the colour
NTEX = 256
COLORMAPS = ("none", "area", "deformation")


def quad_areas(vert_pos: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """``(nq,)`` areas of quads ``(nq, 4)`` (two triangles), m^2."""
    a, b, c, d = (vert_pos[quads[:, i]] for i in range(4))
    return 0.5 * (np.linalg.norm(np.cross(b - a, c - a), axis=1)
                  + np.linalg.norm(np.cross(c - a, d - a), axis=1))


def area_change(vert_pos, rest_area, quads) -> np.ndarray:
    """``(nq,)`` relative skin-area change of every fat cell."""
    return quad_areas(vert_pos, quads) / rest_area - 1.0


def deformation_degree(vert_pos, topo, cells) -> np.ndarray:
    """``(ncells,)`` eq. (5) for the given cells (all of one vertex count), m."""
    verts = np.array([topo.cell_vertices(c) for c in cells])  # (m, n)
    slots = topo.cell_adr[cells][:, None] + np.arange(verts.shape[1])
    rest = topo.slot_rest[slots]  # (m, n, 3)
    x = vert_pos[verts]
    r = x - x.mean(axis=1, keepdims=True)
    q = polar_rotation_svd(np.einsum("mni,mnj->mij", r, rest))
    goal = np.einsum("mij,mnj->mni", q, rest)
    return np.linalg.norm(goal - r, axis=2).mean(axis=1)


def to_u(values: np.ndarray, kind: str) -> np.ndarray:
    """Texture coordinate of each value for the colour map ``kind``."""
    if kind == "area":
        t = 0.5 + 0.5 * np.clip(values / AREA_SCALE, -1.0, 1.0)
    elif kind == "deformation":
        t = np.clip(values / DEFORMATION_SCALE, 0.0, 1.0)
    else:
        raise ValueError(f"unknown colour map {kind!r}; choose one of {COLORMAPS}")
    return (0.5 + t * (NTEX - 1)) / NTEX


def texture(kind: str) -> np.ndarray:
    """``(NTEX, 3)`` uint8 colours along u: area red-white-blue, deformation white-red."""
    u = np.linspace(0.0, 1.0, NTEX)
    if kind == "area":
        red = np.clip(2 * u, 0, 1)  # 0 -> red, 0.5 -> white, 1 -> blue
        rgb = np.stack([np.where(u < 0.5, 1.0, 2 - 2 * u), np.where(u < 0.5, red, 2 - 2 * u),
                        np.where(u < 0.5, red, 1.0)], axis=1)
    else:
        rgb = np.stack([np.ones_like(u), 1 - 0.85 * u, 1 - 0.85 * u], axis=1)
    return (rgb * 255).round().astype(np.uint8)


def colour_of(values: np.ndarray, kind: str) -> np.ndarray:
    """``(n, 3)`` uint8 colours of values (for exported meshes and legends)."""
    tex = texture(kind)
    idx = np.clip((to_u(values, kind) * NTEX).astype(int), 0, NTEX - 1)
    return tex[idx]


def legend(image: np.ndarray, kind: str, label: str = "") -> np.ndarray:
    """Draw a colour bar with its scale (and an optional label) onto ``image``."""
    from PIL import Image, ImageDraw
    h, w = image.shape[:2]
    im = Image.fromarray(image)
    draw = ImageDraw.Draw(im)
    bw, bh = max(12, w // 40), max(60, h // 3)
    x0, y0 = w - bw - 60, 20
    if kind != "none":
        tex = texture(kind)
        for j in range(bh):  # top = largest value
            c = tex[int((1 - j / (bh - 1)) * (NTEX - 1))]
            draw.line([(x0, y0 + j), (x0 + bw, y0 + j)], fill=tuple(int(v) for v in c))
        draw.rectangle([x0, y0, x0 + bw, y0 + bh], outline=(0, 0, 0))
        if kind == "area":
            ticks = [(f"+{AREA_SCALE:.0%} grown", 0), ("0", 0.5), (f"-{AREA_SCALE:.0%} shrunk", 1)]
        else:
            ticks = [(f"{DEFORMATION_SCALE * 1000:.0f} mm", 0), ("0 mm", 1)]
        for text, f in ticks:
            draw.text((x0 + bw + 4, y0 + f * bh - 6), text, fill=(0, 0, 0))
    if label:
        draw.text((10, 10), label, fill=(0, 0, 0))
    return np.asarray(im)
