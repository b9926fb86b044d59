"""The polyhedral elastic layer: cells, restoring forces (eq. 3), integrators.

Pipeline position: tissue cells (:mod:`hybrid.anatomy`) are finalized into a
:class:`CellModel`; a :class:`State` and a :class:`Control` hold what changes;
an integrator from :func:`make_integrator` advances the state (the symplectic
one multirate where a few cells are stiff: :mod:`hybrid.elastic.partition`);
the force kernels run on numpy or, where installed, numba
(:mod:`hybrid.elastic.kernels`).
"""

from .anchors import Anchors
from .contact import CylinderContact
from .diagnostics import (
    DivergenceCheck,
    DivergenceError,
    angular_momentum,
    gravity_energy,
    kinetic_energy,
    linear_momentum,
    max_frequency,
    stable_dt,
)
from .forces import CellForces, ForceEvaluator, elastic_energy, restoring_forces, slot_deviation
from .integrators import INTEGRATORS, Integrator, MultirateSymplectic, make_integrator
from .model import CellModel, CellModelBuilder
from .partition import SubModel, cell_frequencies, stiff_cells, submodel
from .restshape import CellScaler, axial_scale
from .rotation import polar_rotation_svd, refine_rotations, rotation_residual
from .state import Control, State, make_control, make_state
from .volume import VolumeConstraint, VolumeTerm, colour_cells

__all__ = [
    "Anchors", "CylinderContact", "MultirateSymplectic", "SubModel", "cell_frequencies",
    "stiff_cells", "submodel", "VolumeConstraint", "VolumeTerm", "colour_cells", "CellForces", "ForceEvaluator", "elastic_energy", "slot_deviation", "CellModel", "CellModelBuilder", "CellScaler", "Control",
    "DivergenceCheck", "DivergenceError", "INTEGRATORS", "Integrator", "State",
    "angular_momentum", "axial_scale", "gravity_energy", "kinetic_energy",
    "linear_momentum", "make_control", "make_integrator", "make_state",
    "max_frequency", "polar_rotation_svd", "refine_rotations", "restoring_forces",
    "rotation_residual", "stable_dt",
]
