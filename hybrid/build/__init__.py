"""From a scene to its static model: every builder, in the order they run.

:func:`assemble` makes a :class:`SceneModel` from a
:class:`hybrid.scene.Scene`; nothing here steps time, and the simulators
(:mod:`hybrid.simulation`) build nothing of their own beyond their state.

1. :mod:`~hybrid.build.tissue`: the anatomy's tissue model (its source,
   :mod:`hybrid.anatomy.sources`), the chosen muscles and fat, their
   materials, which vertices ride on which bone;
2. :mod:`~hybrid.build.excitations`: the active muscles and their curves;
3. the skeleton (the source's), the moving joints
   (:mod:`~hybrid.build.joints`: hinges, coupled motions);
4. :mod:`~hybrid.build.muscles`: pinned ends, Hill-type parameters,
   tendons, the :class:`~hybrid.muscles.MuscleSet`;
5. :mod:`~hybrid.build.contacts`: skin against skin, fat against the
   bones, the wrapping cylinder;
6. :mod:`~hybrid.build.layer`: the volume constraint, the stiff/soft
   partition, the integrator, the time step's check;
7. :mod:`~hybrid.build.points`: the points on the bodies the step moves.
"""

from .assemble import GRAVITY, assemble
from .joints import Hinge, KinematicDrive
from .layer import check_time_step
from .model import SceneModel
from .muscles import SPECIFIC_TENSION, hill_parameters

__all__ = ["GRAVITY", "Hinge", "KinematicDrive", "SPECIFIC_TENSION", "SceneModel", "assemble",
           "check_time_step", "hill_parameters"]
