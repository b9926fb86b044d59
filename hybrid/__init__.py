"""hybrid: muscle-driven human motion with elastic skeletal muscle and fat.

Pipeline, one subpackage per stage::

    anatomy    slice label volumes -> polygons -> tissue cells
    elastic    the polyhedral elastic layer: cells, forces, integrators
    muscles    Hill-type fibre force, tendons, activation; the fat follows
    skeleton   segment inertia and the MJCF skeleton
    coupling   the elastic layer on MuJoCo (pure: the reference solver)
    results, render, formats, export, report   what a run leaves behind
    data       the shipped phantoms, skeleton and scenes (importlib.resources)

SI units everywhere in code (m, kg, s, N, rad); degrees only at user-facing
interfaces, where they are named so.
"""

import os as _os

# Off-screen rendering runs through EGL (Mesa without a GPU, the GPU where there
# is one). MuJoCo reads this when it is first imported, so it is set here,
# before any module of the package imports mujoco; a user's choice wins.
_os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
