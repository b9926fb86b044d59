"""What an OpenSim model (``.osim``) names: its coordinates (with their
joint and range) and its muscles.

An ``.osim`` file is XML; this reads it with the standard library, so
checking exported files against a user's model needs no ``opensim``
package. Read: every ``<Coordinate name=...>`` inside a joint of the
``<JointSet>`` (its joint's name, ``<range>`` in radians or metres, as
OpenSim stores it) and every element of the ``<ForceSet>`` whose type ends
in ``Muscle`` (``Millard2012EquilibriumMuscle``, ``DeGrooteFregly2016Muscle``,
``Thelen2003Muscle``, ...).
"""

from __future__ import annotations

import dataclasses
import pathlib
import xml.etree.ElementTree as ET

#: the largest model file read (Rajagopal 2016 with its meshes' names: ~1 MB)
MAX_BYTES = 64 * 2**20


@dataclasses.dataclass(frozen=True)
class Coordinate:
    """One model coordinate: its joint's name and its range (rad or m)."""

    name: str
    joint: str
    range: tuple[float, float]


@dataclasses.dataclass(frozen=True)
class OsimModel:
    """The names an OpenSim model gives its coordinates and muscles."""

    path: pathlib.Path
    name: str
    coordinates: dict          # name -> Coordinate
    muscles: frozenset


def read_osim(path) -> OsimModel:
    """The coordinates and muscles of the model in ``path``, or a
    ``ValueError`` naming the file and what is wrong with it."""
    p = pathlib.Path(path)
    if p.suffix.lower() != ".osim":
        raise ValueError(f"--opensim-model must name an OpenSim model (.osim), got {p.name!r}")
    if not p.is_file():
        raise ValueError(f"--opensim-model {p} does not exist or is not a regular file")
    if p.stat().st_size > MAX_BYTES:
        raise ValueError(f"--opensim-model {p} is larger than {MAX_BYTES // 2**20} MB")
    try:
        root = ET.parse(p).getroot()
    except (ET.ParseError, UnicodeDecodeError, OSError) as e:
        raise ValueError(f"--opensim-model {p} is not readable XML: {e}") from None
    model = root.find("Model") if root.tag == "OpenSimDocument" else None
    if model is None:
        raise ValueError(f"--opensim-model {p} is not an OpenSim model "
                         f"(no <OpenSimDocument><Model>)")
    coordinates = {}
    for jointset in model.iter("JointSet"):
        for joint in jointset.iter():
            if joint.get("name") is None or joint.find("coordinates") is None:
                continue
            for c in joint.find("coordinates").iter("Coordinate"):
                name = c.get("name")
                rng = (c.findtext("range") or "").split()
                try:
                    lo, hi = (float(v) for v in rng)
                except ValueError:
                    lo, hi = float("-inf"), float("inf")
                if name:
                    coordinates[name] = Coordinate(name, joint.get("name"), (lo, hi))
    muscles = frozenset(e.get("name") for fs in model.iter("ForceSet") for e in fs.iter()
                        if e.tag.endswith("Muscle") and e.get("name"))
    return OsimModel(p, model.get("name") or p.stem, coordinates, muscles)
