"""Pinned muscle ends: a muscle attached at a point, free to turn about it.

If every vertex of a muscle's end polygon rode rigidly on its bone, the end
face would have to turn with the bone; bending the end cell then pulls back
on the bone with a couple. At the knee that couple grows with flexion until it
beats the hamstrings' pull (measured on the phantom: the net moment arm turns
negative near 70 degrees). A tendon cannot carry such a couple.

A pin ties the *centroid* of the end polygon to a point fixed on the bone by
a stiff spring, ``F = -k (c(x) - p(t))``, shared equally by the polygon's
vertices, which stay free; the bone receives ``-F`` at ``p``. The spring is
``k = n k_cell`` (n polygon vertices, k_cell the end cell's stiffness), so the
pin's mode is no faster than the cells' own. Vectorized over all pins.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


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
    """

    def __init__(self, faces, body, local, stiffness, muscle, nvert: int):
        self.npin = len(faces)
        self.body = np.asarray(body, np.int64)
        self.local = np.asarray(local, float).reshape(-1, 3)
        self.k = np.asarray(stiffness, float)
        self.muscle = np.asarray(muscle, np.int64)
        rows = np.concatenate([np.full(len(f), i) for i, f in enumerate(faces)]) if faces \
            else np.zeros(0, np.int64)
        cols = np.concatenate(faces) if faces else np.zeros(0, np.int64)
        vals = np.concatenate([np.full(len(f), 1.0 / len(f)) for f in faces]) if faces \
            else np.zeros(0)
        #: ``(npin, nvert)`` centroid operator; its transpose shares a pin force
        self.mean = sp.csr_matrix((vals, (rows, cols)), shape=(self.npin, nvert))
        self.share = self.mean.T.tocsr()
        self.verts = np.unique(cols)

    def forces(self, vert_pos: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(vertex forces (nvert, 3), pin forces on the tissue (npin, 3))``, N."""
        f = -self.k[:, None] * (self.mean @ vert_pos - target)
        return self.share @ f, f
