"""A plain triangle surface, for the meshes the simulation itself carries.

The bone surfaces travel with every scene (MJCF display geoms, the results
file, rendering) but need nothing but their arrays, so they are a
:class:`Mesh`: importing trimesh costs ~35 MB of resident memory, which the
simulation path does without. :meth:`Mesh.to_trimesh` gives the full trimesh
object where it is wanted (export, analysis).
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True, eq=False)
class Mesh:
    """Attributes: ``vertices (n, 3)`` m, ``faces (m, 3)`` outward-oriented triangles."""

    vertices: np.ndarray
    faces: np.ndarray

    def to_trimesh(self):
        """The same surface as a ``trimesh.Trimesh`` (not processed: indices kept)."""
        import trimesh
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def export(self, path) -> None:
        """Write the surface in any format trimesh writes (by the file's suffix)."""
        self.to_trimesh().export(path)
