"""Radial polygonization of one region in one slice (paper section 2.2).

Rays leave the region's centre at a fixed angular step; where a ray leaves the
region is a polygon vertex. Positions are found to sub-pixel accuracy: the
binary mask is sampled bilinearly along each ray and the crossing of the 0.5
level is interpolated, so a disk of radius r gives vertices on the circle
within a fraction of a pixel.

Coordinates here are pixel coordinates ``(col, row)`` of the slice image; the
caller converts to metres. All rays of a call are processed at once.
"""

from __future__ import annotations

import numpy as np

#: sampling step along a ray, pixels
RAY_STEP = 0.25


class PolygonError(ValueError):
    """A region whose rays do not give a simple (star-shaped) polygon."""


def _bilinear(mask: np.ndarray, col: np.ndarray, row: np.ndarray) -> np.ndarray:
    h, w = mask.shape
    c0 = np.clip(np.floor(col).astype(np.int64), 0, w - 2)
    r0 = np.clip(np.floor(row).astype(np.int64), 0, h - 2)
    fc = np.clip(col - c0, 0.0, 1.0)
    fr = np.clip(row - r0, 0.0, 1.0)
    m = mask.astype(float)
    v = (m[r0, c0] * (1 - fc) * (1 - fr) + m[r0, c0 + 1] * fc * (1 - fr)
         + m[r0 + 1, c0] * (1 - fc) * fr + m[r0 + 1, c0 + 1] * fc * fr)
    outside = (col < 0) | (row < 0) | (col > w - 1) | (row > h - 1)
    return np.where(outside, 0.0, v)


def ray_profile(mask: np.ndarray, centre, angles: np.ndarray, max_len: float | None = None):
    """Sample ``mask`` along rays. Returns ``(t (nt,), values (nray, nt))``.

    ``centre`` is ``(col, row)``; angle 0 points along +col, angles grow
    toward +row.
    """
    h, w = mask.shape
    if max_len is None:
        max_len = float(np.hypot(h, w))
    t = np.arange(0.0, max_len + RAY_STEP, RAY_STEP)
    col = centre[0] + np.cos(angles)[:, None] * t[None, :]
    row = centre[1] + np.sin(angles)[:, None] * t[None, :]
    return t, _bilinear(mask, col, row)


def _crossing(t: np.ndarray, v: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Interpolated t where v falls through 0.5 between index and index + 1."""
    rows = np.arange(len(index))
    v0, v1 = v[rows, index], v[rows, index + 1]
    frac = np.where(v0 != v1, (v0 - 0.5) / np.where(v0 != v1, v0 - v1, 1.0), 0.0)
    return t[index] + frac * (t[1] - t[0])


def exit_radii(mask: np.ndarray, centre, angles: np.ndarray, name: str = "region",
               tolerance: float = 3.0) -> np.ndarray:
    """Distance (pixels) from ``centre`` to where each ray leaves the region.

    Raises :class:`PolygonError` if the centre is outside the region or a ray
    leaves it and enters it again more than ``tolerance`` pixels later (the
    region is not star-shaped about its centre).
    """
    t, v = ray_profile(mask, centre, angles)
    inside = v >= 0.5
    if not np.all(inside[:, 0]):
        raise PolygonError(
            f"{name}: the region's centre lies outside it, so rays from it do not give "
            f"a simple polygon; split the region, or give it another centre or a lower "
            f"polygon order")
    first_out = np.argmin(inside, axis=1)  # first sample outside
    if np.any(inside.all(axis=1)):
        raise PolygonError(f"{name}: the region reaches the edge of the image")
    last_in = inside.shape[1] - 1 - np.argmax(inside[:, ::-1], axis=1)
    gap = (last_in - first_out + 1) * RAY_STEP
    if np.any(gap > tolerance):
        j = int(np.argmax(gap))
        raise PolygonError(
            f"{name}: ray {j} (angle {np.degrees(angles[j]):.0f} deg) leaves the region and "
            f"enters it again {gap[j]:.1f} pixels further out, so the polygon would not be "
            f"simple; use a lower polygon order or another centre for this region")
    return _crossing(t, v, first_out - 1)


def polygon(mask: np.ndarray, centre, n: int, phase: float = 0.0, name: str = "region"):
    """``(n, 2)`` vertices ``(col, row)`` of the ray polygon of a region."""
    angles = phase + 2 * np.pi * np.arange(n) / n
    r = exit_radii(mask, centre, angles, name)
    return np.stack([centre[0] + r * np.cos(angles), centre[1] + r * np.sin(angles)], axis=1)


def ring(inner_mask: np.ndarray, outer_mask: np.ndarray, centre, n: int, phase: float = 0.0,
         name: str = "fat"):
    """Inner and outer vertices ``(n, 2)`` each of a ring (fat) along ``n`` rays.

    ``outer_mask`` is everything inside the skin (fat and all it surrounds);
    ``inner_mask`` is the tissue the fat surrounds. On each ray the outer
    vertex is where ``outer_mask`` ends (the skin) and the inner vertex is the
    last exit from ``inner_mask`` before it (the outermost muscle or bone).
    """
    angles = phase + 2 * np.pi * np.arange(n) / n
    r_out = exit_radii(outer_mask, centre, angles, f"{name} (skin)")
    t, v = ray_profile(inner_mask, centre, angles)
    inside = (v >= 0.5) & (t[None, :] < r_out[:, None] - 0.5)
    hit = inside.any(axis=1)
    if not hit.any():
        raise PolygonError(f"{name}: no ray meets any tissue inside the fat")
    last_in = inside.shape[1] - 1 - np.argmax(inside[:, ::-1], axis=1)
    r_in = _crossing(t, v, np.minimum(last_in, len(t) - 2))
    # a ray that passes between muscles straight to the skin meets no inner
    # tissue: give it the median inner/outer radius ratio of the other rays
    r_in = np.where(hit, r_in, np.median(r_in[hit] / r_out[hit]) * r_out)
    r_in = np.minimum(r_in, r_out - 0.5)
    c = np.cos(angles)
    s = np.sin(angles)
    inner = np.stack([centre[0] + r_in * c, centre[1] + r_in * s], axis=1)
    outer = np.stack([centre[0] + r_out * c, centre[1] + r_out * s], axis=1)
    return inner, outer
