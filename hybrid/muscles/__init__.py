"""Muscles and their contraction on the elastic layer (paper section 3.2)."""

from .activation import Activation, Contraction, Excitations
from .muscles import MuscleSet

__all__ = ["Activation", "Contraction", "Excitations", "MuscleSet"]
