"""A simulator's whole dynamic state: taken, restored, forked, pickled.

:class:`SimState` is everything a step changes and a later step reads:

* ``time`` (s) and ``steps``;
* ``bones``: the coupled solver's ``MjData`` (a copy: ``qpos``, ``qvel``,
  ``act``, the warm start, the applied forces and the derived quantities a
  frame reads), or the pure reference's joint coordinates and velocities;
* ``parts``: every other array and number the simulator's own objects hold,
  by attribute path (``"integrator.volume._relax"``): the elastic state
  (positions, velocities, warm-start rotations, reactions), the control
  (kinematic targets, rest shapes, forces), the muscles' activation and
  what the fibre step carries, the contacts' multipliers and pair lists,
  the riding vertices' extrapolation memory.

The parts are found by walking the simulator's objects (those of this
package; MuJoCo's model, compiled kernels and plain modules are left as
they are), so a component added later is in the state without a list to
keep up to date; its static arrays (rest shapes, distance fields' grids)
are copied too, a few MB for the knee. ``get_state`` returns an independent
copy, ``set_state`` writes it back in place (arrays keep their identity,
so what shares them keeps sharing), and continuing from a restored state
gives the same run bit for bit (``tests/test_simstate.py``, both solvers,
with the tissue contacts on). A state fits only the simulator it was taken
from or one built from the same scene.
"""

from __future__ import annotations

import dataclasses
import types

import numpy as np

#: attribute values that are copied into a state as they are
_VALUE = (bool, int, float, complex, str, bytes, type(None), np.generic)


@dataclasses.dataclass
class SimState:
    """The dynamic state of a simulator (module docstring); pickles."""

    solver: str
    scene: str
    time: float
    steps: int
    bones: object
    parts: dict

    def copy(self) -> "SimState":
        """An independent copy."""
        return dataclasses.replace(self, bones=_copy(self.bones), parts=_copy(self.parts))

    def nbytes(self) -> int:
        """Bytes of the arrays the state holds (without the bones')."""
        return sum(v.nbytes for v in self.parts.values() if isinstance(v, np.ndarray))


def _copy(value):
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, tuple) and hasattr(value, "_fields"):  # a named tuple
        return type(value)(*(_copy(v) for v in value))
    if isinstance(value, (list, tuple)):
        return type(value)(_copy(v) for v in value)
    if hasattr(value, "__copy__") and not isinstance(value, _VALUE):
        import copy
        return copy.copy(value)  # MjData
    return value


def _ours(value) -> bool:
    """An object of this package (walked into), not a value, module or function."""
    return (type(value).__module__.startswith("hybrid.") and not isinstance(
        value, (type, types.ModuleType, types.FunctionType, types.MethodType)))


def _plain(value) -> bool:
    """A value a state holds: an array, a number, or a tuple/list of them."""
    if isinstance(value, (np.ndarray, *_VALUE)):
        return True
    return isinstance(value, (tuple, list)) and all(_plain(v) for v in value)


def _walk(obj, prefix: str, seen: set, out: dict, skip: frozenset) -> None:
    if id(obj) in seen:
        return
    seen.add(id(obj))
    items = vars(obj).items() if hasattr(obj, "__dict__") else (
        (f.name, getattr(obj, f.name)) for f in dataclasses.fields(obj)) \
        if dataclasses.is_dataclass(obj) else ()
    for name, value in items:
        path = f"{prefix}{name}"
        if path in skip:
            continue
        if isinstance(value, np.ndarray) and not value.flags.writeable:
            continue  # a frozen model's array: nothing a step can change
        if _plain(value):
            out[path] = value
        elif _ours(value):
            _walk(value, path + ".", seen, out, skip)
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                if _ours(v):
                    _walk(v, f"{path}.{i}.", seen, out, skip)


def capture(root, skip=()) -> dict:
    """``{path: copy}`` of every array and number reachable from ``root``
    through this package's objects (``skip``: paths left out; read-only
    arrays, a frozen model's, are left out too)."""
    out: dict = {}
    _walk(root, "", set(), out, frozenset(skip))
    return _copy(out)


def _resolve(root, path: str):
    obj = root
    parts = path.split(".")
    for p in parts[:-1]:
        obj = obj[int(p)] if p.isdigit() else getattr(obj, p)
    return obj, parts[-1]


def restore(root, parts: dict) -> None:
    """Write ``parts`` (from :func:`capture`) back into ``root``'s objects:
    an array of the same shape and type in place, anything else rebound."""
    for path, value in parts.items():
        obj, name = _resolve(root, path)
        current = getattr(obj, name, None)  # a scratch value the run had not made yet
        if (isinstance(current, np.ndarray) and isinstance(value, np.ndarray)
                and current.shape == value.shape and current.dtype == value.dtype
                and current.flags.writeable):
            np.copyto(current, value)
        elif current is not value:
            object.__setattr__(obj, name, _copy(value))
