"""Muscles on the elastic layer: Hill-type fibre force along each muscle's
path (:mod:`.fibres`, curves and activation dynamics in :mod:`.hill`) or the
paper's contraction (eq. 4), tension, joint torque."""

from .activation import Activation, Contraction, Excitations
from .fibres import FibrePaths, HillParameters
from .muscles import MuscleSet

__all__ = ["Activation", "Contraction", "Excitations", "FibrePaths", "HillParameters",
           "MuscleSet"]
