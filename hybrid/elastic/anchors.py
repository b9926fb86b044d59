"""Anchors: springs from the centroid of a vertex group to a moving target.

``k_a / 2 |mean(x_group) - p_a(t)|^2`` per anchor: a muscle end pinned to a
bone point (:mod:`hybrid.muscles.pins`), or any group held near a target. The
term is linear in the positions, so the implicit integrator puts it into its
constant system matrix (only the targets, in ``Control.anchor_target``, move
the right-hand side); the explicit integrators add its force. The force each
anchor's spring exerts on its target (on the bone) is ``state.anchor_force``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


class Anchors:
    """Static anchor topology.

    Args:
        groups: per anchor, the vertex ids whose centroid it holds.
        stiffness: ``(nanchor,)`` N/m.
        nvert: the model's vertex count.
    """

    def __init__(self, groups, stiffness, nvert: int):
        self.n = len(groups)
        self.k = np.asarray(stiffness, float).reshape(self.n)
        if np.any(~(self.k > 0)):
            raise ValueError("anchor stiffness must be positive (N/m)")
        rows = np.concatenate([np.full(len(g), i) for i, g in enumerate(groups)])
        cols = np.concatenate([np.asarray(g, np.int64) for g in groups])
        vals = np.concatenate([np.full(len(g), 1.0 / len(g)) for g in groups])
        #: ``(nanchor, nvert)`` centroid operator A
        self.mean = sp.csr_matrix((vals, (rows, cols)), shape=(self.n, nvert))
        self.share = self.mean.T.tocsr()
        self.verts = np.unique(cols)
        self.groups = [np.asarray(g, np.int64) for g in groups]

    def subset(self, anchors: np.ndarray, vert_map: np.ndarray, nvert: int) -> "Anchors":
        """The anchors ``anchors`` (ids) on a sub-model whose vertex ``vert_map[v]``
        is vertex ``v`` here (every vertex of those anchors must be in it)."""
        groups = [vert_map[self.groups[i]] for i in anchors]
        if any(np.any(g < 0) for g in groups):
            raise ValueError("an anchor's vertices are not all in the sub-model")
        return Anchors(groups, self.k[anchors], nvert)

    def spring_force(self, vert_pos: np.ndarray, target: np.ndarray) -> np.ndarray:
        """``(nanchor, 3)`` force of each spring on the tissue, ``-k (A x - p)``, N."""
        return -self.k[:, None] * (self.mean @ vert_pos - target)

    def matrix(self) -> sp.csr_matrix:
        """``(nvert, nvert)`` ``A^T K A``, N/m."""
        return (self.share @ sp.diags(self.k) @ self.mean).tocsr()

    def max_vertex_stiffness(self, vert_mass: np.ndarray) -> float:
        """``max k / (n m)`` over anchored vertices: what an anchor adds to ``w^2``."""
        best = 0.0
        for i in range(self.n):  # analysis, not a time step
            v = self.mean[i].indices
            best = max(best, self.k[i] / len(v) / vert_mass[v].min())
        return best
