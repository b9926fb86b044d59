"""What drives a scene's muscles: the active muscles and their excitation
curves (the scene's ``[excitations]``, a file's, or the ``[activation]``
schedule's)."""

from __future__ import annotations

import functools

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
        motion = scene.recorded_motion()  # a file's times share the motion's time base
        excitations = (load_excitations(act.excitations, table, chosen, scene,
                                        motion.start if motion is not None else 0.0)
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


@functools.lru_cache(maxsize=1)
def field_names() -> tuple:
    """``({name: (family, (muscles...))}, actuator suffixes, actuator names)``
    from the package's ``muscle_names.json`` (OpenSim model families' muscle
    names mapped to ours; :mod:`hybrid.data`)."""
    import json

    from .. import data
    table = json.loads(data.path("muscle_names.json").read_text())
    names = {name: (family, tuple(ours)) for family, entries in table["families"].items()
             for name, ours in entries.items()}
    act = table["actuators"]
    return names, tuple(act["suffixes"]), frozenset(act["names"])


def _column_key(label: str) -> str:
    parts = label.strip("/").split("/")
    if len(parts) == 3 and parts[0] == "forceset" and parts[2] in ("activation", "excitation"):
        return parts[1]
    return label


def load_excitations(path, table, chosen, scene: Scene, start: float = 0.0) -> Excitations:
    """Per-muscle excitation curves from a ``.sto``/``.mot``/``.csv`` file.

    A column names a muscle by its name in the tissue table or its OpenSim
    name (Rajagopal's: ``bflh_r``), or by a name of another OpenSim model
    family (``muscle_names.json``: gait2392's ``semimem_r``, ``med_gas_r``;
    Gait10dof18musc's lumped ``hamstrings_r``, ``vasti_r``), optionally as
    OpenSim's state label ``/forceset/NAME/activation`` or
    ``.../excitation``. A lumped name drives each of its muscles with its
    curve; the parts of a split muscle (``glut_max1_r`` ... ``3``) drive it
    with their mean; our own names each at most once. Reserve and residual
    actuators (``*_reserve``, ``FX`` ...), the left leg's columns and names
    with no counterpart here are left out, with one line saying which. The
    muscles named become the active ones; every one must be among the
    scene's. Columns that are all ``.../activation`` labels are activations,
    which the muscles follow as they are (no activation dynamics); a file
    may not mix the two. ``start``: the file's time at the run's t = 0 (a
    recorded motion's first sample: IK and CMC files share a time base).
    """
    from ..formats.storage import read_table
    from ..progress import log
    where = f"scene {scene.name!r}: [activation] excitations {path}"
    if scene.activation.muscles != "contractile":
        raise ValueError(f"scene {scene.name!r}: give either [activation] muscles or "
                         f"excitations (the file names the active muscles)")
    try:
        time, cols, _ = read_table(path)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None
    ours = {t.name for t in table.muscles} | {t.opensim for t in table.muscles if t.opensim}
    muscle = muscle_of(table, chosen, scene, f"{where}: column")
    family_names, act_suffixes, act_names = field_names()
    curves, own, used = {}, set(), []
    left_out = {"actuators": [], "the left leg": [], "no counterpart here": []}
    for label, v in cols.items():
        key = _column_key(label)
        if key in ours:
            name = muscle(label)
            if name in curves:
                raise ValueError(f"{where}: muscle {name!r} has two columns")
            curves[name] = [v]
            own.add(name)
        elif key in family_names:
            family, targets = family_names[key]
            used.append(family)
            if not targets:
                left_out["no counterpart here"].append(key)
            for name in targets:
                if name not in chosen:
                    raise ValueError(f"{where}: column {label!r} ({family}) drives {name!r}, "
                                     f"which is not one of the scene's muscles; muscles: "
                                     f"{', '.join(chosen)}")
                if name in own:
                    raise ValueError(f"{where}: muscle {name!r} has two columns")
                curves.setdefault(name, []).append(v)
        elif key in act_names or key.endswith(act_suffixes):
            left_out["actuators"].append(key)
        elif key.endswith("_l") and (key[:-2] + "_r" in family_names or key[:-2] + "_r" in ours):
            left_out["the left leg"].append(key)
        else:
            family = max(set(used), key=used.count) if used else None
            offer = (sorted(n for n, (f, _) in family_names.items() if f == family) if family
                     else sorted(t.opensim or t.name for t in table.muscles))
            raise ValueError(f"{where}: column {label!r} names no muscle of the scene, no "
                             f"actuator and no name of the model families we read "
                             f"({', '.join(sorted({f for f, _ in family_names.values()}))}); "
                             f"{family or 'our'} names: {', '.join(offer)}")
    if not curves:
        raise ValueError(f"{where}: no muscle columns")
    skipped = {k: v for k, v in left_out.items() if v}
    if skipped:
        log.warning("%s: left out %s", where, "; ".join(
            f"{k} ({len(v)}: {', '.join(v[:4])}{', ...' if len(v) > 4 else ''})"
            for k, v in skipped.items()))
    kinds = {label.strip("/").split("/")[-1] == "activation" for label in cols
             if _column_key(label) in ours or _column_key(label) in family_names}
    if len(kinds) > 1:
        raise ValueError(f"{where}: mixes activation and excitation columns; give one kind "
                         f"(activations are followed as they are, excitations through the "
                         f"activation dynamics)")
    names = list(curves)
    values = [v[0] if len(v) == 1 else np.mean(v, axis=0) for v in curves.values()]
    return Excitations(time - start, np.stack(values, axis=1), names, where,
                       activations=kinds.pop())
