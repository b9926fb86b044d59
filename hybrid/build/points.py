"""The points fixed on the bodies, in one list: the vertices riding on the
bones (first), the pins' anchors, the tendons' points (some of which move
on their bones as a joint turns: the coupled motions)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..muscles.motions import MovingPoints


@dataclasses.dataclass(frozen=True, eq=False)
class BodyPoints:
    """Points on bodies at the reference pose (read-only arrays).

    Attributes:
        body: ``(npoint,)`` each point's body. local: ``(npoint, 3)`` in its
            body's frame, m (a moving point's: where the step places it).
        nkin: the riding vertices are points ``[:nkin]`` (the cell model's
            ``kin_vert`` order).
        pins: the pins' anchors' slice. tendons: the tendons' points' slice.
        moving: the tendon points on coupled motions, or None.
        moving_at: ``(nmoving,)`` their indices among the points, or None.
    """

    body: np.ndarray
    local: np.ndarray
    nkin: int
    pins: slice
    tendons: slice
    moving: MovingPoints | None
    moving_at: np.ndarray | None


def body_points(cm, vert_body, vert_local, pins, tendons, motions, body_origin,
                backend: str) -> BodyPoints:
    """The :class:`BodyPoints` of a scene (``pins``, ``tendons``: the muscles'
    or None; ``motions``: the coupled motions, :func:`hybrid.build.joints.coupled_motions`)."""
    kin = cm.kin_vert
    bodies, local = [vert_body[kin]], [vert_local[kin]]
    if pins is not None:
        bodies.append(pins.body)
        local.append(pins.local)
    start = sum(len(b) for b in bodies)
    if tendons is not None:
        bodies.append(tendons.point_body)
        local.append(tendons.point_rest - body_origin[tendons.point_body])
    body, local = np.concatenate(bodies), np.concatenate(local)
    moving = moving_at = None
    if tendons is not None and (tendons.point_motion >= 0).any():
        moving = MovingPoints(motions, tendons.point_motion, tendons.point_rest,
                              body_origin[tendons.point_body], backend)
        moving_at = start + moving.index
    for a in (body, local):
        a.flags.writeable = False
    return BodyPoints(body, local, len(kin), slice(len(kin), start), slice(start, len(body)),
                      moving, moving_at)


def joint_vertices(vert_body: np.ndarray, hinges: list) -> np.ndarray:
    """``(njoint, nvert)`` bool: the vertices riding on the bodies each joint moves."""
    return np.array([(vert_body >= 0) & h.distal[np.maximum(vert_body, 0)] for h in hinges])
