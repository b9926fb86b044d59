"""The rigid skeleton: segment inertia (de Leva 1996) and the MJCF model."""

from .inertia import DEFAULT_BODY_MASS, SegmentInertia, combine, segment, split_mass
from .leg import (BONE_BODY, JOINT_RANGES_DEG, KNEE_RANGE_DEG, SEGMENT_BODY, SEGMENTS,
                  leg_bodies, segment_of)
from .mjcf import BodyDef, JointDef, build_spec, reduced, write_model

__all__ = ["BONE_BODY", "BodyDef", "DEFAULT_BODY_MASS", "JointDef", "JOINT_RANGES_DEG", "KNEE_RANGE_DEG",
           "SEGMENT_BODY", "SEGMENTS", "SegmentInertia", "build_spec", "combine", "leg_bodies", "reduced",
           "segment", "segment_of", "split_mass", "write_model"]
