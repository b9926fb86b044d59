"""Tissues from slice images: label volumes -> polygons -> tissue cells.

``load_volume`` + ``load_table`` read a segmentation (the shipped phantom is
one: ``phantom_paths()``); ``build_tissues`` turns it into a
:class:`TissueModel`, which finalizes into the elastic layer's cell model.
"""

from .build import BuildSettings, build_tissues, stack_mesh
from .phantom import make_phantom, phantom_paths
from .polygon import PolygonError
from .table import Tissue, TissueTable, load_table, parse_table
from .sources import SOURCES, AnatomySource, source
from .tissue import PAPER_COUNTS, TissueModel
from .volume import LabelVolume, load_volume


def source_paths(name: str):
    """``(label volume, tissue table)`` paths of a shipped anatomy source
    (``phantom``, ``myoleg``; ``()`` for one built in code: :mod:`.sources`)."""
    return source(name).paths()


def load_phantom(settings: BuildSettings = BuildSettings(), name: str = "phantom") -> TissueModel:
    """Build the tissue model of a shipped phantom."""
    return source(name).tissues(settings)


__all__ = ["AnatomySource", "BuildSettings", "LabelVolume", "PAPER_COUNTS", "PolygonError",
           "SOURCES", "Tissue", "TissueModel", "TissueTable", "build_tissues", "load_phantom",
           "load_table", "load_volume", "make_phantom", "parse_table", "phantom_paths", "source",
           "source_muscles", "source_paths", "source_table", "stack_mesh"]


def source_table(name: str) -> TissueTable:
    """The tissue table of a scene's anatomy source (nothing built)."""
    return source(name).table()


def source_muscles(name: str) -> set:
    """The muscle names (and OpenSim names) of a scene's anatomy source,
    from its tissue table alone (nothing built)."""
    table = source_table(name)
    return {t.name for t in table.muscles} | {t.opensim for t in table.muscles if t.opensim}
