"""A tiny synthetic anatomy for the ``single_muscle`` scene.

Two bone rods on one axis (``upper`` above z = 0.25 m, ``lower`` below) and
one muscle behind them, running from the upper rod (origin) across the hinge
to the lower rod (insertion). No fat. Built as a label volume, so it goes
through the same construction pipeline as the phantom.
"""

from __future__ import annotations

import numpy as np

from .table import Tissue, TissueTable
from .volume import LabelVolume

HINGE_Z = 0.25  # m
LANDMARKS = {"hinge": (0.0, 0.0, HINGE_Z)}
LOWER_MASS = 2.0  # kg, the moving segment
LOWER_LENGTH = 0.25  # m


def single_muscle_volume() -> tuple[LabelVolume, TissueTable]:
    dz, px, half = 0.005, 0.001, 0.04
    zs = np.arange(0.0, 0.5 + dz / 2, dz)
    n = int(round(2 * half / px)) + 1
    c = -half + px * np.arange(n)
    yy, xx = np.meshgrid(c, c, indexing="ij")
    labels = np.zeros((len(zs), n, n), np.uint8)
    rod = xx**2 + yy**2 <= 0.010**2
    muscle = xx**2 + (yy + 0.024) ** 2 <= 0.011**2
    for k, z in enumerate(zs):
        if z >= HINGE_Z + 0.002:
            labels[k][rod] = 10
        elif z <= HINGE_Z - 0.002:
            labels[k][rod] = 11
        if 0.08 <= z <= 0.42:
            labels[k][muscle] = 20
    table = TissueTable((Tissue(10, "upper", "bone", order=8),
                         Tissue(11, "lower", "bone", order=8),
                         Tissue(20, "muscle", "muscle", order=6, origin="upper",
                                insertion="lower", contractile=True)))
    return LabelVolume(labels, np.array([dz, px, px]), np.array([-half, -half, 0.0])), table
