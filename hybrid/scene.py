"""Scenes: user-editable TOML files choosing components, parameters and outputs.

A scene file has the sections below (every key optional, defaults shown in
the dataclasses). Angles are in degrees in the file (named ``*_deg``); all
else is SI. An unknown section, key, muscle or bone is an error naming it.
Shipped scenes live in ``hybrid/scenes/``; ``hybrid scenes`` lists them.

Material presets:

* ``physical`` (default): cell masses from tissue densities (muscle 1060,
  fat 920 kg/m^3; REFERENCE_DATA) and cell volumes; each cell's stiffness from
  a tissue modulus ``E`` scaled by its size, ``k = 4 E V / (n h^2)`` (V the
  cell's volume, h its height along the limb, n its vertex count, so n/2 on
  an end face: a chain of prisms under uniaxial strain ``eps`` then pulls on
  its end with ``E A eps``, ``A = V / h``).
  Passive muscle 30 kPa (relaxed muscle: shear 3-15 kPa, Young's ~3x), fat
  10 kPa (1-25 kPa). Contracting muscles: ``active_modulus_pa =
  "calibrate"`` (the default) picks the modulus at which the contracting
  muscles, held isometric at the rest-length floor, pull with their summed
  maximum isometric force (hamstrings: Ward 2009 PCSA x 61 N/cm^2, 690 + 310 +
  1120 + 290 = 2410 N; other muscles: 61 N/cm^2 x their cross-section): about
  3.2 MPa on the phantom. The modulus used is in the results file.

  Muscle cells also keep their volume: each stores ``kappa / 2 (V - V0)^2``
  (:mod:`hybrid.elastic.volume`) with ``kappa = r k / sum_i |dV/dx_i|^2``,
  ``r = muscle_volume_ratio`` (default 2): the volume mode is then r times as
  stiff as the cell's shape stiffness whatever the cell's proportions (a
  stiffness from a bulk modulus would make thin cells arbitrarily stiff and
  the explicit step arbitrarily small).

  A stiff muscle on 25 mm cells has fast elastic modes: the explicit
  integrators' step limit is a CFL bound, ``dt < ~h / sqrt(E / rho)``, about
  0.45 ms for the calibrated hamstrings (0.66 MPa would be the most a 1 ms
  explicit step holds, a fifth of the force). Only those few cells are that
  stiff (58 of the knee's 760; the rest stay below 700 rad/s), so the shipped
  knee scene subcycles just them and the ring of cells sharing their vertices
  (``[simulation] stiff_substeps``, a multirate symplectic step:
  :class:`hybrid.elastic.integrators.MultirateSymplectic`; the choice of cells:
  :func:`hybrid.elastic.partition.stiff_cells`); ``substeps`` subdivides the
  whole step instead. ``backend`` picks the force kernels (numba where
  installed, or the numpy reference: :mod:`hybrid.elastic.kernels`).
* ``paper``: Table 2 literally: k = 1e6 (muscle) and 5e5 (fat) N/m, 1 kg per
  node (cell-vertex slot).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import tomllib

SCENE_DIR = pathlib.Path(__file__).resolve().parent / "scenes"


@dataclasses.dataclass(frozen=True)
class AnatomySettings:
    source: str = "phantom"  # phantom | single_muscle
    slice_step: int = 5
    fat_rays: int = 12
    muscles: object = "all"  # "all", "none" or a list of names
    fat: bool = True
    fat_inner: str = "shared"  # shared | bone (every inner fat vertex rides on a bone)
    merge_distance: float = 0.006
    joint_release: float = 0.03  # m: bone-shared vertices this close to the hinge's level do not ride
    muscle_ends: str = "pin"  # pin (end polygon's centroid pinned to the bone) | rigid (it rides)


@dataclasses.dataclass(frozen=True)
class MaterialSettings:
    preset: str = "physical"  # physical | paper
    active_modulus_pa: object = "calibrate"  # a number, or "calibrate"
    passive_modulus_pa: float = 3e4
    fat_modulus_pa: float = 1e4
    muscle_density: float = 1060.0
    fat_density: float = 920.0
    damping: float = 10.0  # 1/s, mass-proportional
    muscle_volume_ratio: float = 2.0  # volume term of muscle cells, relative to their shape stiffness; 0: none
    paper_muscle_k: float = 1e6
    paper_fat_k: float = 5e5
    paper_node_mass: float = 1.0


@dataclasses.dataclass(frozen=True)
class BodySettings:
    mass_kg: float = 75.0
    knee_range_deg: tuple = (-5.0, 135.0)
    knee_damping: float = 0.0
    initial_knee_deg: float = 0.0
    drive: str = "dynamic"  # dynamic | kinematic
    drive_deg: tuple = ((0.0, 0.0), (1.0, 90.0))  # kinematic: (t s, angle deg) points
    gravity: bool = True
    wrap_radius: float = 0.045  # m, condyle wrapping cylinder on the hinge axis; 0 = none
    wrap_half_length: float = 0.05  # m, along the axis
    wrap_frequency: float = 2000.0  # rad/s: contact stiffness m w^2 per vertex (capped at 1/dt)


@dataclasses.dataclass(frozen=True)
class ActivationSettings:
    muscles: object = "contractile"  # "contractile", "none" or a list of names
    start: float = 0.0
    ramp: float = 0.05
    hold: float = math.inf
    release: float = 0.05
    c: float = 0.998
    period: float = 0.001
    floor: float = 0.6


@dataclasses.dataclass(frozen=True)
class SimulationSettings:
    solver: str = "hybrid"  # hybrid | pure
    integrator: str = "symplectic"
    dt: float = 1e-3
    duration: float = 1.0
    substeps: int = 1
    stiff_substeps: int = 1  # > 1: symplectic only; the stiff cells are subcycled (multirate)
    implicit_iterations: int = 10
    implicit_tol: float = 1e-9
    rotation_iterations: int = 2
    backend: str = "auto"  # force evaluation: auto (numba where installed) | numpy | numba
    allow_inverted: bool = False  # True: a cell turned inside out does not stop the run
    check_dt: bool = True  # refuse an explicit step past the predicted limit at build time


@dataclasses.dataclass(frozen=True)
class OutputSettings:
    frame_every: int = 10


SECTIONS = {"anatomy": AnatomySettings, "materials": MaterialSettings, "body": BodySettings,
            "activation": ActivationSettings, "simulation": SimulationSettings,
            "output": OutputSettings}


@dataclasses.dataclass(frozen=True)
class Scene:
    name: str
    description: str = ""
    anatomy: AnatomySettings = AnatomySettings()
    materials: MaterialSettings = MaterialSettings()
    body: BodySettings = BodySettings()
    activation: ActivationSettings = ActivationSettings()
    simulation: SimulationSettings = SimulationSettings()
    output: OutputSettings = OutputSettings()

    def with_overrides(self, **sim) -> "Scene":
        """A copy with ``simulation`` settings replaced (None values ignored).

        Naming an integrator other than ``symplectic`` without a
        ``stiff_substeps`` resets that to 1 (only the symplectic step is multirate).
        """
        sim = {k: v for k, v in sim.items() if v is not None}
        if sim.get("integrator", "symplectic") != "symplectic":
            sim.setdefault("stiff_substeps", 1)
        return dataclasses.replace(self, simulation=_section(
            "simulation", {**dataclasses.asdict(self.simulation), **sim}, self.name))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _reject_unknown(given, known, what: str, where: str = "") -> None:
    """A clear error naming the keys of ``given`` not in ``known``."""
    unknown = set(given) - set(known)
    if unknown:
        raise ValueError(f"{what} {sorted(unknown)}{where}; known: {', '.join(known)}")


def _section(name: str, data: dict, source: str):
    cls = SECTIONS[name]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    _reject_unknown(data, sorted(fields), f"{source}: unknown key(s)", f" in [{name}]")
    out = {}
    for key, value in data.items():
        default = fields[key].default
        if isinstance(default, bool) and not isinstance(value, bool):
            raise ValueError(f"{source}: [{name}] {key} must be true or false")
        if isinstance(default, (int, float)) and not isinstance(default, bool):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{source}: [{name}] {key} must be a number, got {value!r}")
            if isinstance(default, int) and not float(value).is_integer():
                raise ValueError(f"{source}: [{name}] {key} must be an integer, got {value!r}")
            value = type(default)(value)
        if isinstance(default, tuple):
            value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        out[key] = value
    obj = cls(**out)
    _check_section(name, obj, source)
    return obj


def _check_section(name, obj, source):
    def bad(msg):
        raise ValueError(f"{source}: [{name}] {msg}")

    if name == "anatomy":
        if obj.source not in ("phantom", "single_muscle"):
            bad(f"source must be 'phantom' or 'single_muscle', got {obj.source!r}")
        if obj.fat_inner not in ("shared", "bone"):
            bad("fat_inner must be 'shared' or 'bone'")
        if obj.muscle_ends not in ("pin", "rigid"):
            bad("muscle_ends must be 'pin' or 'rigid'")
        if not (obj.muscles in ("all", "none") or isinstance(obj.muscles, (list, tuple))):
            bad("muscles must be 'all', 'none' or a list of muscle names")
    elif name == "materials":
        if obj.preset not in ("physical", "paper"):
            bad(f"preset must be 'physical' or 'paper', got {obj.preset!r}")
        if obj.active_modulus_pa != "calibrate" and not (
                isinstance(obj.active_modulus_pa, (int, float)) and obj.active_modulus_pa > 0):
            bad("active_modulus_pa must be a positive number or 'calibrate'")
        for k in ("passive_modulus_pa", "fat_modulus_pa", "muscle_density", "fat_density",
                  "paper_muscle_k", "paper_fat_k", "paper_node_mass"):
            if not getattr(obj, k) > 0:
                bad(f"{k} must be positive")
        if not obj.damping >= 0:
            bad("damping must be >= 0 (1/s)")
        if not obj.muscle_volume_ratio >= 0:
            bad("muscle_volume_ratio must be >= 0")
    elif name == "body":
        lo, hi = obj.knee_range_deg
        if not lo < hi:
            bad("knee_range_deg must be [low, high] with low < high")
        if obj.drive not in ("dynamic", "kinematic"):
            bad("drive must be 'dynamic' or 'kinematic'")
        if not obj.mass_kg > 0:
            bad("mass_kg must be positive")
        ts = [p[0] for p in obj.drive_deg]
        if len(ts) < 1 or any(b <= a for a, b in zip(ts, ts[1:])):
            bad("drive_deg must be (time, angle) points with increasing times")
    elif name == "activation":
        if not (obj.muscles in ("contractile", "none") or isinstance(obj.muscles, (list, tuple))):
            bad("muscles must be 'contractile', 'none' or a list of muscle names")
    elif name == "simulation":
        from .elastic import INTEGRATORS
        if obj.solver not in ("hybrid", "pure"):
            bad(f"solver must be 'hybrid' or 'pure', got {obj.solver!r}")
        if obj.integrator not in INTEGRATORS:
            bad(f"integrator must be one of {', '.join(INTEGRATORS)}, got {obj.integrator!r}")
        if not obj.dt > 0:
            bad("dt must be positive (s)")
        if not obj.duration > 0:
            bad("duration must be positive (s)")
        if obj.substeps < 1:
            bad("substeps must be >= 1")
        if obj.backend not in ("auto", "numpy", "numba"):
            bad(f"backend must be 'auto', 'numpy' or 'numba', got {obj.backend!r}")
        if obj.stiff_substeps < 1:
            bad("stiff_substeps must be >= 1")
        if obj.stiff_substeps > 1 and obj.integrator != "symplectic":
            bad(f"stiff_substeps > 1 (multirate) needs integrator = 'symplectic', not "
                f"{obj.integrator!r}; set stiff_substeps = 1 or use substeps")
    elif name == "output":
        if obj.frame_every < 1:
            bad("frame_every must be >= 1")


def parse_scene(data: dict, source: str = "scene") -> Scene:
    data = dict(data)
    name = data.pop("name", pathlib.Path(source).stem)
    description = data.pop("description", "")
    _reject_unknown(data, list(SECTIONS), f"{source}: unknown section(s)")
    parts = {}
    for sec, value in data.items():
        if not isinstance(value, dict):
            raise ValueError(f"{source}: [{sec}] must be a table")
        parts[sec] = _section(sec, value, source)
    return Scene(name=name, description=description, **parts)


def list_scenes() -> dict[str, str]:
    """Shipped scene name -> one-line description."""
    out = {}
    for p in sorted(SCENE_DIR.glob("*.toml")):
        out[p.stem] = load_scene(p).description
    return out


def load_scene(name_or_path) -> Scene:
    """A shipped scene by name, or a scene file by path."""
    p = pathlib.Path(name_or_path)
    if p.suffix != ".toml":
        shipped = SCENE_DIR / f"{name_or_path}.toml"
        if not shipped.exists():
            names = ", ".join(sorted(q.stem for q in SCENE_DIR.glob("*.toml")))
            raise ValueError(f"unknown scene {name_or_path!r}; shipped scenes: {names} "
                             f"(or give a path to a .toml file)")
        p = shipped
    if not p.exists():
        raise ValueError(f"scene file {p} does not exist")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"scene file {p} is not valid TOML: {e}") from None
    return parse_scene(data, str(p))
