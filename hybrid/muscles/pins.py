"""Pinned muscle ends: a muscle attached at a point, free to turn about it.

If every vertex of a muscle's end polygon rode rigidly on its bone, the end
face would have to turn with the bone; bending the end cell then pulls back
on the bone with a couple. At the knee that couple grows with flexion until it
beats the hamstrings' pull (measured on the phantom: the net moment arm turned
negative near 70 degrees). A tendon cannot carry such a couple.

A pin ties the *centroid* of the end polygon to a point fixed on the bone by
a stiff spring (an elastic-layer anchor, :mod:`hybrid.elastic.anchors`), the
polygon's vertices staying free; the bone receives the spring's reaction at
the point. The spring is ``k = n k_cell / 2`` (n polygon vertices, k_cell the
end cell's stiffness): per vertex half the cell's own stiffness.
"""

from __future__ import annotations

import numpy as np

from ..elastic.anchors import Anchors


class Pins:
    """All pinned muscle ends of a scene.

    Args:
        faces: per pin, the vertex ids of its end polygon (cell-model ids).
        body: ``(npin,)`` body index each pin rides on.
        local: ``(npin, 3)`` the pin point in its body's frame at the reference
            pose, m (the polygon's rest centroid).
        stiffness: ``(npin,)`` N/m.
        muscle: ``(npin,)`` muscle index of each pin.
        nvert: vertex count of the cell model.
        end: ``(npin,)`` which end each pin is: 0 origin, 1 insertion.
    """

    ORIGIN, INSERTION = 0, 1

    def __init__(self, faces, body, local, stiffness, muscle, nvert: int, end=None):
        self.anchors = Anchors(faces, stiffness, nvert)
        self.npin = self.anchors.n
        self.body = np.asarray(body, np.int64)
        self.local = np.asarray(local, float).reshape(-1, 3)
        self.k = self.anchors.k
        self.muscle = np.asarray(muscle, np.int64)
        self.end = (np.zeros(self.npin, np.int8) if end is None
                    else np.asarray(end, np.int8).reshape(self.npin))
        self.mean = self.anchors.mean
