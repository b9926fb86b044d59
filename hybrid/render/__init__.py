"""Seeing it: off-screen EGL rendering, the paper's colour maps, video.

Imported only when something is drawn (``hybrid.run`` imports it only for
``--video``). ``MUJOCO_GL=egl`` is set by ``hybrid/__init__``.
"""

from .colormap import AREA_SCALE, COLORMAPS, DEFORMATION_SCALE
from .draw import LiveVideo, export_animation, export_mesh_sequence, render_results
from .stage import CAMERAS, Stage

__all__ = ["AREA_SCALE", "CAMERAS", "COLORMAPS", "DEFORMATION_SCALE", "LiveVideo", "Stage", "export_animation",
           "export_mesh_sequence", "render_results"]
