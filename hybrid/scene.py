"""Scenes: user-editable TOML files choosing components, parameters and outputs.

A scene file has the sections below (every key optional, defaults shown in
the dataclasses). Angles are in degrees in the file (named ``*_deg``); all
else is SI. Every key carries its rule (:mod:`hybrid.rules`: type, shape,
finiteness, range, on the same line as its default) and :func:`check_scene`
adds the checks across keys and the bounds on work (:data:`MAX_STEPS`,
:data:`MAX_ELASTIC_STEPS`, :data:`MAX_FRAMES`). An unknown section, key,
muscle or bone is an error naming it; so is any value a rule refuses.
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

  Muscle and fat cells keep their volume by a constraint projected after
  every step (``volume_constraint = "all"``, :class:`hybrid.elastic.volume.
  VolumeConstraint`). The older soft alternative is a penalty ``kappa / 2
  (V - V0)^2`` per cell with ``kappa = r k / sum_i |dV/dx_i|^2``, ``r =
  muscle_volume_ratio`` / ``fat_volume_ratio`` (default 0: none): the volume
  mode is then r times as stiff as the cell's shape stiffness whatever the
  cell's proportions (a stiffness from a bulk modulus would make thin cells
  arbitrarily stiff and the explicit step arbitrarily small).

  Muscle model (``muscle_model``): ``hill`` (default), a Hill-type fibre
  force along each contracting muscle's path on cells as soft as passive
  muscle (:mod:`hybrid.muscles.fibres`); ``paper``, eq. (4) with the
  contracting cells' modulus below.

  With the ``paper`` model a stiff muscle on 25 mm cells has high elastic modes: the explicit
  integrators' step limit is a CFL bound, ``dt < ~h / sqrt(E / rho)``, about
  0.45 ms for the calibrated hamstrings (0.66 MPa would be the most a 1 ms
  explicit step holds, a fifth of the force). Only those few cells are that
  stiff (58 of the drawn knee's 760; the rest stay below 1,200 rad/s), so the
  paper-model knee scene subcycles just them and the ring of cells sharing their vertices
  (154 cells in all)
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
import functools
import math
import re
import pathlib
import tomllib

from . import data
from .anatomy.render_surfaces import SurfaceSettings
from .anatomy.sources import SOURCES
from .anatomy.sources import source as anatomy_source
from .elastic.integrators import INTEGRATORS
from .solvers import SOLVERS
from .rules import (Choice, Flag, InvalidValue, Maybe, Names, Number, Points, Text, Vector,
                    check_fields, reference_rows, rules_of)
from .rules import field as _f

#: the shipped scenes (:mod:`hybrid.data`)
SCENE_DIR = data.root() / "scenes"

#: bounds on the work a scene can ask for (the message names the limit)
MAX_STEPS = 10_000_000          # duration / dt
MAX_ELASTIC_STEPS = 1_000_000_000  # duration / dt x substeps x stiff_substeps
MAX_FRAMES = 100_000            # results frames (each holds every vertex)

_ANGLE = Number(-180.0, 180.0, unit="deg")
_SECONDS = Number(0.0, 3600.0, unit="s")
_POSITIVE_PA = Number(0.0, 1e9, lo_open=True, unit="Pa")


def _count(lo, hi):
    return Number(lo, hi, integer=True)


#: the render surfaces' rules, one owner (:class:`~hybrid.anatomy.render_surfaces.SurfaceSettings`)
_SURFACE_RULES = rules_of(SurfaceSettings)


@dataclasses.dataclass(frozen=True)
class AnatomySettings:
    # phantom: the drawn one; myoleg: MyoLeg's bones and paths in it
    # (hybrid.anatomy.myoleg, the shipped scenes' default); single_muscle: one muscle
    source: str = _f("phantom", Choice(*SOURCES))
    # use every K-th slice of the label volume (5: ~25 mm apart, as the paper)
    slice_step: int = _f(5, _count(1, 50))
    # rays of the fat ring round the limb in each slice
    fat_rays: int = _f(12, _count(3, 64))
    muscles: object = _f("all", Names(("all", "none")))  # "all", "none" or a list of names
    # build the subcutaneous fat (and the skin, its outer surface)
    fat: bool = _f(True, Flag())
    # shared | bone (every inner fat vertex rides on a bone)
    fat_inner: str = _f("shared", Choice("shared", "bone"))
    # m: vertices of neighbouring tissues closer than this become one shared vertex
    merge_distance: float = _f(0.006, Number(0.0, 0.05, unit="m"))
    # m: bone-shared vertices this close to the hinge's level do not ride
    joint_release: float = _f(0.03, Number(0.0, 0.5, unit="m"))
    # pin (end polygon's centroid pinned to the bone by a spring as stiff as the
    # end cell) | rigid (the end polygon rides on the bone) | auto: rigid for the
    # hill muscle model (a pin as soft as a passive cell would stretch under F0),
    # pin for the paper's
    muscle_ends: str = _f("auto", Choice("auto", "pin", "rigid"))
    # the smooth render surfaces drawn and exported (hybrid.anatomy.render_surfaces):
    # the skin's and each muscle's triangle budgets, and Taubin smoothing passes
    skin_triangles: int = _f(40_000, _SURFACE_RULES["skin_triangles"])
    muscle_triangles: int = _f(2_000, _SURFACE_RULES["muscle_triangles"])
    surface_smoothing: int = _f(10, _SURFACE_RULES["smoothing"])


@dataclasses.dataclass(frozen=True)
class MaterialSettings:
    # physical: moduli and densities from the literature (REFERENCE_DATA.md);
    # paper: the paper's spring constants and node masses (paper_* below)
    preset: str = _f("physical", Choice("physical", "paper"))
    # hill: Hill-type fibre force on passive cells (hybrid.muscles.fibres);
    # paper: eq. (4), the contracting cells' rest shapes shrink
    muscle_model: str = _f("hill", Choice("hill", "paper"))
    # the Hill model's curves: degroote (De Groote 2016, OpenSim's
    # DeGrooteFregly2016Muscle) or myoleg (MuJoCo's piecewise-quadratic
    # curves with each muscle's parameters from the tissue table, MyoLeg's:
    # the peer's muscle, for comparisons; hybrid.muscles.hill)
    force_curves: str = _f("degroote", Choice("degroote", "myoleg"))
    # the paper model's contracting-cell modulus; calibrate: sized so that the
    # muscle reaches its maximum isometric force
    active_modulus_pa: object = _f("calibrate", Choice("calibrate") | _POSITIVE_PA)
    # shape stiffness of passive muscle cells and of fat cells
    passive_modulus_pa: float = _f(3e4, _POSITIVE_PA)
    fat_modulus_pa: float = _f(1e4, _POSITIVE_PA)
    muscle_density: float = _f(1060.0, Number(100.0, 20000.0, unit="kg/m^3"))
    fat_density: float = _f(920.0, Number(100.0, 20000.0, unit="kg/m^3"))
    damping: float = _f(10.0, Number(0.0, 1e4, unit="1/s"))  # mass-proportional
    # what the damping acts on: velocity relative to each vertex's bone (its
    # segment's for free tissue), or the absolute velocity ("world": a drag)
    damping_relative_to: str = _f("bone", Choice("bone", "world"))
    # the cells whose volume a constraint keeps (projected after every step,
    # :class:`hybrid.elastic.volume.VolumeConstraint`): none, muscle, fat or all
    volume_constraint: str = _f("all", Choice("none", "muscle", "fat", "all"))
    # Gauss-Seidel sweeps per step over the muscle cells: 5 keep every muscle
    # cell of the knee within 1.9 % (all cells at 4: 3.8 %, 2: 17 %)
    volume_iterations: int = _f(5, _count(1, 50))
    # the same over the fat cells (the first sweeps take every cell, the last
    # only the muscles'): 3 keep every fat cell within 2 % and save ~10 % of a
    # step against 5 (0.5 %); the tissue contact is swept with the fat
    fat_volume_iterations: int = _f(3, _count(1, 50))
    # a cell within this relative volume error is not updated (0: every cell;
    # 1e-4 saves ~10 % of the knee's step, but runs that differ by round-off,
    # hybrid and pure, then differ by ~that)
    volume_tolerance: float = _f(0.0, Number(0.0, 0.01))
    # over-relaxation of the sweeps (successive over-relaxation: each cell's
    # correction times this, on cells within 30 % of their volume; 1 is
    # Gauss-Seidel). On the MyoLeg-based knee 1.25 with 5 muscle and 3 fat
    # sweeps keeps the volumes as 7 and 4 plain sweeps do (worst muscle cell
    # 2.1 %; plain 5 and 3: 4.4 %); unbounded, 1.3 with 4 and 2 let a fat
    # cell run off (70 %) and 1.5 diverged. Measure before raising it
    volume_relaxation: float = _f(1.0, Number(0.5, 1.9))
    # tissue against tissue (hybrid.elastic.contact.TissueContact): the skin's
    # vertices kept contact_distance off the skin where they were apart at rest
    # (farther than contact_exclude): the back of the thigh on the calf;
    # projected with the volume constraint's sweeps. Off by default: on the
    # phantom's 25 x 33 mm skin quads it leaves folds at the crease
    tissue_contact: bool = _f(False, Flag())
    contact_distance: float = _f(0.003, Number(0.0, 0.05, unit="m"))
    contact_exclude: float = _f(0.04, Number(0.0, 0.5, unit="m"))
    # rad/s: a pair in contact acts as a spring of this frequency on its
    # effective mass (XPBD compliance, implicit: any value is stable)
    contact_frequency: float = _f(2000.0, Number(0.0, 1e7, lo_open=True, unit="rad/s"))
    # m: how far below a surface a vertex is still pushed back out
    contact_depth: float = _f(0.01, Number(0.0, 0.1, lo_open=True, unit="m"))
    # where tissue_contact is on, the fat's vertices (skin included) are also
    # kept contact_bone_distance off the bones (hybrid.elastic.contact.FieldContact:
    # each bone's signed distance on a grid of contact_bone_spacing in its
    # frame); one nearer a bone at rest is kept as far out as it was, one
    # deeper inside than contact_bone_exclude at rest is left to the cells. 1 cm
    # stands for the soft tissue round a bone the anatomy lacks (the popliteal
    # fat pad, the tendons): on the knee held at 125 deg, with the capsule
    # below, 8-12 mm keep every skin vertex out of the skin
    contact_bones: bool = _f(True, Flag())
    contact_bone_distance: float = _f(0.01, Number(0.0, 0.05, unit="m"))
    contact_bone_spacing: float = _f(0.003, Number(0.0005, 0.02, unit="m"))
    contact_bone_exclude: float = _f(0.005, Number(0.0, 0.1, unit="m"))
    # with the bones' contact, a joint's capsule (hybrid.skeleton.wrap.capsule_mesh):
    # a cylinder of contact_capsule_radius round contact_capsule_joint's axis,
    # contact_capsule_half_length each way from its point, fixed on the joint's
    # parent bone, that the fat is kept off as off the bones: the capsule,
    # cruciates and menisci that bridge the femur's intercondylar notch and the
    # gap between femur and tibia behind a flexed knee. 0 = none (knee_flexion
    # sets 1.5 cm: without it the crease's apex row sinks into that gap). The
    # joint: empty for the anatomy's main joint (the knee on the leg)
    contact_capsule_joint: str = _f("", Text(100))
    contact_capsule_radius: float = _f(0.0, Number(0.0, 0.1, unit="m"))
    contact_capsule_half_length: float = _f(0.035, Number(0.0, 0.3, lo_open=True, unit="m"))
    # soft volume term (a penalty) of muscle cells, relative to their shape
    # stiffness; 0: none (the default: the constraint above keeps the volume;
    # the paper-model scene uses 2)
    muscle_volume_ratio: float = _f(0.0, Number(0.0, 100.0))
    # the same volume term for fat cells; 0: none. 10 keeps the knee's fat from
    # inverting (posterior fat J ~0.85) at ~11 % of a step; with the implicit
    # integrator the term is explicit: a large ratio needs a smaller dt
    fat_volume_ratio: float = _f(0.0, Number(0.0, 100.0))
    # preset = "paper": the paper's spring constants and node mass (Table 2)
    paper_muscle_k: float = _f(1e6, Number(0.0, 1e12, lo_open=True, unit="N/m"))
    paper_fat_k: float = _f(5e5, Number(0.0, 1e12, lo_open=True, unit="N/m"))
    paper_node_mass: float = _f(1.0, Number(0.0, 1e3, lo_open=True, unit="kg"))


@dataclasses.dataclass(frozen=True)
class BodySettings:
    # body mass: the segments' mass and inertia (de Leva 1996) scale with it
    mass_kg: float = _f(75.0, Number(20.0, 300.0, unit="kg"))
    gravity: bool = _f(True, Flag())  # 9.81 m/s^2 on bones and tissue
    # the direction of gravity in the leg's frame (z up, y anterior): a posture
    # of the whole leg without moving the hip; (0, -1, 0) is seated (the thigh
    # forward, horizontal; a knee at 90 deg hangs the shank down)
    gravity_direction: tuple = _f((0.0, 0.0, -1.0), Vector(Number(-1.0, 1.0), 3))
    # the joint whose axis carries the condyle wrapping cylinder (on its parent
    # bone; empty: the anatomy's main joint, the knee on the leg)
    wrap_joint: str = _f("", Text(100))
    # m, condyle wrapping cylinder on the wrap joint's axis; 0 = none
    wrap_radius: float = _f(0.045, Number(0.0, 0.2, unit="m"))
    wrap_half_length: float = _f(0.05, Number(0.0, 0.5, lo_open=True, unit="m"))  # along the axis
    # rad/s: contact stiffness m w^2 per vertex (capped at 1/dt)
    wrap_frequency: float = _f(2000.0, Number(0.0, 1e6, lo_open=True, unit="rad/s"))


@dataclasses.dataclass(frozen=True)
class JointSettings:
    """One moving joint, ``[joints.<name>]`` (``hip``, ``knee``, ``ankle`` on the
    leg; the joints a scene does not name are welded at 0)."""

    # deg; left out: the skeleton's (hybrid.skeleton.JOINT_RANGES_DEG)
    range_deg: object = _f(None, Maybe(Vector(_ANGLE, 2, increasing=True)))
    damping: float = _f(0.0, Number(0.0, 1e4, unit="N m s/rad"))  # passive joint damping
    initial_deg: float = _f(0.0, _ANGLE)  # inside range_deg
    # dynamic: the tissue's and gravity's torques move it; kinematic: it follows
    # drive_deg, (t s, angle deg) points (every joint of a scene, or none)
    drive: str = _f("dynamic", Choice("dynamic", "kinematic"))
    drive_deg: tuple = _f(((0.0, 0.0), (1.0, 90.0)), Points(_SECONDS, _ANGLE))
    # an external torque on the joint (a dynamic one), (t s, N m) points,
    # piecewise linear, each end value held beyond it (knee: flexion positive);
    # left out: none
    torque: tuple = _f((), Points(_SECONDS, Number(-1e4, 1e4, unit="N m")))


#: ``[body]`` keys that name a joint's setting, given per joint in ``[joints.<name>]``:
#: the key's pattern (the joint's name as ``J``, where the key has it) -> the setting
MOVED_BODY_KEYS = {r"(?P<J>[a-z]+)_range_deg": "range_deg", r"(?P<J>[a-z]+)_damping": "damping",
                   r"initial_(?P<J>[a-z]+)_deg": "initial_deg", r"drive": "drive",
                   r"drive_deg": "drive_deg"}
MAX_JOINTS = 8


@dataclasses.dataclass(frozen=True)
class ActivationSettings:
    # the muscles the schedule excites: "contractile" (the tissue table's
    # contractile ones), "none" or a list of names
    muscles: object = _f("contractile", Names(("contractile", "none")))
    # the schedule: excitation 0 until start, up to 1 over ramp, held for hold,
    # back to 0 over release
    start: float = _f(0.0, _SECONDS)
    ramp: float = _f(0.05, _SECONDS)
    hold: float = _f(math.inf, Number(0.0, 3600.0, unit="s", inf_ok=True))
    release: float = _f(0.05, _SECONDS)
    # muscle_model = "paper": eq. (4)'s shrink factor per period, down to floor
    # of the rest length
    c: float = _f(0.998, Number(0.0, 1.0, lo_open=True))
    period: float = _f(0.001, Number(1e-6, 10.0, unit="s"))
    floor: float = _f(0.6, Number(0.0, 1.0, lo_open=True))
    # a .sto/.mot/.csv of per-muscle excitations in [0, 1] (columns by muscle or
    # OpenSim name), relative to the scene file; replaces the schedule above
    excitations: str = _f("", Text(1000))
    # activation dynamics of excitation inputs (file or [excitations]), s
    tau_act: float = _f(0.010, Number(1e-4, 1.0, unit="s"))
    tau_deact: float = _f(0.040, Number(1e-4, 1.0, unit="s"))


@dataclasses.dataclass(frozen=True)
class SimulationSettings:
    # hybrid: bones in MuJoCo; pure: the pure elastic reference solver
    solver: str = _f("hybrid", Choice(*SOLVERS))
    # the elastic layer's step: paper (explicit Euler, as the paper),
    # symplectic (semi-implicit Euler) or implicit (backward Euler by projective dynamics)
    integrator: str = _f("symplectic", Choice(*INTEGRATORS))
    dt: float = _f(1e-3, Number(1e-7, 0.1, unit="s"))  # the coupled step
    duration: float = _f(1.0, Number(0.0, 3600.0, lo_open=True, unit="s"))
    substeps: int = _f(1, _count(1, 1000))  # elastic steps per coupled step
    # > 1: symplectic only; the stiff cells are subcycled (multirate)
    stiff_substeps: int = _f(1, _count(1, 1000))
    # the implicit integrator's iterations a step, and its stop: no vertex moved
    # more than implicit_tol (m) in the last one
    implicit_iterations: int = _f(10, _count(1, 1000))
    implicit_tol: float = _f(1e-9, Number(0.0, 1.0, lo_open=True, hi_open=True))
    # iterations of each cell's best-fit rotation (eq. 3) per step
    rotation_iterations: int = _f(2, _count(1, 20))
    # the bones' motion the tissue's riding vertices follow over a step:
    # "extrapolated" (2 v_n - v_n-1, the velocity the bones' semi-implicit
    # Euler step will have; hybrid.simulation), "start" (the step's start
    # velocity: the tissue's inertia then reacts one step late), or "auto"
    # (extrapolated with the explicit integrators, start with the implicit
    # one, whose lag the start velocity's lead offsets)
    riding_velocity: str = _f("auto", Choice("auto", "extrapolated", "start"))
    # force evaluation: auto (numba where installed) | numpy | numba
    backend: str = _f("auto", Choice("auto", "numpy", "numba"))
    # s before t = 0 in which joints starting away from 0 are brought to their
    # initial angles (hybrid.simulation.SimulatorBase.settle; 0: none)
    settle: float = _f(0.3, Number(0.0, 60.0, unit="s"))
    # True: a cell turned inside out (its best fit to its rest shape a
    # reflection and its signed volume not positive) does not stop the run
    allow_inverted: bool = _f(False, Flag())
    # refuse an explicit step past the predicted limit at build time
    check_dt: bool = _f(True, Flag())


@dataclasses.dataclass(frozen=True)
class OutputSettings:
    frame_every: int = _f(10, _count(1, 1_000_000))  # a results frame every K steps


@dataclasses.dataclass(frozen=True)
class MotionSettings:
    # a recorded motion whose coordinates drive the joints they name,
    # kinematically (hybrid.motion): an OpenSim .mot/.sto (degrees or radians as
    # its header says) or a .csv in degrees; a path relative to the scene file;
    # empty: none. The run covers the file's time range unless [simulation]
    # duration is given
    file: str = _f("", Text(1000))
    # the file's signs: rajagopal (knee flexion positive, MyoLeg's) or gait2392
    # (knee flexion negative: gait2392, gait2354, Gait10dof18musc, Hamner's)
    convention: str = _f("rajagopal", Choice("rajagopal", "gait2392"))


SECTIONS = {"anatomy": AnatomySettings, "materials": MaterialSettings, "body": BodySettings,
            "activation": ActivationSettings, "simulation": SimulationSettings,
            "output": OutputSettings, "motion": MotionSettings}
#: the scene file's top-level keys other than sections
TOP_LEVEL = {"name": Text(100, min_len=1), "description": Text(2000)}
#: ``[excitations]``: muscle name (ours or OpenSim's) -> ``[[t s, u], ...]``, u in [0, 1]
EXCITATION_CURVE = Points(_SECONDS, Number(0.0, 1.0))
MAX_EXCITED = 200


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
    motion: MotionSettings = MotionSettings()
    #: ``((muscle, ((t, u), ...)), ...)``: per-muscle excitation curves
    #: (``[excitations]``), driving those muscles through activation dynamics
    excitations: tuple = ()
    #: ``((name, JointSettings), ...)``: the ``[joints]`` the scene moves; empty:
    #: the anatomy's main joint (:attr:`hybrid.anatomy.sources.AnatomySource.main_joint`)
    #: with the default settings
    joints: tuple = ()

    def moving_joints(self) -> tuple:
        """``((name, JointSettings), ...)`` of every joint the scene moves, each
        range filled in (the skeleton's default where the scene leaves it out),
        in the skeleton's order (parents first)."""
        src = anatomy_source(self.anatomy.source)
        known = src.joints
        given = (dict(self.joints) if self.joints else
                 {} if self.motion.file else {src.main_joint: JointSettings()})
        for name, q in self.motion_angles().items():  # driven by the recorded motion
            given[name] = dataclasses.replace(given.get(name, JointSettings()),
                                              drive="kinematic",
                                              initial_deg=float(math.degrees(q[0])))
        return tuple((n, given[n] if given[n].range_deg is not None
                      else dataclasses.replace(given[n], range_deg=tuple(known[n])))
                     for n in known if n in given)

    def recorded_motion(self):
        """The ``[motion]`` file's :class:`hybrid.motion.Motion`, or None."""
        if not self.motion.file:
            return None
        return _read_motion(self.motion.file, self.motion.convention)

    def motion_angles(self) -> dict:
        """``{joint: (n,) rad}`` the recorded motion drives (empty without one),
        each checked inside its joint's range (:func:`hybrid.motion.joint_motions`)."""
        motion = self.recorded_motion()
        if motion is None:
            return {}
        from .motion import joint_motions
        src = anatomy_source(self.anatomy.source)
        scene_ranges = {n: j.range_deg for n, j in self.joints if j.range_deg is not None}
        ranges = {n: scene_ranges.get(n, tuple(r)) for n, r in src.joints.items()}
        return joint_motions(motion, src.coordinates, ranges,
                             f"scene {self.name!r}: [motion] file", src.root_coordinates)

    def moves_root(self) -> bool:
        """Whether the recorded motion moves the skeleton's root (it has one
        of the anatomy's root coordinates, the pelvis': :class:`hybrid.motion.RootMotion`)."""
        motion = self.recorded_motion()
        return motion is not None and any(
            n in motion.angles for n in anatomy_source(self.anatomy.source).root_coordinates)

    def with_motion(self, path, convention: str | None = None,
                    keep_duration: bool = False) -> "Scene":
        """A copy driven by the motion in ``path`` (its joints kinematically,
        :mod:`hybrid.motion`), over the file's time range unless
        ``keep_duration``; checked (the file read) by the scene's rules."""
        motion = dataclasses.replace(self.motion, file=str(pathlib.Path(path).resolve()),
                                     **({"convention": convention} if convention else {}))
        check_fields(MotionSettings, dataclasses.asdict(motion), f"scene {self.name!r}: [motion]")
        scene = dataclasses.replace(self, motion=motion)
        if not keep_duration:
            scene = scene.with_overrides(source=f"scene {self.name!r}: [motion]",
                                         duration=scene.recorded_motion().duration)
        check_scene(scene, f"scene {self.name!r}")
        return scene

    def with_joint(self, name: str, **settings) -> "Scene":
        """A copy with joint ``name``'s settings replaced (it moves from then
        on; the scene's other moving joints as they were), checked by the
        scene's rules."""
        joints = dict(self.moving_joints() if not self.joints else self.joints)
        checked = check_fields(JointSettings, settings, f"scene {self.name!r}: [joints.{name}]")
        joints[name] = dataclasses.replace(joints.get(name, JointSettings()),
                                           **{k: getattr(checked, k) for k in settings})
        scene = dataclasses.replace(self, joints=tuple(joints.items()))
        check_scene(scene, f"scene {self.name!r}")
        return scene

    def joint_or_main(self, name: str) -> str:
        """``name``, or the anatomy's main joint where it is empty (the default
        of ``[body] wrap_joint`` and ``[materials] contact_capsule_joint``)."""
        return name or anatomy_source(self.anatomy.source).main_joint

    def input_files(self) -> dict:
        """What the scene reads besides itself: ``{"[activation] excitations":
        path, "[motion] file": path}`` where it names them (for
        :func:`hybrid.outputs.check_paths`: no output may be one of them)."""
        named = {"[activation] excitations": self.activation.excitations,
                 "[motion] file": self.motion.file}
        return {k: v for k, v in named.items() if v}

    def with_overrides(self, source: str = "command line", **sim) -> "Scene":
        """A copy with ``simulation`` settings replaced (None values ignored),
        checked by the same rules as the file (messages name ``source``).

        Naming an integrator other than ``symplectic`` without a
        ``stiff_substeps`` resets that to 1 (only the symplectic step is multirate).
        """
        sim = {k: v for k, v in sim.items() if v is not None}
        if sim.get("integrator", "symplectic") != "symplectic":
            sim.setdefault("stiff_substeps", 1)
        section = check_fields(SimulationSettings, sim, f"{source}: [simulation]")
        scene = dataclasses.replace(self, simulation=dataclasses.replace(self.simulation, **{
            k: getattr(section, k) for k in sim}))
        check_scene(scene, source)
        return scene

    def with_excitations(self, path) -> "Scene":
        """A copy whose active muscles follow the excitation file ``path``."""
        return dataclasses.replace(self, activation=dataclasses.replace(
            self.activation, excitations=str(pathlib.Path(path).resolve())))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        """Strict JSON (no NaN or Infinity tokens): an infinite value, as in
        ``[activation] hold = inf``, is written as the string ``"inf"``,
        which the rules read back as infinity."""
        return strict_json(self.to_dict())


def strict_json(obj, non_finite="string", **kw) -> str:
    """``json.dumps`` that never writes the NaN/Infinity tokens strict readers reject.

    Non-finite floats become ``"inf"``, ``"-inf"``, ``"nan"`` (``non_finite =
    "string"``) or ``null`` (``"null"``); numpy scalars and arrays become numbers
    and lists.
    """
    import json

    import numpy as np

    def clean(o):
        if isinstance(o, dict):
            return {str(k): clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        if isinstance(o, np.ndarray):
            return clean(o.tolist())
        if isinstance(o, np.generic):
            return clean(o.item())
        if isinstance(o, float) and not math.isfinite(o):
            return None if non_finite == "null" else ("nan" if math.isnan(o) else
                                                      ("inf" if o > 0 else "-inf"))
        if o is None or isinstance(o, (bool, int, float, str)):
            return o
        return str(o)

    return json.dumps(clean(obj), allow_nan=False, **kw)


def check_scene(scene: Scene, source: str) -> None:
    """Checks across keys (each value has passed its own rule already)."""
    def bad(section, key, msg):
        raise InvalidValue(f"[{section}] {key}", f"{source}: [{section}] {key} {msg}")

    b, s = scene.body, scene.simulation
    if scene.excitations:
        if scene.activation.excitations:
            raise InvalidValue("[excitations]", f"{source}: [excitations] and [activation] "
                               f"excitations are both given; keep one")
        if scene.activation.muscles != "contractile":
            bad("activation", "muscles", "and [excitations] are both given: the "
                "excitations name the active muscles")
        from .anatomy import source_muscles
        known = source_muscles(scene.anatomy.source)
        unknown = [m for m, _ in scene.excitations if m not in known]
        if unknown:
            bad("excitations", unknown[0], f"names no muscle of the {scene.anatomy.source} "
                f"anatomy; muscles (or their OpenSim names): {', '.join(sorted(known))}")
    known = anatomy_source(scene.anatomy.source).joints
    unknown = [n for n, _ in scene.joints if n not in known]
    if unknown:
        raise InvalidValue(f"[joints.{unknown[0]}]", f"{source}: [joints.{unknown[0]}] names no "
                           f"joint of the {scene.anatomy.source} anatomy; its joints: "
                           f"{', '.join(known)}")
    if sum(v * v for v in b.gravity_direction) < 0.25:
        bad("body", "gravity_direction", f"= {list(b.gravity_direction)} is not a direction; "
            f"give a unit vector, e.g. [0, 0, -1]")
    if b.wrap_radius > 0 and scene.joint_or_main(b.wrap_joint) not in known:
        bad("body", "wrap_joint", f"= {b.wrap_joint!r} names no joint of the "
            f"{scene.anatomy.source} anatomy; its joints: {', '.join(known)}")
    mat = scene.materials
    if (mat.contact_capsule_radius > 0
            and scene.joint_or_main(mat.contact_capsule_joint) not in known):
        bad("materials", "contact_capsule_joint", f"= {mat.contact_capsule_joint!r} names no "
            f"joint of the {scene.anatomy.source} anatomy; its joints: {', '.join(known)}")
    recorded = scene.motion_angles()  # (its own checks: in range, naming a joint)
    for name, j in scene.moving_joints():
        sec = "joints." + name
        lo, hi = j.range_deg
        if name in recorded:
            if j.torque:
                bad(sec, "torque", "acts on a dynamic joint only; the [motion] drives this one")
            continue
        if not lo <= j.initial_deg <= hi:
            bad(sec, "initial_deg", f"= {j.initial_deg:g} is outside range_deg "
                f"[{lo:g}, {hi:g}]; move it inside the range")
        if j.drive == "kinematic" and j.torque:
            bad(sec, "torque", "acts on a dynamic joint only; this one is driven kinematically")
        if j.drive == "kinematic":
            out = [q for _, q in j.drive_deg if not lo <= q <= hi]
            if out:
                bad(sec, "drive_deg", f"has angles {out} outside range_deg [{lo:g}, {hi:g}]")
    drives = {j.drive for _, j in scene.moving_joints()}
    if scene.moves_root():
        free = [n for n, j in scene.moving_joints() if j.drive == "dynamic"]
        if free:
            raise InvalidValue("[motion] file", f"{source}: the motion moves the pelvis, and "
                               f"[joints.{free[0]}] is dynamic: a free joint under a moving "
                               f"root is not supported; drive it too (a column for it in the "
                               f"file), or leave it out of [joints] (welded at 0)")
        if s.solver != "hybrid":
            bad("simulation", "solver", f"= {s.solver!r} keeps the skeleton's root fixed, and "
                f"the motion moves the pelvis; use solver = 'hybrid', or a motion file "
                f"without pelvis columns")
    if recorded and len(drives) > 1:
        free = [n for n, j in scene.moving_joints() if j.drive == "dynamic"]
        raise InvalidValue("[motion] file", f"{source}: the motion drives "
                           f"{', '.join(recorded)} kinematically, and [joints.{free[0]}] is "
                           f"dynamic: a free joint among driven ones is not supported; drive "
                           f"it too (a column for it in the file), or leave it out of [joints] "
                           f"(welded at 0)")
    if len(drives) > 1:
        raise InvalidValue("[joints]", f"{source}: [joints] mixes kinematic and dynamic drives; "
                           f"drive every joint kinematically or none (a kinematic joint among "
                           f"free ones is not supported)")
    if scene.materials.muscle_model == "hill" and scene.anatomy.muscle_ends == "pin":
        bad("anatomy", "muscle_ends", "= 'pin' needs muscle_model = 'paper': a pin as stiff "
            "as a passive end cell would stretch under the Hill model's F0; use 'rigid' or "
            "'auto'")
    if s.stiff_substeps > 1 and s.integrator != "symplectic":
        bad("simulation", "stiff_substeps",
            f"> 1 (multirate) needs integrator = 'symplectic', not {s.integrator!r}; set "
            f"stiff_substeps = 1 or use substeps")
    if s.duration < s.dt:
        bad("simulation", "duration", f"= {s.duration:g} s is shorter than one step "
            f"(dt = {s.dt:g} s)")
    steps = s.duration / s.dt
    if steps > MAX_STEPS:
        bad("simulation", "duration", f"/ dt = {steps:.3g} steps is more than the limit of "
            f"{MAX_STEPS:,}; shorten the run or take a larger dt")
    if (s.duration + s.settle) / s.dt > MAX_STEPS:  # the settling steps before t = 0 too
        bad("simulation", "settle", f"+ duration over dt = {(s.duration + s.settle) / s.dt:.3g} "
            f"steps is more than the limit of {MAX_STEPS:,}; shorten settle or take a "
            f"larger dt")
    if steps * s.substeps * s.stiff_substeps > MAX_ELASTIC_STEPS:
        bad("simulation", "substeps", f"x stiff_substeps x duration / dt = "
            f"{steps * s.substeps * s.stiff_substeps:.3g} elastic steps is more than the limit "
            f"of {MAX_ELASTIC_STEPS:,}")
    frames = steps / scene.output.frame_every
    if frames > MAX_FRAMES:
        bad("output", "frame_every", f"= {scene.output.frame_every} gives {frames:.3g} frames, "
            f"more than the limit of {MAX_FRAMES:,}; raise frame_every")


def parse_scene(data: dict, source: str = "scene", base_dir=None) -> Scene:
    """A :class:`Scene` from decoded TOML; every key checked (:mod:`hybrid.rules`);
    a relative ``[motion] file`` is found in ``base_dir`` (default: here)."""
    data = dict(data)
    top = {k: TOP_LEVEL[k].check(data.pop(k), f"{source}: {k}") for k in list(data)
           if k in TOP_LEVEL}
    curves = _excitation_curves(data.pop("excitations", {}), source)
    joints = _joints(data.pop("joints", {}), source)
    unknown = sorted(set(data) - set(SECTIONS), key=str)
    if unknown:
        raise InvalidValue(unknown[0], f"{source}: unknown section(s) {unknown}; known: "
                                       f"{', '.join(list(SECTIONS) + ['joints', 'excitations'] + list(TOP_LEVEL))}")
    _moved_body_keys(data, source)
    parts = {sec: check_fields(SECTIONS[sec], value, f"{source}: [{sec}]")
             for sec, value in data.items()}
    motion = parts.pop("motion", MotionSettings())
    scene = Scene(name=top.get("name", pathlib.Path(source).stem),
                  description=top.get("description", ""), excitations=curves, joints=joints,
                  **parts)
    check_scene(scene, source)
    if motion.file:
        path = pathlib.Path(motion.file)
        if not path.is_absolute():
            path = pathlib.Path(base_dir or ".") / path
        given = data.get("simulation", {})
        try:
            scene = scene.with_motion(path, motion.convention,
                                      keep_duration=isinstance(given, dict) and "duration" in given)
        except ValueError as e:
            raise InvalidValue("[motion] file", f"{source}: {str(e).split(': ', 1)[-1]}") \
                from None
    return scene


def _moved_body_keys(data: dict, source: str) -> None:
    """Refuse a joint's setting given in ``[body]`` (:data:`MOVED_BODY_KEYS`),
    saying where it goes."""
    body = data.get("body", {})
    if not isinstance(body, dict):
        return
    for key in body:
        for pattern, setting in MOVED_BODY_KEYS.items():
            m = re.fullmatch(pattern, str(key))
            if m is None:
                continue
            joint = m.groupdict().get("J")
            if joint is None:
                anatomy = data.get("anatomy", {})
                name = anatomy.get("source") if isinstance(anatomy, dict) else None
                try:
                    joint = anatomy_source(name or AnatomySettings().source).main_joint
                except ValueError:
                    joint = "<name>"
            raise InvalidValue(f"[body] {key}", f"{source}: [body] {key} is a joint's setting: "
                               f"give it as {setting} in [joints.{joint}]")


def _excitation_curves(data, source: str) -> tuple:
    """``[excitations]`` checked: a table of muscle name -> curve."""
    where = f"{source}: [excitations]"
    if not isinstance(data, dict):
        raise InvalidValue("[excitations]", f"{where} must be a table of muscle = "
                                            f"[[t, u], ...] curves")
    if len(data) > MAX_EXCITED:
        raise InvalidValue("[excitations]", f"{where}: at most {MAX_EXCITED} muscles")
    return tuple((name, EXCITATION_CURVE.check(curve, f"{where} {name}"))
                 for name, curve in data.items())


def _joints(data, source: str) -> tuple:
    """``[joints]`` checked: a table of joint name -> ``[joints.<name>]`` table."""
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise InvalidValue("[joints]", f"{source}: [joints] must hold one [joints.<name>] table "
                                       f"per moving joint ([joints.<name>])")
    if len(data) > MAX_JOINTS:
        raise InvalidValue("[joints]", f"{source}: [joints]: at most {MAX_JOINTS} joints")
    return tuple((name, check_fields(JointSettings, value, f"{source}: [joints.{name}]"))
                 for name, value in data.items())


def _read_motion(path: str, convention: str):
    """:func:`hybrid.motion.read_motion`, read once per file version and convention."""
    p = pathlib.Path(path)
    try:
        st = p.stat()
        stamp = (st.st_mtime_ns, st.st_size)
    except OSError:
        stamp = None
    return _read_motion_cached(str(p), convention, stamp)


@functools.lru_cache(maxsize=16)
def _read_motion_cached(path: str, convention: str, stamp):
    from .motion import read_motion
    return read_motion(path, convention, "[motion] file")


def list_scenes() -> dict[str, str]:
    """Shipped scene name -> one-line description."""
    out = {}
    for p in sorted(data.scene_dir().glob("*.toml")):
        out[p.stem] = load_scene(p).description
    return out


def load_scene(name_or_path) -> Scene:
    """A shipped scene by name, or a scene file by path."""
    p = pathlib.Path(name_or_path)
    if p.suffix.lower() != ".toml":
        scenes = data.scene_dir()
        shipped = scenes / f"{name_or_path}.toml"
        if not shipped.exists():
            names = ", ".join(sorted(q.stem for q in scenes.glob("*.toml")))
            raise ValueError(f"unknown scene {name_or_path!r}; shipped scenes: {names} "
                             f"(or give a path to a .toml file)")
        p = shipped
    from .outputs import check_input
    check_input(p, "scene file")
    if not p.exists():
        raise ValueError(f"scene file {p} does not exist")
    if not p.is_file():
        raise ValueError(f"scene file {p} is not a file")
    try:
        table = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"scene file {p} is not valid TOML text: {e}") from None
    scene = parse_scene(table, str(p), base_dir=p.parent)
    ex = scene.activation.excitations
    if ex and not pathlib.Path(ex).is_absolute():  # relative to the scene file
        scene = scene.with_excitations(p.parent / ex)
    return scene


def scene_reference() -> str:
    """The scene-file key reference (markdown), generated from the rules and
    comments of the settings' fields, so it cannot drift from the code
    (``python scripts/scene_reference.py`` writes ``docs/scene_keys.md``)."""
    def table(cls) -> list[str]:
        out = ["| key | default | must be | what it is |", "|---|---|---|---|"]
        for key, default, rule, doc in reference_rows(cls):
            cells = (f"`{key}`", f"`{default}`", rule, doc)
            out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        return out

    lines = ["# Scene files: every key", "",
             "Generated from `hybrid/scene.py` by `python scripts/scene_reference.py` "
             "(a test checks that this file is current). A scene is a TOML file; every "
             "key is optional and checked when it is read (`hybrid/rules.py`): an "
             "unknown key or a value outside its rule is refused with one line naming "
             "it. Angles are in degrees (keys ending `_deg`), everything else SI.", "",
             "Top level: " + ", ".join(f"`{k}` ({r.describe()})" for k, r in TOP_LEVEL.items())
             + ".", ""]
    for name, cls in SECTIONS.items():
        lines += [f"## [{name}]", "", *table(cls), ""]
    lines += ["## [joints.NAME]", "", (JointSettings.__doc__ or "").split("\n\n")[0]
              .replace("\n   ", "").replace("\n", " ").strip(), "", *table(JointSettings), "",
              "## [excitations]", "",
              f"`MUSCLE = [[t, u], ...]` per muscle (ours or OpenSim's name), at most "
              f"{MAX_EXCITED} muscles: {EXCITATION_CURVE.describe()}. The named muscles "
              f"follow these excitations through activation dynamics "
              f"(`[activation] tau_act`, `tau_deact`).", ""]
    return "\n".join(lines)
