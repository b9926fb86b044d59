"""The tissue table: what each label of a label volume is.

A JSON file::

    {"tissues": [
      {"label": 1, "name": "femur", "kind": "bone", "order": 12},
      {"label": 30, "name": "semitendinosus", "kind": "muscle", "origin": "hip_bone",
       "insertion": "tibia", "contractile": true, "order": 5},
      {"label": 2, "name": "fat", "kind": "fat", "order": 12}
    ]}

``order`` is the polygon order (rays per slice): 3-8 for muscles (default
from the region's shape), any for bones (default 12), the fat ring's ray count
(default 12). Muscles name their ``origin`` and ``insertion`` bones; the
muscle's upper (proximal, larger z) end rides on the origin bone and its lower
end on the insertion bone. ``contractile`` marks muscles that contract in the
knee-flexion experiment. ``opensim`` (optional) is the muscle's name in
OpenSim's Rajagopal 2016 model, used in exported ``.sto`` files and accepted
in excitation inputs. Muscle architecture (optional, SI): ``max_isometric_force``
(N, F0 of the Hill-type model), ``optimal_fibre_length`` (m), ``pcsa`` (m^2,
physiological cross-section) and ``rest_fibre_length_norm`` (the fibre
length at the volume's pose over the optimal one); a muscle without them
gets F0 = specific tension x its mean cross-section, its belly length at
rest as the optimal fibre length, and 1 (:mod:`hybrid.muscles.fibres`).
``tendon`` (optional) continues a muscle's path past its insertion end:
``[[bone, [x, y, z]], ...]``, points fixed on bones (world coordinates at the
volume's pose, m) through which its force reaches the last one's bone
(:mod:`hybrid.muscles.tendons`); between two of them (or the belly's end and
the first) an entry ``[bone, [x, y, z], radius, [ax, ay, az], [sx, sy, sz]]``
is a cylinder on that bone through the point along the axis, which the path
wraps on the side of the side point ``s`` where it would cut through it
(MuJoCo's wrapping, which MyoLeg's paths use). With a tendon, ``insertion``
names the bone the belly's lower end rides on, or is left out: the end is
then free, a musculotendon junction held by the tissue round it, and the
tendon's last point's bone is the insertion. ``origin_tendon`` is the same
from the belly's upper (origin) end to the origin's attachment (the
gastrocnemii's heads over the back of the knee); ``origin`` may then be
left out.

``mtu_top`` (optional, m): where a belly's upper end rides on its origin
bone over a length (a fleshy origin: the vasti along the femur's shaft),
the height at the volume's pose from which its musculotendon length counts
(``mtu_length`` in results files, OpenSim's MuscleAnalysis ``Length``): a
musculoskeletal model's single origin site on that bone. The belly's path
above it is not counted there; the fibre force and its lengths use the
whole belly either way.

A tendon point or cylinder may move on its bone as a joint turns (OpenSim's
moving path points, a coupled knee's tibia and patella on a hinged one): a
trailing name, ``[bone, [x, y, z], motion]`` or ``[bone, [x, y, z], radius,
[ax, ay, az], [sx, sy, sz], motion]``, names one of the table's
``coupled_motions``::

    "coupled_motions": {"knee_tibia": {"bone": "tibia", "joint": "knee",
        "angles_deg": [-10, -5, 0, ...], "affine": [[a00, ..., a22, b0, b1, b2], ...]}}

where the point at the volume's pose ``p`` sits, in its bone's frame at
that pose, at ``A(q) p + b(q)`` with the joint at ``q``: ``A`` (row-major)
and ``b`` (m) given at the angles (degrees, increasing, 0 among them with
the identity), cubic between them, held beyond them
(:mod:`hybrid.muscles.motions`). The joint is a skeleton joint's name; a
scene that does not move it leaves the points where they are.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import NamedTuple

import numpy as np

from ..elastic.geometry import across_axis

from ..rules import (Choice, Flag, InvalidValue, Maybe, Number, Rule, Vector, Word, check_fields,
                     show)
from ..rules import field as _f

KINDS = ("bone", "muscle", "fat")
#: most rays of one polygon (bone order, fat ring): each costs a ray cast per slice
MAX_RAYS = 64
#: most tissues in one table
MAX_TISSUES = 256
_NAME = Word(100, min_len=1)  # tissue, bone and joint names: also file names
#: most points of one tendon path
MAX_TENDON_POINTS = 16


class TendonPoint(NamedTuple):
    """A tendon's via point: on ``bone`` at ``point`` (m), moving on it as the
    coupled motion ``motion`` says (None: fixed)."""

    bone: str
    point: tuple
    motion: str | None = None


class TendonWrap(NamedTuple):
    """A cylinder a tendon wraps: on ``bone``, through ``centre`` (m) along
    ``axis``, of ``radius`` (m), the path going round on the side of ``side``
    (a point, m); moving on its bone as the coupled motion ``motion`` says
    (None: fixed)."""

    bone: str
    centre: tuple
    radius: float
    axis: tuple
    side: tuple
    motion: str | None = None


#: most samples of one coupled motion
MAX_MOTION_SAMPLES = 200


@dataclasses.dataclass(frozen=True)
class CoupledMotion:
    """Points that move on ``bone`` as ``joint`` turns: at ``angles_deg``, the
    affine map ``affine`` (12 numbers: ``A`` row-major, then ``b`` in m) from
    their place at the volume's pose to their place in the bone's frame
    there."""

    bone: str
    joint: str
    angles_deg: tuple
    affine: tuple

    def to_json(self) -> dict:
        return {"bone": self.bone, "joint": self.joint, "angles_deg": list(self.angles_deg),
                "affine": [list(a) for a in self.affine]}


def _parse_motion(value, where: str) -> CoupledMotion:
    """A :class:`CoupledMotion` from its JSON object; ValueError names the key."""
    if not isinstance(value, dict) or set(value) != {"bone", "joint", "angles_deg", "affine"}:
        raise ValueError(f"{where}: expected an object with exactly 'bone', 'joint', "
                         f"'angles_deg' and 'affine', got {show(value)}")
    bone = _NAME.check(value["bone"], f"{where} bone")
    joint = _NAME.check(value["joint"], f"{where} joint")
    angles = value["angles_deg"]
    if not isinstance(angles, list) or not 4 <= len(angles) <= MAX_MOTION_SAMPLES:
        raise ValueError(f"{where} angles_deg: expected a list of 4 to {MAX_MOTION_SAMPLES} "
                         f"angles (degrees), got {show(angles)}")
    angles = Vector(Number(-360.0, 360.0, unit="deg"), len(angles), increasing=True).check(
        angles, f"{where} angles_deg")
    affine = value["affine"]
    if not isinstance(affine, list) or len(affine) != len(angles):
        raise ValueError(f"{where} affine: expected one entry per angle ({len(angles)}), "
                         f"got {show(affine)}")
    row = Vector(Number(-100.0, 100.0), 12)
    affine = tuple(row.check(a, f"{where} affine[{k}]") for k, a in enumerate(affine))
    if 0.0 not in angles:
        raise ValueError(f"{where} angles_deg: must include 0 (the volume's pose)")
    at0 = np.asarray(affine[angles.index(0.0)])
    if np.abs(at0 - np.concatenate([np.eye(3).ravel(), np.zeros(3)])).max() > 1e-6:
        raise ValueError(f"{where} affine: at 0 deg it must be the identity (A = I, b = 0: "
                         f"the points are given at the volume's pose)")
    return CoupledMotion(bone, joint, angles, affine)


class TendonPath(Rule):
    """A list of 1 to 16 ``[bone, [x, y, z]]`` points (m), with cylinders
    ``[bone, [x, y, z], radius, [ax, ay, az], [sx, sy, sz]]`` between them,
    each with an optional trailing coupled motion's name; a tuple of
    :class:`TendonPoint` and :class:`TendonWrap`."""

    _point = Vector(Number(-100.0, 100.0, unit="m"), 3)
    _radius = Number(1e-4, 1.0, lo_open=True, unit="m")

    def describe(self) -> str:
        return (f"a list of 1 to {MAX_TENDON_POINTS} [bone, [x, y, z]] points (bone a name, "
                f"x, y, z in m), ending with a point, with at most one cylinder "
                f"[bone, [x, y, z], radius, [ax, ay, az], [sx, sy, sz]] before each (the "
                f"side point at least a radius off its axis), each optionally followed by a "
                f"coupled motion's name")

    def __call__(self, value):
        if not isinstance(value, (list, tuple)) or not 1 <= len(value) <= MAX_TENDON_POINTS:
            raise TypeError("")
        out = []
        for p in value:
            if not isinstance(p, (list, tuple)) or len(p) not in (2, 3, 5, 6):
                raise TypeError("")
            motion = _NAME(p[-1]) if len(p) in (3, 6) else None
            if len(p) <= 3:
                out.append(TendonPoint(_NAME(p[0]), self._point(p[1]), motion))
                continue
            if out and isinstance(out[-1], TendonWrap):
                raise ValueError("")  # two cylinders in a row
            w = TendonWrap(_NAME(p[0]), self._point(p[1]), self._radius(p[2]),
                           self._point(p[3]), self._point(p[4]), motion)
            axis = np.asarray(w.axis, float)
            if not np.linalg.norm(axis) > 0:
                raise ValueError("")
            if np.linalg.norm(across_axis(w.side, w.centre, axis)) <= w.radius:
                raise ValueError("")  # a side point inside the cylinder
            out.append(w)
        if isinstance(out[-1], TendonWrap):
            raise ValueError("")
        return tuple(out)


@dataclasses.dataclass(frozen=True)
class Tissue:
    label: int = _f(None, Number(1, 2**31 - 1, integer=True))
    name: str = _f(None, _NAME)
    kind: str = _f(None, Choice(*KINDS))
    order: int | None = _f(None, Maybe(Number(3, MAX_RAYS, integer=True)))
    origin: str | None = _f(None, Maybe(_NAME))
    insertion: str | None = _f(None, Maybe(_NAME))
    contractile: bool = _f(False, Flag())
    # the muscle's name in OpenSim's Rajagopal 2016 model (and MyoLeg), for
    # exported files and excitation inputs; None: no counterpart
    opensim: str | None = _f(None, Maybe(_NAME))
    max_isometric_force: float | None = _f(None, Maybe(Number(0.0, 1e5, lo_open=True, unit="N")))
    optimal_fibre_length: float | None = _f(
        None, Maybe(Number(0.005, 1.0, unit="m")))
    pcsa: float | None = _f(None, Maybe(Number(0.0, 0.1, lo_open=True, unit="m^2")))
    # the normalised fibre length at the volume's pose (the Hill model's
    # operating point there); None: 1 (the pose is the optimal length)
    rest_fibre_length_norm: float | None = _f(None, Maybe(Number(0.3, 1.8)))
    # MuJoCo's muscle curves of the model the table derives from, (lmin,
    # lmax, fpmax, fvmax) (MyoLeg's, F0-weighted over its parts), for
    # [materials] force_curves = "myoleg"; None: none given
    force_curves: tuple | None = _f(None, Maybe(Vector(Number(0.0, 10.0), 4)))
    # the path past the insertion end: points on bones (and cylinders between
    # them), to the attachment
    tendon: tuple | None = _f(None, Maybe(TendonPath()))
    # the same past the origin end, from the belly outward
    origin_tendon: tuple | None = _f(None, Maybe(TendonPath()))
    # m, a height at the volume's pose: the belly's path above it is its
    # fleshy origin along its bone, not counted in the musculotendon length
    # (the reference model's origin site's height); None: the whole belly
    mtu_top: float | None = _f(None, Maybe(Number(-10.0, 10.0, unit="m")))

    @property
    def attachment(self) -> str | None:
        """The bone the muscle's insertion force reaches: its tendon's last
        point's, else its ``insertion``."""
        return self.tendon[-1][0] if self.tendon else self.insertion

    @property
    def origin_attachment(self) -> str | None:
        """The bone the muscle's origin force reaches: its origin tendon's
        last point's, else its ``origin``."""
        return self.origin_tendon[-1][0] if self.origin_tendon else self.origin


#: the voxel sizes a label volume may have, m (10 um to 1 m): the table's
#: ``spacing_m`` and every volume's (:class:`hybrid.anatomy.volume.LabelVolume`)
SPACING_RANGE_M = (1e-5, 1.0)
#: the table's own keys besides ``tissues``
GEOMETRY = {"spacing_m": Vector(Number(*SPACING_RANGE_M, unit="m"), 3),
            "origin_m": Vector(Number(-100.0, 100.0, unit="m"), 3)}


@dataclasses.dataclass(frozen=True)
class TissueTable:
    """The tissues, plus optional volume geometry for ``.npy`` volumes
    (``spacing_m``: slice, row, col pitch; ``origin_m``: x, y, z; metres)."""

    tissues: tuple[Tissue, ...]
    spacing: tuple | None = None
    origin: tuple | None = None
    #: ``{name: CoupledMotion}`` the motions tendon points may follow
    coupled_motions: dict = dataclasses.field(default_factory=dict)

    def by_kind(self, kind: str) -> list[Tissue]:
        return [t for t in self.tissues if t.kind == kind]

    @property
    def bones(self) -> list[Tissue]:
        return self.by_kind("bone")

    @property
    def muscles(self) -> list[Tissue]:
        return self.by_kind("muscle")

    @property
    def fat(self) -> Tissue | None:
        f = self.by_kind("fat")
        return f[0] if f else None

    def get(self, name: str) -> Tissue:
        for t in self.tissues:
            if t.name == name:
                return t
        raise KeyError(f"no tissue named {name!r}; known: {', '.join(t.name for t in self.tissues)}")

    def to_json(self) -> dict:
        rows = []
        for t in self.tissues:
            d = {k: v for k, v in dataclasses.asdict(t).items() if v is not None}
            if t.kind != "muscle":
                d.pop("contractile", None)
            for key in ("tendon", "origin_tendon"):  # entries without a motion: no trailing None
                if key in d:
                    d[key] = [list(e)[:-1] if e[-1] is None else list(e) for e in getattr(t, key)]
            rows.append(d)
        out = {"tissues": rows}
        if self.coupled_motions:
            out["coupled_motions"] = {k: m.to_json() for k, m in self.coupled_motions.items()}
        if self.spacing is not None:
            out["spacing_m"] = list(self.spacing)
        if self.origin is not None:
            out["origin_m"] = list(self.origin)
        return out

    def save(self, path) -> None:
        pathlib.Path(path).write_text(json.dumps(self.to_json(), indent=1) + "\n")


def parse_table(data: dict, source: str = "tissue table") -> TissueTable:
    """Validate a decoded JSON table. ValueError names the entry and the fix."""
    if not isinstance(data, dict) or not isinstance(data.get("tissues"), list):
        raise ValueError(f"{source}: expected an object with a list 'tissues'")
    extra = sorted(set(data) - {"tissues", "coupled_motions", *GEOMETRY})
    if extra:
        raise ValueError(f"{source}: unknown keys {extra}; allowed: tissues, coupled_motions, "
                         f"{', '.join(GEOMETRY)}")
    motions = data.get("coupled_motions", {})
    if not isinstance(motions, dict):
        raise ValueError(f"{source}: coupled_motions must be an object of named motions, "
                         f"got {show(motions)}")
    motions = {_NAME.check(k, f"{source}: coupled_motions key"):
               _parse_motion(v, f"{source}: coupled_motions {k}") for k, v in motions.items()}
    if not 1 <= len(data["tissues"]) <= MAX_TISSUES:
        raise ValueError(f"{source}: 'tissues' must list 1 to {MAX_TISSUES} tissues, got "
                         f"{len(data['tissues'])}")
    geometry = {k: GEOMETRY[k].check(data[k], f"{source}: {k}") for k in GEOMETRY if k in data}
    tissues, labels, names = [], set(), set()
    for i, row in enumerate(data["tissues"]):
        where = f"{source}, entry {i}"
        if not isinstance(row, dict):
            raise ValueError(f"{where}: expected an object, got {show(row)}")
        for key in ("label", "name", "kind"):
            if key not in row:
                raise InvalidValue(key, f"{where}: missing '{key}'")
        t = check_fields(Tissue, row, where)
        where = f"{source}, tissue {t.name!r}"
        if t.label in labels:
            raise ValueError(f"{where}: label {t.label} is used twice")
        if t.name in names:
            raise ValueError(f"{where}: name is used twice")
        if t.kind == "muscle":
            if t.order is not None and t.order > 8:
                raise ValueError(f"{where}: muscle polygons are 3- to 8-gons, got {t.order}")
            if not (t.origin or t.origin_tendon) or not (t.insertion or t.tendon):
                raise ValueError(f"{where}: a muscle needs 'origin' and 'insertion' bones "
                                 f"(either may be left out where its tendon, 'origin_tendon' "
                                 f"or 'tendon', is given)")
            if t.mtu_top is not None and not t.origin:
                raise ValueError(f"{where}: 'mtu_top' is the height of a fleshy origin's "
                                 f"reference site on the bone the belly's upper end rides on; "
                                 f"give the muscle an 'origin' bone or leave 'mtu_top' out")
        elif t.mtu_top is not None:
            raise ValueError(f"{where}: only a muscle has 'mtu_top'; leave it out")
        labels.add(t.label)
        names.add(t.name)
        tissues.append(t)
    table = TissueTable(tuple(tissues), geometry.get("spacing_m"), geometry.get("origin_m"),
                        motions)
    bones = {b.name for b in table.bones}
    for k, m in motions.items():
        if m.bone not in bones:
            raise ValueError(f"{source}: coupled_motions {k}: bone {m.bone!r} is not in the "
                             f"table (bones: {', '.join(sorted(bones))})")
    for m in table.muscles:
        for e in (m.tendon or ()) + (m.origin_tendon or ()):
            if e.motion is None:
                continue
            if e.motion not in motions:
                raise ValueError(f"{source}, muscle {m.name!r}: its tendon names the coupled "
                                 f"motion {e.motion!r}, which coupled_motions does not have "
                                 f"(has: {', '.join(sorted(motions)) or 'none'})")
            if motions[e.motion].bone != e.bone:
                raise ValueError(f"{source}, muscle {m.name!r}: a tendon point on {e.bone!r} "
                                 f"follows {e.motion!r}, which moves points on "
                                 f"{motions[e.motion].bone!r}; put it on that bone")
    for m in table.muscles:
        for end in (m.origin, m.insertion) + tuple(
                p[0] for p in (m.tendon or ()) + (m.origin_tendon or ())):
            if end is not None and end not in bones:
                raise ValueError(f"{source}, muscle {m.name!r}: bone {end!r} is not in the table "
                                 f"(bones: {', '.join(sorted(bones))})")
    if len(table.by_kind("fat")) > 1:
        raise ValueError(f"{source}: at most one fat tissue")
    if not table.bones:
        raise ValueError(f"{source}: needs at least one bone")
    return table


def load_table(path) -> TissueTable:
    from ..outputs import check_input
    path = check_input(path, "tissue table")

    def unique(pairs):  # a key written twice is a mistake, not the last one winning
        keys = [k for k, _ in pairs]
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise ValueError(f"tissue table {path}: key(s) {twice} written twice in one object; "
                             f"give each once")
        return dict(pairs)
    try:
        data = json.loads(path.read_text(encoding="utf-8"), object_pairs_hook=unique)
    except FileNotFoundError:
        raise ValueError(f"tissue table {path} does not exist") from None
    except IsADirectoryError:
        raise ValueError(f"tissue table {path} is a directory; give the JSON file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"tissue table {path} is not valid JSON text: {e}") from None
    return parse_table(data, str(path))
