"""Tissues from slice images: label volumes -> polygons -> tissue cells.

``load_volume`` + ``load_table`` read a segmentation (the shipped phantom is
one: ``phantom_paths()``); ``build_tissues`` turns it into a
:class:`TissueModel`, which finalizes into the elastic layer's cell model.
"""

from .build import BuildSettings, build_tissues, stack_mesh
from .phantom import make_phantom, phantom_paths
from .polygon import PolygonError
from .table import Tissue, TissueTable, load_table, parse_table
from .tissue import PAPER_COUNTS, TissueModel
from .volume import LabelVolume, load_volume


def source_paths(source: str):
    """``(label volume, tissue table)`` paths of a shipped anatomy source:
    ``phantom`` (drawn) or ``myoleg`` (:mod:`hybrid.anatomy.myoleg`)."""
    if source == "myoleg":
        from .myoleg import myoleg_phantom_paths
        return myoleg_phantom_paths()
    return phantom_paths()


def load_phantom(settings: BuildSettings = BuildSettings(), source: str = "phantom") -> TissueModel:
    """Build the tissue model of a shipped phantom (generated on first use)."""
    vol, tab = source_paths(source)
    return build_tissues(load_volume(vol), load_table(tab), settings)


__all__ = ["BuildSettings", "LabelVolume", "PAPER_COUNTS", "PolygonError", "Tissue",
           "TissueModel", "TissueTable", "build_tissues", "load_phantom", "load_table",
           "load_volume", "make_phantom", "parse_table", "phantom_paths", "source_muscles",
           "source_paths", "source_table", "stack_mesh"]


def source_table(source: str) -> TissueTable:
    """The tissue table of a scene's anatomy source (nothing built)."""
    if source in ("phantom", "myoleg"):
        return load_table(source_paths(source)[1])
    from .synthetic import single_muscle_volume
    return single_muscle_volume()[1]


def source_muscles(source: str) -> set:
    """The muscle names (and OpenSim names) of a scene's anatomy source,
    from its tissue table alone (nothing built)."""
    table = source_table(source)
    return {t.name for t in table.muscles} | {t.opensim for t in table.muscles if t.opensim}
