"""The lower-limb skeleton of the phantom: bodies, joints, inertia.

Bodies: ``hip_bone`` (fixed to the world), ``femur`` (hip hinge), ``tibia``
(knee hinge; carries the fibula's mesh), ``patella`` (welded to the femur, so
the quadriceps do not cross the knee; welded to the tibia instead, the
passive quadriceps' cells stretched round the front of the knee and the knee
scene diverged at 0.41 s, 101 degrees), ``foot`` (ankle hinge). Hinge axes
are medial-lateral (x). Positive knee angle = flexion (the foot moves
posteriorly), so the knee axis is -x; positive hip angle = flexion, positive
ankle angle = dorsiflexion: OpenSim's signs for ``hip_flexion_r``,
``knee_angle_r`` and ``ankle_angle_r`` (Rajagopal 2016), the names the
exported files use.

Inertia: de Leva (1996) male segments between the phantom's joint centres:
thigh (hip-knee) on the femur, shank (knee-ankle) on the tibia, foot
(heel-toe) on the foot. Soft tissue that the elastic layer integrates (its
free vertices' lumped masses) is taken off the segment whose region it lies
in (below the knee: shank; below the ankle: foot; otherwise thigh), see
:func:`hybrid.skeleton.inertia.split_mass`. Vertices that ride on a bone are
kinematic: their mass is the bone's, inside the de Leva numbers.
"""

from __future__ import annotations

import numpy as np

from ..anatomy.phantom import LANDMARKS
from .inertia import DEFAULT_BODY_MASS, SegmentInertia, segment, split_mass
from .mjcf import BodyDef, JointDef

#: default knee range, degrees: slight hyperextension to deep flexion
#: (REFERENCE_DATA: AAOS 0-135 deg, up to ~10 deg hyperextension is normal)
KNEE_RANGE_DEG = (-5.0, 135.0)
HIP_RANGE_DEG = (-30.0, 120.0)
ANKLE_RANGE_DEG = (-50.0, 30.0)
#: the leg's hinges and their default ranges, degrees (a scene's ``[joints]``
#: names some of them and may narrow or widen the range)
JOINT_RANGES_DEG = {"hip": HIP_RANGE_DEG, "knee": KNEE_RANGE_DEG, "ankle": ANKLE_RANGE_DEG}
#: each hinge's OpenSim coordinate (its name in motion files and exports)
JOINT_COORDINATES = {"hip": "hip_flexion_r", "knee": "knee_angle_r", "ankle": "ankle_angle_r"}
#: motion files' sign conventions: coordinate -> the factor that turns the
#: file's angle into ours (``rajagopal``: Rajagopal 2016's and MyoLeg's, knee
#: flexion positive; ``gait2392``: gait2392, gait2354, Gait10dof18musc and
#: Hamner 2010's, knee flexion negative)
MOTION_CONVENTIONS = {"rajagopal": {}, "gait2392": {"knee_angle_r": -1.0, "knee_angle_l": -1.0}}
#: the pelvis's coordinates in a gait lab's motion (the ground-to-pelvis joint
#: of OpenSim's models), in the order those models apply them: kind and axis
#: in this frame (x right, y forward, z up: OpenSim's ground X forward, Y up,
#: Z right turned into it; the rotations body-fixed, tilt then list then
#: rotation; the translations the pelvis origin's in the ground); the leg's
#: root, the hip bone, follows them (:class:`hybrid.motion.RootMotion`)
ROOT_COORDINATES = {"pelvis_tilt": ("rotation", (1.0, 0.0, 0.0)),
                    "pelvis_list": ("rotation", (0.0, 1.0, 0.0)),
                    "pelvis_rotation": ("rotation", (0.0, 0.0, 1.0)),
                    "pelvis_tx": ("translation", (0.0, 1.0, 0.0)),
                    "pelvis_ty": ("translation", (0.0, 0.0, 1.0)),
                    "pelvis_tz": ("translation", (1.0, 0.0, 0.0))}
#: the right hip's centre (the root body's origin) in the pelvis frame, m, in
#: this frame's axes, by the motion's model family: Rajagopal 2016's (MyoLeg's
#: ``femur_r`` in its ``pelvis``: OpenSim (-0.0563, -0.0785, 0.0773)) and
#: gait2392's (Gait10dof18musc's too: (-0.0707, -0.0661, 0.0835))
ROOT_IN_PELVIS = {"rajagopal": (0.0773, -0.0563, -0.0785),
                  "gait2392": (0.0835, -0.0707, -0.0661)}
#: the angles each joint's moment arms are reported at, deg (knee flexion, hip
#: flexion, ankle dorsiflexion positive; ``hybrid report moment-arms``)
REPORT_ANGLES_DEG = {"knee": tuple(range(0, 121, 15)), "hip": tuple(range(-15, 91, 15)),
                     "ankle": tuple(range(-40, 21, 10))}
#: the joint a scene moves when it names none, and where the condyles' wrapping
#: cylinder and the joint capsule sit unless the scene says otherwise
MAIN_JOINT = "knee"
#: what a positive angle of each is (OpenSim's signs)
JOINT_POSITIVE = {"hip": "flexion", "knee": "flexion", "ankle": "dorsiflexion"}
#: Rajagopal 2016's joint that holds the pelvis' six coordinates (the states' paths)
RAJAGOPAL_ROOT_JOINT = "ground_pelvis"
#: the coordinates our hinges export as, with Rajagopal 2016's joint of each
#: (``/jointset/J/C``) and its range, degrees (MyoLeg's, which are Rajagopal's):
#: what an OpenSim export is checked against when no model is given
RAJAGOPAL_COORDINATES = {"hip_flexion_r": ("hip_r", (-30.0, 120.0)),
                         "knee_angle_r": ("walker_knee_r", (0.0, 120.0)),
                         "ankle_angle_r": ("ankle_r", (-40.0, 30.0))}

#: which body each phantom bone's mesh and riding vertices belong to
BONE_BODY = {"hip_bone": "hip_bone", "femur": "femur", "patella": "patella",
             "tibia": "tibia", "fibula": "tibia", "foot": "foot"}


#: the leg's segments (:func:`segment_of`'s 0, 1, 2) and the body of each
SEGMENTS = ("thigh", "shank", "foot")
SEGMENT_BODY = ("femur", "tibia", "foot")


def segment_of(z: np.ndarray, landmarks=LANDMARKS) -> np.ndarray:
    """``(n,)`` 0 thigh, 1 shank, 2 foot for heights ``z`` (m)."""
    return np.where(z < landmarks["ankle"][2], 2, np.where(z < landmarks["knee"][2], 1, 0))


def leg_bodies(bone_names, body_mass: float = DEFAULT_BODY_MASS, joints=None, soft_mass=None,
               soft_com=None, landmarks=LANDMARKS, axes=None) -> tuple[list[BodyDef], dict]:
    """Body definitions of the leg.

    Args:
        bone_names: bone names present (meshes).
        joints: joint name -> ``(range_deg, damping N m s/rad)`` for the joints
            whose range or damping differ from the defaults
            (:data:`JOINT_RANGES_DEG`, no damping).
        axes: joint name -> ``(3,)`` world axis for the joints whose axis is
            not the phantom's (hip and ankle +x, knee -x): the MyoLeg-based
            phantom's are MyoLeg's (:data:`hybrid.anatomy.myoleg.AXES`).
        soft_mass: ``(3,)`` kg of free soft tissue in thigh, shank, foot.
        soft_com: ``(3, 3)`` their centres of mass, m.

    Returns:
        ``(bodies, info)``; ``info`` has the de Leva segments and the bone
        bodies' shares, for documentation and the pure reference solver.
    """
    hip, knee, ankle = (np.asarray(landmarks[k], float) for k in ("hip", "knee", "ankle"))
    segs = [segment("thigh", hip, knee, body_mass), segment("shank", knee, ankle, body_mass),
            segment("foot", landmarks["heel"], landmarks["toe"], body_mass)]
    soft_mass = np.zeros(3) if soft_mass is None else np.asarray(soft_mass, float)
    soft_com = np.array([s.com for s in segs]) if soft_com is None else np.asarray(soft_com)
    bone = [split_mass(s, m, c) for s, m, c in zip(segs, soft_mass, soft_com)]
    names = set(bone_names)

    def meshes(body):
        return tuple(sorted(n for n, b in BONE_BODY.items() if b == body and n in names))

    given = dict(joints or {})
    unknown = sorted(set(given) - set(JOINT_RANGES_DEG))
    if unknown:
        raise ValueError(f"unknown joint(s) {unknown}; the leg has {', '.join(JOINT_RANGES_DEG)}")

    def joint(name, axis):
        rng, damping = given.get(name, (JOINT_RANGES_DEG[name], 0.0))
        axis = tuple(float(v) for v in (axes or {}).get(name, axis))
        return JointDef(name, axis, tuple(rng), float(damping),
                        opensim=JOINT_COORDINATES[name])

    x = (1.0, 0.0, 0.0)
    bodies = [
        BodyDef("hip_bone", None, tuple(hip), meshes("hip_bone"), None),
        BodyDef("femur", "hip_bone", tuple(hip), meshes("femur"), bone[0],
                joint("hip", x)),
        BodyDef("tibia", "femur", tuple(knee), meshes("tibia"), bone[1],
                joint("knee", (-1.0, 0.0, 0.0))),
        BodyDef("patella", "femur", tuple(knee), meshes("patella"),
                SegmentInertia(1e-4, knee + [0, 0.04, 0.03], 1e-9 * np.eye(3))),
        BodyDef("foot", "tibia", tuple(ankle), meshes("foot"), bone[2],
                joint("ankle", x)),
    ]
    info = {"segments": dict(zip(SEGMENTS, segs)),
            "bones": dict(zip(SEGMENTS, bone)),
            "soft_mass": soft_mass}
    return bodies, info
