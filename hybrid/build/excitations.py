"""What drives a scene's muscles: the active muscles and their excitation
curves (the scene's ``[excitations]``, a file's, or the ``[activation]``
schedule's)."""

from __future__ import annotations

import numpy as np

from ..muscles import Excitations
from ..scene import Scene
from .tissue import choose


def active_muscles(scene: Scene, table, chosen: list):
    """``(excitations or None, active muscle names)``: a file's or the scene's
    curves name the active muscles; else ``[activation] muscles`` does
    (``"contractile"``: the table's contractile muscles among ``chosen``)."""
    act = scene.activation
    if act.excitations or scene.excitations:
        excitations = (load_excitations(act.excitations, table, chosen, scene)
                       if act.excitations else inline_excitations(table, chosen, scene))
        return excitations, excitations.names
    if act.muscles == "contractile":
        return None, [m.name for m in table.muscles if m.contractile and m.name in chosen]
    return None, choose(act.muscles, "contractile", chosen, scene,
                        "[activation] muscles not in the scene's muscles:")


def muscle_of(table, chosen, scene: Scene, where: str):
    """A function: a label (our name, OpenSim's, or ``/forceset/NAME/excitation``
    or ``.../activation``) -> the scene's muscle, or a clear error."""
    by_name = {t.name: t.name for t in table.muscles}
    by_name.update({t.opensim: t.name for t in table.muscles if t.opensim})

    def muscle(label: str) -> str:
        key = label
        parts = label.strip("/").split("/")
        if len(parts) == 3 and parts[0] == "forceset" and parts[2] in ("activation",
                                                                       "excitation"):
            key = parts[1]
        if key not in by_name or by_name[key] not in chosen:
            raise ValueError(f"{where} {label!r} names no muscle of the scene; "
                             f"muscles: {', '.join(chosen)}")
        return by_name[key]
    return muscle


def inline_excitations(table, chosen, scene: Scene) -> Excitations:
    """The scene's ``[excitations]`` curves, by the scene's muscle names."""
    muscle = muscle_of(table, chosen, scene, f"scene {scene.name!r}: [excitations]")
    curves = {}
    for label, curve in scene.excitations:
        name = muscle(label)
        if name in curves:
            raise ValueError(f"scene {scene.name!r}: [excitations] names {name!r} twice")
        curves[name] = curve
    return Excitations.from_curves(curves, f"scene {scene.name!r}: [excitations]")


def load_excitations(path, table, chosen, scene: Scene) -> Excitations:
    """Per-muscle excitation curves from a ``.sto``/``.mot``/``.csv`` file.

    A column names a muscle by its name in the tissue table or its OpenSim
    name (``bflh_r``), optionally as OpenSim's state label
    ``/forceset/NAME/activation`` or ``/forceset/NAME/excitation``; every
    column must name one of the scene's muscles, each muscle at most once.
    The muscles named become the active ones. Columns that are all
    ``.../activation`` labels are activations, which the muscles follow as
    they are (no activation dynamics); a file may not mix the two.
    """
    from ..formats.storage import read_table
    where = f"scene {scene.name!r}: [activation] excitations {path}"
    if scene.activation.muscles != "contractile":
        raise ValueError(f"scene {scene.name!r}: give either [activation] muscles or "
                         f"excitations (the file names the active muscles)")
    try:
        time, cols, _ = read_table(path)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None
    muscle = muscle_of(table, chosen, scene, f"{where}: column")
    names, values = [], []
    for label, v in cols.items():
        name = muscle(label)
        if name in names:
            raise ValueError(f"{where}: muscle {name!r} has two columns")
        names.append(name)
        values.append(v)
    if not names:
        raise ValueError(f"{where}: no muscle columns")
    kinds = {label.strip("/").split("/")[-1] == "activation" for label in cols}
    if len(kinds) > 1:
        raise ValueError(f"{where}: mixes activation and excitation columns; give one kind "
                         f"(activations are followed as they are, excitations through the "
                         f"activation dynamics)")
    return Excitations(time, np.stack(values, axis=1), names, where, activations=kinds.pop())


