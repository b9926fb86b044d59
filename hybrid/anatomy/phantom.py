"""The shipped lower-limb phantom: a synthetic label volume of one right leg.

The Visible Human images the paper used cannot ship, so the project draws its
own: every structure is a stack of ellipses whose centre and radii are
interpolated between keyframes along the limb, with muscle cross-sections
tapering toward their ends. Bones are painted first; every other pixel inside the skin goes to the muscle
whose ellipse it lies deepest in (smallest normalised distance), so muscles
meet along smooth borders and stay star-shaped about their centres; fat fills everything else
inside the skin, so its outer boundary is the skin.

Geometry (adult male, sizes after de Leva 1996 mean segment lengths: thigh
0.422 m, shank 0.440 m; REFERENCE_DATA.md):

* z is up; ankle joint centre at z = 0.08 m, knee joint centre at 0.52 m,
  hip joint centre at 0.94 m; the volume runs from 0.03 m (calcaneus) to
  1.02 m (iliac level), slices every 5 mm, pixels of 1 mm.
* x is lateral (right limb), y anterior.
* Positions follow the compartments of a cross-sectional atlas (e.g. Gray's
  Anatomy; the Visible Human Male cross-sections): quadriceps anterior,
  hamstrings posterior, adductors medial in the thigh; femoral condyles and
  the patella at the knee; in the shank the tibia anteromedial and
  subcutaneous, the fibula posterolateral, the anterior compartment (tibialis
  anterior, extensor digitorum longus), the lateral compartment (peronei) and
  the posterior compartment (gastrocnemius heads, soleus, deep flexors).

Simplifications (stated, not hidden): cross-sections are ellipses; tendons
and the iliotibial tract are not drawn, so a muscle ends where its belly does
and rides on the bone nearest that end (tensor fasciae latae on the femur;
gastrocnemius and soleus end in a thin Achilles portion above the calcaneus
and ride on the foot); the patella is one bone body; the hip bone is only the
part within the slices.

Generation is deterministic (no randomness at all).
"""

from __future__ import annotations

import pathlib

import numpy as np
from scipy import ndimage

from .table import Tissue, TissueTable
from .volume import LabelVolume

Z0, Z1, DZ = 0.03, 1.02, 0.005  # m

#: joint centres and foot end points of the phantom, world frame, m: the hip
#: centre is the femoral head's, the knee's lies midway between the femoral
#: condyles at the joint line, the ankle's at the talar dome
LANDMARKS = {
    "hip": (-0.005, -0.002, 0.94),
    "knee": (0.0, 0.0, 0.52),
    "ankle": (0.0, 0.0, 0.08),
    "heel": (0.0, -0.055, 0.03),
    "toe": (0.0, 0.2, 0.03),
}
PIXEL = 0.001  # m
HALF = 0.125  # m, half-width of the image
Z_ANKLE, Z_KNEE, Z_HIP = 0.08, 0.52, 0.94

# keyframes: (z m, cx mm, cy mm, rx mm, ry mm); x lateral, y anterior
BONES = {
    "hip_bone": [(0.86, -25, -35, 14, 14), (0.91, -20, -30, 18, 18), (0.935, -15, -5, 22, 30),
                 (0.97, -10, -5, 30, 30), (1.02, -5, -10, 38, 30)],
    "femur": [(0.525, 0, 0, 38, 28), (0.56, 0, 0, 36, 27), (0.60, 2, 5, 16, 15),
              (0.85, 8, 2, 15, 15), (0.88, 15, 0, 20, 18), (0.915, 5, 0, 20, 18),
              (0.94, -5, -2, 22, 22), (0.955, -6, -2, 16, 16)],
    "patella": [(0.53, 0, 40, 16, 8), (0.555, 0, 42, 22, 10), (0.585, 0, 40, 14, 7)],
    "tibia": [(0.09, -5, 5, 22, 20), (0.12, -5, 10, 16, 16), (0.45, -5, 10, 18, 20),
              (0.48, -2, 5, 34, 26), (0.52, 0, 0, 38, 28)],
    "fibula": [(0.07, 30, -5, 10, 9), (0.10, 28, -8, 8, 7), (0.46, 28, -12, 8, 8),
               (0.49, 28, -12, 11, 10)],
    "foot": [(0.03, 0, -15, 25, 42), (0.085, 0, -10, 22, 30)],
}

# (name, origin, insertion, contractile, order, keyframes)
MUSCLES = [
    ("biceps_femoris_long", "hip_bone", "fibula", True, 6,
     [(0.455, 30, -16, 8, 7), (0.50, 34, -24, 10, 9), (0.56, 36, -32, 16, 14), (0.70, 26, -48, 19, 16),
      (0.84, -10, -48, 14, 12), (0.865, -18, -45, 9, 8)]),
    ("biceps_femoris_short", "femur", "fibula", True, 5,
     [(0.465, 28, -14, 7, 6), (0.55, 30, -18, 12, 10), (0.66, 24, -24, 12, 10),
      (0.74, 18, -22, 8, 7)]),
    ("semimembranosus", "hip_bone", "tibia", True, 6,
     [(0.455, -18, -16, 8, 7), (0.50, -22, -24, 10, 9), (0.56, -24, -30, 20, 16), (0.70, -18, -40, 18, 14),
      (0.83, -22, -40, 10, 9), (0.86, -24, -38, 7, 6)]),
    ("semitendinosus", "hip_bone", "tibia", True, 5,
     [(0.44, -30, -4, 6, 5), (0.52, -40, -30, 9, 8), (0.66, -20, -62, 14, 12),
      (0.83, -12, -58, 12, 10), (0.865, -22, -48, 8, 7)]),
    ("rectus_femoris", "hip_bone", "patella", False, 6,
     [(0.59, 2, 52, 12, 7), (0.70, 5, 55, 22, 15), (0.86, 8, 52, 18, 13), (0.93, 10, 45, 10, 8)]),
    ("vastus_lateralis", "femur", "patella", False, 7,
     [(0.57, 30, 30, 12, 8), (0.66, 44, 14, 20, 24), (0.80, 42, 8, 18, 24), (0.89, 32, 0, 12, 14)]),
    ("vastus_medialis", "femur", "patella", False, 6,
     [(0.56, -30, 22, 12, 10), (0.62, -36, 20, 20, 18), (0.74, -32, 18, 14, 14),
      (0.80, -24, 14, 8, 8)]),
    ("vastus_intermedius", "femur", "patella", False, 5,
     [(0.60, 2, 28, 14, 6), (0.72, 8, 26, 18, 9), (0.84, 10, 26, 16, 8)]),
    ("sartorius", "hip_bone", "tibia", False, 4,
     [(0.46, -30, 8, 6, 5), (0.52, -42, -14, 8, 6), (0.62, -48, 5, 9, 7), (0.76, -42, 40, 10, 7),
      (0.90, 30, 60, 9, 6), (0.935, 45, 45, 7, 5)]),
    ("gracilis", "hip_bone", "tibia", False, 4,
     [(0.47, -36, -6, 6, 5), (0.55, -56, -12, 8, 7), (0.72, -66, -10, 10, 8),
      (0.87, -48, -10, 8, 7)]),
    ("adductor_longus", "hip_bone", "femur", False, 5,
     [(0.70, -20, 18, 8, 7), (0.78, -38, 24, 16, 12), (0.87, -38, 26, 14, 12),
      (0.90, -34, 24, 9, 8)]),
    ("adductor_brevis", "hip_bone", "femur", False, 5,
     [(0.76, -14, 6, 7, 6), (0.82, -32, 2, 13, 11), (0.89, -40, 4, 9, 8)]),
    ("adductor_magnus", "hip_bone", "femur", False, 7,
     [(0.57, -20, -6, 10, 8), (0.66, -42, -18, 22, 20), (0.80, -44, -20, 24, 20),
      (0.88, -34, -28, 14, 12)]),
    ("pectineus", "hip_bone", "femur", False, 4,
     [(0.83, -14, 18, 7, 6), (0.87, -26, 28, 12, 9), (0.915, -30, 28, 10, 8)]),
    ("tensor_fasciae_latae", "hip_bone", "femur", False, 4,
     [(0.80, 62, 18, 8, 6), (0.87, 64, 24, 13, 9), (0.96, 55, 28, 10, 8)]),
    ("gluteus_maximus", "hip_bone", "femur", False, 8,
     [(0.84, 40, -50, 14, 10), (0.89, 20, -68, 40, 18), (0.96, 0, -72, 52, 20),
      (1.015, -10, -68, 45, 18)]),
    ("gluteus_medius", "hip_bone", "femur", False, 6,
     [(0.91, 48, -10, 12, 12), (0.96, 50, -22, 22, 16), (1.015, 35, -28, 28, 18)]),
    ("gluteus_minimus", "hip_bone", "femur", False, 5,
     [(0.915, 36, 4, 9, 8), (0.96, 32, 10, 16, 9), (1.005, 22, 16, 14, 8)]),
    ("iliopsoas", "hip_bone", "femur", False, 6,
     [(0.84, -8, 14, 8, 7), (0.90, -22, 36, 16, 14), (0.97, -25, 40, 20, 14),
      (1.015, -20, 42, 20, 14)]),
    ("gastrocnemius_medial", "femur", "tibia", False, 6,
     [(0.13, -8, -46, 5, 4), (0.24, -14, -52, 14, 10), (0.38, -20, -52, 22, 14),
      (0.50, -18, -34, 14, 11), (0.56, -16, -28, 9, 8)]),
    ("gastrocnemius_lateral", "femur", "tibia", False, 5,
     [(0.13, 8, -46, 5, 4), (0.26, 12, -52, 12, 9), (0.38, 20, -50, 18, 12),
      (0.50, 22, -32, 12, 10), (0.56, 18, -26, 8, 7)]),
    ("soleus", "tibia", "tibia", False, 7,
     [(0.11, 0, -34, 6, 5), (0.20, 0, -34, 24, 8), (0.32, 2, -32, 32, 11), (0.44, 6, -26, 20, 8)]),
    ("tibialis_anterior", "tibia", "tibia", False, 5,
     [(0.11, 5, 28, 6, 5), (0.20, 12, 26, 10, 8), (0.36, 16, 24, 12, 10), (0.46, 16, 20, 9, 8)]),
    ("extensor_digitorum_longus", "fibula", "fibula", False, 4,
     [(0.11, 16, 22, 5, 4), (0.24, 30, 14, 7, 6), (0.44, 32, 10, 7, 6)]),
    ("peroneus_longus", "fibula", "fibula", False, 5,
     [(0.20, 42, -14, 6, 5), (0.32, 44, -6, 10, 9), (0.46, 40, -4, 9, 8)]),
    ("peroneus_brevis", "fibula", "fibula", False, 4,
     [(0.09, 36, -18, 5, 4), (0.18, 40, -20, 8, 6), (0.28, 40, -20, 7, 6)]),
    ("tibialis_posterior", "tibia", "tibia", False, 5,
     [(0.13, -8, -12, 5, 4), (0.24, 10, -12, 9, 7), (0.42, 12, -12, 9, 7)]),
    ("flexor_digitorum_longus", "tibia", "tibia", False, 4,
     [(0.11, -16, -14, 5, 4), (0.22, -20, -14, 8, 6), (0.38, -20, -12, 7, 6)]),
]

SKIN = [(0.03, 0, -10, 40, 58), (0.085, 0, -10, 38, 42), (0.12, 0, -10, 36, 48),
        (0.24, 4, -16, 46, 58), (0.38, 4, -18, 56, 66), (0.46, 4, -10, 58, 60),
        (0.52, 0, 0, 56, 56), (0.58, 0, 2, 56, 62), (0.68, -2, 0, 74, 72),
        (0.80, -2, -2, 84, 80), (0.88, 2, -6, 88, 86), (0.96, 4, -10, 90, 90),
        (1.02, 2, -12, 88, 88)]

FAT_LABEL = 1
FAT_MIN = 0.006  # m, thinnest subcutaneous fat over muscle
FAT_RAYS = 12
BONE_ORDER = 12


def _interp(keys, z):
    """Ellipse (cx, cy, rx, ry) in metres at height z, or None outside the keyframes."""
    zs = np.array([k[0] for k in keys])
    if z < zs[0] - 1e-9 or z > zs[-1] + 1e-9:
        return None
    vals = np.array([k[1:] for k in keys], float)
    return np.array([np.interp(z, zs, vals[:, i]) for i in range(4)]) * 1e-3


#: muscle keyframe radii are those of the belly cores; drawn this much larger,
#: the muscles fill the limb as in the atlas (overlaps resolved by priority)
MUSCLE_SCALE = 1.6


def _taper(keys, z):
    """Muscle radius factor: MUSCLE_SCALE in the belly, falling to 60 % of it at the ends."""
    z0, z1 = keys[0][0], keys[-1][0]
    u = (z - z0) / (z1 - z0)
    return MUSCLE_SCALE * (0.6 + 0.4 * np.sin(np.pi * np.clip(u, 0.0, 1.0)) ** 0.5)


def _star_shaped(region: np.ndarray, samples: int = 24) -> np.ndarray:
    """The part of a region seen from its centre: pixels whose segment to the
    centre stays inside. Pixels cut off (behind a bone, round a corner) become
    fat, so every muscle region gives a simple ray polygon."""
    rows, cols = np.nonzero(region)
    c = np.array([cols.mean(), rows.mean()])
    if not region[int(round(c[1])), int(round(c[0]))]:
        r, q = np.unravel_index(np.argmax(ndimage.distance_transform_edt(region)), region.shape)
        c = np.array([q, r], float)
    t = np.linspace(0.0, 1.0, samples)[None, :]
    sc = np.rint(c[0] + (cols[:, None] - c[0]) * t).astype(int)
    sr = np.rint(c[1] + (rows[:, None] - c[1]) * t).astype(int)
    keep = region[sr, sc].all(axis=1)
    out = np.zeros_like(region)
    out[rows[keep], cols[keep]] = True
    return out


def _star_region(region: np.ndarray) -> np.ndarray:
    """:func:`_star_shaped` until it no longer changes (the centroid moves as
    pixels are cut)."""
    for _ in range(10):
        cut = _star_shaped(region)
        if cut.sum() == region.sum():
            break
        region = cut
    return cut


#: the phantom's muscles in OpenSim's Rajagopal 2016 model (MyoLeg uses the
#: same names); muscles that Rajagopal splits into several (adductor magnus,
#: the glutei, iliopsoas) or lacks (pectineus) have none
OPENSIM_NAMES = {
    "biceps_femoris_long": "bflh_r", "biceps_femoris_short": "bfsh_r",
    "semimembranosus": "semimem_r", "semitendinosus": "semiten_r",
    "rectus_femoris": "recfem_r", "vastus_lateralis": "vaslat_r",
    "vastus_medialis": "vasmed_r", "vastus_intermedius": "vasint_r", "sartorius": "sart_r",
    "gracilis": "grac_r", "adductor_longus": "addlong_r", "adductor_brevis": "addbrev_r",
    "tensor_fasciae_latae": "tfl_r", "gastrocnemius_medial": "gasmed_r",
    "gastrocnemius_lateral": "gaslat_r", "soleus": "soleus_r", "tibialis_anterior": "tibant_r",
    "extensor_digitorum_longus": "edl_r", "peroneus_longus": "perlong_r",
    "peroneus_brevis": "perbrev_r", "tibialis_posterior": "tibpost_r",
    "flexor_digitorum_longus": "fdl_r",
}

#: architecture where the literature lists it (REFERENCE_DATA.md): F0 of
#: Rajagopal 2016 (N), optimal fibre length (m) and PCSA (m^2) of Ward 2009
ARCHITECTURE = {
    "biceps_femoris_long": dict(max_isometric_force=1313.0, optimal_fibre_length=0.0976,
                                pcsa=11.3e-4),
    "biceps_femoris_short": dict(max_isometric_force=557.0, optimal_fibre_length=0.1103,
                                 pcsa=5.1e-4),
    "semimembranosus": dict(max_isometric_force=2201.0, optimal_fibre_length=0.0690,
                            pcsa=18.4e-4),
    "semitendinosus": dict(max_isometric_force=591.0, optimal_fibre_length=0.1930,
                           pcsa=4.8e-4),
}
#: the muscles the multi-joint scenes drive, as MyoLeg has them (myo-sim's
#: Rajagopal 2016 model: F0 its actuators' ``gainprm[2]``, the optimal fibre
#: length and the normalised fibre length at the standing pose from MuJoCo's
#: muscle normalisation; iliopsoas: iliacus + psoas, F0-weighted):
#: :func:`hybrid.anatomy.myoleg.hill_architecture` computes them and
#: ``tests/test_myoleg.py`` checks these against it
MYOLEG_ARCHITECTURE = {
    "rectus_femoris": (2211.57, 0.1707, 0.619), "vastus_lateralis": (5318.07, 0.1726, 0.755),
    "vastus_medialis": (2423.69, 0.0968, 0.726), "vastus_intermedius": (1759.46, 0.1730, 0.804),
    "gastrocnemius_medial": (2237.29, 0.0746, 1.301),
    "gastrocnemius_lateral": (1318.66, 0.0701, 1.294), "soleus": (5322.19, 0.0440, 1.047),
    "tibialis_anterior": (1152.86, 0.0683, 0.958), "iliopsoas": (2362.82, 0.1126, 1.073)}
ARCHITECTURE.update({
    name: dict(max_isometric_force=f0, optimal_fibre_length=l_opt, rest_fibre_length_norm=l0)
    for name, (f0, l_opt, l0) in MYOLEG_ARCHITECTURE.items()})

#: the patella's centre and the tibial tuberosity, world at the standing pose, m
PATELLA_CENTRE = (0.0, 0.042, 0.555)
TIBIAL_TUBEROSITY = (0.0, 0.031, 0.470)
#: tendon paths past the bellies (:mod:`hybrid.muscles.tendons`): the
#: quadriceps from their patellar end over the patella, which the path takes
#: as moving with the tibia (its centre a point on the tibia: the patellar
#: ligament rigid), to the tuberosity; so they cross the knee, while their
#: bellies end on the patella welded to the femur (cells riding on a patella
#: that moved with the tibia stretched round the knee and diverged)
TENDONS = {name: (("tibia", PATELLA_CENTRE), ("tibia", TIBIAL_TUBEROSITY))
           for name in ("rectus_femoris", "vastus_lateralis", "vastus_medialis",
                        "vastus_intermedius")}
#: the Achilles tendon's insertion on the calcaneus (the foot), world, m
CALCANEUS = (0.0, -0.048, 0.05)
#: the triceps surae's bellies end on the tibia (their lower end rides on it),
#: the Achilles tendon takes their force on to the calcaneus: a belly end
#: riding on the foot above the ankle turned into the ankle axis as the foot
#: plantarflexed (the soleus' moment arm fell from 3.3 cm to 0 at 28 deg)
TENDONS.update({name: (("foot", CALCANEUS),) for name in (
    "gastrocnemius_medial", "gastrocnemius_lateral", "soleus")})
#: the other muscles crossing the ankle end on the tibia or fibula too, their
#: tendons over the ankle (a via point where a retinaculum or a malleolus
#: holds them) to the foot: the drawn phantom's estimates, world, m
TENDONS.update({
    "tibialis_anterior": (("tibia", (0.0, 0.040, 0.09)), ("foot", (-0.01, 0.06, 0.045))),
    "extensor_digitorum_longus": (("tibia", (0.015, 0.040, 0.09)),
                                  ("foot", (0.01, 0.12, 0.035))),
    "peroneus_longus": (("fibula", (0.03, -0.02, 0.07)), ("foot", (0.0, 0.05, 0.03))),
    "peroneus_brevis": (("fibula", (0.03, -0.02, 0.07)), ("foot", (0.035, 0.03, 0.035))),
    "tibialis_posterior": (("tibia", (-0.02, -0.02, 0.075)), ("foot", (-0.02, 0.03, 0.035))),
    "flexor_digitorum_longus": (("tibia", (-0.022, -0.022, 0.075)),
                                ("foot", (0.0, 0.13, 0.03))),
})


def phantom_table() -> TissueTable:
    rows = [Tissue(FAT_LABEL, "fat", "fat", order=FAT_RAYS)]
    for i, name in enumerate(BONES):
        rows.append(Tissue(10 + i, name, "bone", order=BONE_ORDER))
    for i, (name, origin, insertion, contractile, order, _) in enumerate(MUSCLES):
        rows.append(Tissue(20 + i, name, "muscle", order=order, origin=origin,
                           insertion=insertion, contractile=contractile,
                           opensim=OPENSIM_NAMES.get(name), tendon=TENDONS.get(name),
                           **ARCHITECTURE.get(name, {})))
    return TissueTable(tuple(rows))


def make_phantom() -> tuple[LabelVolume, TissueTable]:
    """Generate the phantom label volume and its tissue table (deterministic)."""
    table = phantom_table()
    zs = np.round(np.arange(Z0, Z1 + DZ / 2, DZ), 6)
    n = int(round(2 * HALF / PIXEL)) + 1
    coords = -HALF + PIXEL * np.arange(n)
    yy, xx = np.meshgrid(coords, coords, indexing="ij")  # rows -> y, cols -> x
    labels = np.zeros((len(zs), n, n), np.uint8)
    for k, z in enumerate(zs):
        sl = labels[k]
        skin = _interp(SKIN, z)
        inside = ((xx - skin[0]) / skin[2]) ** 2 + ((yy - skin[1]) / skin[3]) ** 2 <= 1.0
        for t in table.bones:
            e = _interp(BONES[t.name], z)
            if e is not None:
                m = ((xx - e[0]) / e[2]) ** 2 + ((yy - e[1]) / e[3]) ** 2 <= 1.0
                m &= inside & (sl == 0)
                if m.any():
                    sl[_star_region(m)] = t.label
        # muscles: each pixel goes to the muscle whose ellipse it is deepest in
        # (smallest normalised distance), so regions meet along smooth borders
        # and stay star-shaped about their centres
        best = np.full(sl.shape, 1.0)
        owner = np.zeros(sl.shape, np.uint8)
        for i, m in enumerate(MUSCLES):
            keys = m[5]
            e = _interp(keys, z)
            if e is None:
                continue
            f = _taper(keys, z)
            # keep the centre well under the fat layer (the keyframes are coarse)
            u = np.hypot((e[0] - skin[0]) / (skin[2] - FAT_MIN), (e[1] - skin[1]) / (skin[3] - FAT_MIN))
            if u > 0.8:
                e[:2] = skin[:2] + (e[:2] - skin[:2]) * (0.8 / u)
            d = ((xx - e[0]) / (e[2] * f)) ** 2 + ((yy - e[1]) / (e[3] * f)) ** 2
            win = d <= best
            best[win] = d[win]
            owner[win] = 20 + i
        # muscles stay under a subcutaneous fat layer at least FAT_MIN thick
        under = (((xx - skin[0]) / (skin[2] - FAT_MIN)) ** 2
                 + ((yy - skin[1]) / (skin[3] - FAT_MIN)) ** 2 <= 1.0)
        free = under & (sl == 0)
        owner[~free] = 0
        for label in np.unique(owner[owner > 0]):
            sl[_star_region(owner == label)] = label
        sl[inside & (sl == 0)] = FAT_LABEL
    volume = LabelVolume(labels, np.array([DZ, PIXEL, PIXEL]),
                         np.array([-HALF, -HALF, zs[0]]))
    return volume, table


def shipped_paths(stem: str) -> tuple[pathlib.Path, pathlib.Path]:
    """Paths of the installed ``STEM_labels.h5`` and ``STEM_tissues.json``
    (:mod:`hybrid.data`; ``scripts/make_phantom.py`` regenerates them)."""
    from .. import data
    return data.path(f"{stem}_labels.h5"), data.path(f"{stem}_tissues.json")


def phantom_paths() -> tuple[pathlib.Path, pathlib.Path]:
    """Paths of the shipped drawn phantom's volume and table."""
    return shipped_paths("phantom")
