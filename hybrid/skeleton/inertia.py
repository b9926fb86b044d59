"""Segment inertia parameters from de Leva (1996), Table 4.

de Leva P., "Adjustments to Zatsiorsky-Seluyanov's segment inertia
parameters", J. Biomech. 29:1223-1230 (REFERENCE_DATA.md). Each segment's
mass is a fraction of body mass; its centre of mass lies a fraction of the
segment length from the proximal end point; its radii of gyration about the
centre of mass are fractions of the segment length (sagittal = about the
medial-lateral axis, transverse = about the anterior-posterior axis,
longitudinal = about the segment's long axis).

These numbers describe the *whole* segment, soft tissue included. Where the
elastic layer carries soft-tissue mass of its own, :func:`split_mass` takes
it off the bone body so nothing is counted twice.
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: sex -> segment -> (mass fraction, CoM fraction from proximal, r_sag, r_trans, r_long)
DE_LEVA = {
    "male": {"thigh": (0.1416, 0.4095, 0.329, 0.329, 0.149),
             "shank": (0.0433, 0.4395, 0.251, 0.246, 0.102),
             "foot": (0.0137, 0.4415, 0.257, 0.245, 0.124)},
    "female": {"thigh": (0.1478, 0.3612, 0.369, 0.364, 0.162),
               "shank": (0.0481, 0.4352, 0.267, 0.263, 0.092),
               "foot": (0.0129, 0.4014, 0.299, 0.279, 0.139)},
}

#: adult male body mass used by default, kg (de Leva's subjects: 73.0 kg mean)
DEFAULT_BODY_MASS = 75.0


@dataclasses.dataclass(frozen=True)
class SegmentInertia:
    """A rigid segment's inertial properties in the world frame (SI).

    Attributes:
        mass: kg.
        com: ``(3,)`` centre of mass, m.
        inertia: ``(3, 3)`` inertia tensor about the CoM, world axes, kg m^2.
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    def about_axis(self, point, axis) -> float:
        """Moment of inertia about the line through ``point`` along ``axis``, kg m^2."""
        a = np.asarray(axis, float)
        a = a / np.linalg.norm(a)
        d = self.com - np.asarray(point, float)
        d_perp = d - (d @ a) * a
        return float(a @ self.inertia @ a + self.mass * d_perp @ d_perp)


def segment(name: str, proximal, distal, body_mass: float = DEFAULT_BODY_MASS,
            sex: str = "male", ml_axis=(1.0, 0.0, 0.0)) -> SegmentInertia:
    """de Leva segment between two end points (m), medial-lateral axis ``ml_axis``."""
    try:
        frac, com, r_sag, r_tr, r_long = DE_LEVA[sex][name]
    except KeyError:
        raise ValueError(f"no de Leva data for sex={sex!r}, segment={name!r}") from None
    if not body_mass > 0:
        raise ValueError(f"body mass must be positive (kg), got {body_mass!r}")
    p, d = np.asarray(proximal, float), np.asarray(distal, float)
    length = float(np.linalg.norm(d - p))
    long_axis = (d - p) / length
    ml = np.asarray(ml_axis, float)
    ml = ml - (ml @ long_axis) * long_axis
    ml /= np.linalg.norm(ml)
    ap = np.cross(long_axis, ml)
    m = frac * body_mass
    axes = np.stack([ml, ap, long_axis], axis=1)  # columns: sagittal, transverse, long axes
    moments = m * (length * np.array([r_sag, r_tr, r_long])) ** 2
    return SegmentInertia(m, p + com * (d - p), axes @ np.diag(moments) @ axes.T)


def combine(parts: list[SegmentInertia]) -> SegmentInertia:
    """One rigid body from several (parallel-axis theorem)."""
    m = sum(p.mass for p in parts)
    com = sum(p.mass * p.com for p in parts) / m
    inertia = np.zeros((3, 3))
    for p in parts:
        d = p.com - com
        inertia += p.inertia + p.mass * (d @ d * np.eye(3) - np.outer(d, d))
    return SegmentInertia(m, com, inertia)


def split_mass(seg: SegmentInertia, soft_mass: float, soft_com, floor: float = 0.25
               ) -> SegmentInertia:
    """The bone body's share once the elastic layer carries ``soft_mass`` (kg) at
    ``soft_com`` (m): mass and first moment are subtracted; the inertia about
    the new CoM is scaled by the remaining mass fraction (the soft tissue is
    spread like the segment, an approximation). The bone keeps at least
    ``floor`` of the segment mass, so a generous phantom cannot leave a
    massless body; what is clamped is reported by the caller.
    """
    keep = max(seg.mass - soft_mass, floor * seg.mass)
    removed = seg.mass - keep
    if removed <= 0:
        return seg
    com = (seg.mass * seg.com - removed * np.asarray(soft_com, float)) / keep
    return SegmentInertia(keep, com, seg.inertia * (keep / seg.mass))
