"""Fold planes: render surfaces kept on their own side of a bent hinge.

Behind a flexed knee the back of the thigh and the back of the calf meet.
The cells keep their vertices apart (:class:`hybrid.elastic.contact.TissueContact`),
but the smooth render surfaces they carry (:mod:`hybrid.render.binding`)
lie up to ~2 cm outside or inside the coarse cells (the marching-cubes
surface of the fine label volume against the cells' inscribed polygons),
so in deep flexion the two sides' render skins pass through each other by
as much. Character riggers solve this with a collision plane at the crease;
this module is that plane, one per moving hinge whose child segment has a
length (:func:`planes`), computed from the bodies' poses each frame:

* **the plane**: through the joint's axis, halfway between its parent's and
  its child's sides. At the reference pose its normal ``n0`` is the child
  segment's direction towards the joint (from the farthest origin of the
  bodies the hinge moves, made perpendicular to the axis); a frame
  turns ``n0`` with the parent and with the child, and the plane's normal
  is their mean, ``n = unit(R_p n0 + R_c n0)`` (the bisector of the bend);
* **the sides**: a render vertex belongs to the parent's side or the child's
  by its rest position (``s = sign((P - c) . n0)``), with a weight that
  rises smoothly from 0 on the rest plane to 1 at :data:`FULL` from it
  (so the sides meet continuously at the fold's apex) and falls back to 0
  from :data:`REACH` to ``REACH + REACH_RAMP`` from the joint's point;
* **where it acts**: on the concave half of the bend (behind a flexed knee:
  the side the child turns towards, ``-(R_c n0 - R_p n0)``; fully from
  :data:`CONCAVE` into it), once the joint is bent by more than
  :data:`BEND_MIN` (fully from twice that);
* **what it does**: a vertex found less than :data:`GAP` on its own side
  (or past the plane) is moved along ``n`` to ``GAP`` on its side, by the
  product of the weights above.

Every weight is a smooth step of a continuous quantity, so the surfaces
stay continuous (no cracks) and move smoothly in time; at the reference
pose nothing moves (the rest pose stays exact); the plane is made from the
bodies' poses alone, so a rigid motion of cells and bodies together moves
the surfaces rigidly. The physics is not changed: this shapes only what is
drawn and exported. One compiled pass over the bound vertices per surface
and frame (:func:`apply`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..elastic.kernels.jit import jit

#: m: a vertex is held on its side by a weight rising smoothly from 0 on
#: its hinge's rest plane to 1 this far from it (the apex row of a fold
#: lies near the plane: a wider ramp left it crossing its held neighbours
#: when the knee extends from deep flexion, 277 crossing pairs against 163)
FULL = 0.004
#: m: vertices farther than this from the joint's point at rest are not held
#: (by a ramp of ``REACH_RAMP`` beyond it)
REACH = 0.25
REACH_RAMP = 0.01
#: m: how far into the bend's concave half a vertex is held entirely
CONCAVE = 0.01
#: rad: the bend from which the plane acts (fully from twice it): a crease
#: is deep flexion's (a hip extended 30 deg in walking folds the buttock's
#: cut tissue, which a plane at 10 deg made cross itself)
BEND_MIN = np.radians(45.0)
#: m: how far on its own side a held vertex is kept
GAP = 0.001


@dataclasses.dataclass(frozen=True, eq=False)
class FoldPlane:
    """One hinge's plane at the reference pose: the bodies on either side
    (by name), a point on the axis and the unit normal ``n0`` towards the
    parent (module docstring)."""

    parent: str
    child: str
    point: np.ndarray
    normal: np.ndarray


def planes(joints) -> list:
    """The fold planes of the hinges ``joints``, each ``(parent body, child
    body, point, axis, end)`` at the reference pose (bodies by name, m):
    the child segment runs from the hinge's point to ``end`` (the farthest
    origin of the bodies it moves, :func:`segment_end`), and ``n0`` is that
    direction reversed, made perpendicular to the axis. A hinge whose
    segment has no length there (its bodies' origins all on its axis: a
    foot on an ankle) has no plane."""
    out = []
    for parent, child, point, axis, end in joints:
        point, axis = np.asarray(point, float), np.asarray(axis, float)
        axis = axis / np.linalg.norm(axis)
        n = point - np.asarray(end, float)
        n -= (n @ axis) * axis
        size = np.linalg.norm(n)
        if size > 1e-3:
            out.append(FoldPlane(str(parent), str(child), point, n / size))
    return out


def segment_end(point, origins) -> np.ndarray:
    """``(3,)`` of the origins ``(k, 3)`` of the bodies a hinge moves
    (reference pose), the farthest from its ``point``."""
    origins = np.asarray(origins, float).reshape(-1, 3)
    return origins[np.argmax(np.linalg.norm(origins - np.asarray(point, float), axis=1))]


def _smooth(x, lo, hi):
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


@dataclasses.dataclass(frozen=True, eq=False)
class FoldBinding:
    """A render surface's vertices held by the fold planes: per entry the
    vertex, the plane (into the planes' list), its side (+1 parent, -1 child)
    and its rest weight (module docstring)."""

    vert: np.ndarray
    plane: np.ndarray
    side: np.ndarray
    weight: np.ndarray


def bind(points: np.ndarray, planes) -> FoldBinding:
    """The entries of the render vertices ``points (n, 3)`` (rest) for ``planes``."""
    points = np.asarray(points, float)
    rows = [[], [], [], []]
    for k, p in enumerate(planes):
        rel = points - p.point
        h = rel @ p.normal
        w = _smooth(np.abs(h), 0.0, FULL) * (1.0 - _smooth(np.linalg.norm(rel, axis=1), REACH,
                                                           REACH + REACH_RAMP))
        keep = np.flatnonzero(w > 0)
        for r, v in zip(rows, (keep, np.full(len(keep), k), np.sign(h[keep]), w[keep])):
            r.append(v)
    cat = [np.concatenate(r) if r else np.zeros(0) for r in rows]
    return FoldBinding(np.ascontiguousarray(cat[0], np.int64),
                       np.ascontiguousarray(cat[1], np.int64),
                       np.ascontiguousarray(cat[2], float), np.ascontiguousarray(cat[3], float))


def frames(planes, body_names, body_origin, body_pos, body_rot) -> np.ndarray:
    """``(nplane, 4, 3)`` each plane now: a point on it, its unit normal,
    the concave half's unit direction and, in row 3, ``(strength, 0, 0)``
    (the bend's weight, 0 where it is too straight to act). ``body_origin``
    the bodies' origins at the reference pose; ``body_pos``, ``body_rot``
    the frame's."""
    out = np.zeros((len(planes), 4, 3))
    for k, p in enumerate(planes):  # a few hinges
        a, b = body_names.index(p.parent), body_names.index(p.child)
        n_p, n_c = body_rot[a] @ p.normal, body_rot[b] @ p.normal
        n = n_p + n_c
        out[k, 0] = body_pos[b] + body_rot[b] @ (p.point - body_origin[b])
        out[k, 1] = n / np.linalg.norm(n)
        bend = n_c - n_p
        size = np.linalg.norm(bend)  # 2 sin(angle / 2)
        if size > 0:
            out[k, 2] = -bend / size
            angle = 2.0 * np.arcsin(min(size / 2.0, 1.0))
            out[k, 3, 0] = _smooth(angle, BEND_MIN, 2.0 * BEND_MIN)
    return out


def _apply_py(y, vert, plane, side, weight, fr, gap, concave):
    c, n, m, strength = fr[plane, 0], fr[plane, 1], fr[plane, 2], fr[plane, 3, 0]
    for k in range(len(fr)):  # planes in order (a vertex may be held by several)
        sel = np.flatnonzero((plane == k) & (strength > 0))
        if not len(sel):
            continue
        p = y[vert[sel]]
        rel = p - c[sel]
        d = side[sel] * np.einsum("ij,ij->i", rel, n[sel])
        t = np.clip(np.einsum("ij,ij->i", rel, m[sel]) / concave, 0.0, 1.0)
        push = np.maximum(gap - d, 0.0) * weight[sel] * strength[sel] * t * t * (3.0 - 2.0 * t)
        y[vert[sel]] = p + (side[sel] * push)[:, None] * n[sel]
    return y


def _apply_nb(y, vert, plane, side, weight, fr, gap, concave):  # pragma: no cover - compiled
    for k in range(fr.shape[0]):
        strength = fr[k, 3, 0]
        if strength <= 0.0:
            continue
        c0, c1, c2 = fr[k, 0, 0], fr[k, 0, 1], fr[k, 0, 2]
        n0, n1, n2 = fr[k, 1, 0], fr[k, 1, 1], fr[k, 1, 2]
        m0, m1, m2 = fr[k, 2, 0] / concave, fr[k, 2, 1] / concave, fr[k, 2, 2] / concave
        for e in range(vert.shape[0]):
            if plane[e] != k:
                continue
            v = vert[e]
            r0, r1, r2 = y[v, 0] - c0, y[v, 1] - c1, y[v, 2] - c2
            d = side[e] * (r0 * n0 + r1 * n1 + r2 * n2)
            if d >= gap:
                continue
            t = r0 * m0 + r1 * m1 + r2 * m2
            if t <= 0.0:
                continue
            if t > 1.0:
                t = 1.0
            push = side[e] * (gap - d) * weight[e] * strength * t * t * (3.0 - 2.0 * t)
            y[v, 0] += push * n0
            y[v, 1] += push * n1
            y[v, 2] += push * n2
    return y


_APPLY = jit(_apply_nb)


def apply(y: np.ndarray, fb: FoldBinding, fr: np.ndarray) -> np.ndarray:
    """Hold the render vertices ``y (n, 3)`` (in place) by the planes
    ``fr`` (:func:`frames`) for the entries ``fb`` (compiled where numba is)."""
    if len(fb.vert) and len(fr):
        (_APPLY or _apply_py)(y, fb.vert, fb.plane, fb.side, fb.weight, fr, GAP, CONCAVE)
    return y
