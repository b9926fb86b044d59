"""The solvers a scene can name, and the factory that builds one.

* ``hybrid``: :class:`hybrid.coupling.HybridSimulator`, the bones in MuJoCo;
* ``pure``: :class:`hybrid.pure.PureSimulator`, the project's own hinge
  dynamics (the pure elastic reference the tests compare with).

Both implement :class:`hybrid.simulation.SimulatorBase`. This module is the
only one that knows both, so neither simulator imports the other or the
factory (no import circle).
"""

from __future__ import annotations

import importlib

#: solver name -> (module, class)
SOLVERS = {"hybrid": ("hybrid.coupling", "HybridSimulator"),
           "pure": ("hybrid.pure", "PureSimulator")}


def simulator_class(name: str):
    """The simulator class a solver name stands for."""
    try:
        module, cls = SOLVERS[name]
    except KeyError:
        raise ValueError(f"unknown solver {name!r}; solvers: {', '.join(SOLVERS)}") from None
    return getattr(importlib.import_module(module), cls)


def make_simulator(scene):
    """The simulator the scene's ``[simulation] solver`` names, built from the scene."""
    return simulator_class(scene.simulation.solver).from_scene(scene)
