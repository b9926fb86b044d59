"""The elastic layer's stepping parts: the volume constraint (with the
tissue contacts' sweeps), the stiff/soft partition, the integrator with
every part it projects or pushes, and the check that the time step is one
the integrator holds."""

from __future__ import annotations

import numpy as np

from ..elastic import DivergenceCheck, VolumeConstraint, make_integrator
from ..elastic.partition import stiff_cells


def volume_constraint(cm, cell_kind: np.ndarray, materials, backend: str, contacts=None):
    """The :class:`~hybrid.elastic.volume.VolumeConstraint` of ``[materials]
    volume_constraint``'s cells (each kind with its sweeps), with the
    ``contacts``' sweeps, or None (neither)."""
    kinds = {"none": (), "muscle": ("muscle",), "fat": ("fat",),
             "all": ("muscle", "fat")}[materials.volume_constraint]
    cells = np.flatnonzero(np.isin(cell_kind, kinds))
    if not cells.size and contacts is None:
        return None
    sweeps = np.where(cell_kind[cells] == "fat", materials.fat_volume_iterations,
                      materials.volume_iterations) if cells.size else materials.volume_iterations
    return VolumeConstraint(cm, cells, sweeps, backend, materials.volume_tolerance,
                            contacts, materials.volume_relaxation)


def contact_cap(cm, sim) -> tuple:
    """``(cap (nvert,) rad/s, stiff (ncell,) bool or None)``: the highest
    contact frequency the step moving each vertex holds (``1 / h``, times
    ``stiff_substeps`` on the stiff cells' vertices), and the multirate
    step's stiff cells (None without stiff substeps)."""
    h = sim.dt / sim.substeps
    cap = np.full(cm.nvert, 1.0 / h)
    if sim.stiff_substeps <= 1:
        return cap, None
    stiff = stiff_cells(cm, h)
    cap[cm.slot_vert[stiff[cm.slot_cell]]] *= sim.stiff_substeps
    return cap, stiff


def integrator(cm, scene, pins, volume, wrap, stiff):
    """The scene's elastic integrator over substeps of ``dt / substeps``, with
    its volume constraint, the wrapping cylinder's contact, the pins'
    anchors and (multirate) the stiff cells."""
    sim = scene.simulation
    settings = dict(damping=scene.materials.damping, rotation_iterations=sim.rotation_iterations,
                    backend=sim.backend, check=DivergenceCheck(allow_inverted=sim.allow_inverted))
    if sim.integrator == "implicit":
        settings.update(max_iterations=sim.implicit_iterations, tol=sim.implicit_tol)
    if pins is not None:
        settings["anchors"] = pins.anchors
    settings["volume"] = volume
    if stiff is not None:
        settings.update(stiff_substeps=sim.stiff_substeps, stiff=stiff)
    if wrap is not None:
        settings["contact"] = wrap
    return make_integrator(sim.integrator, cm, sim.dt / sim.substeps, **settings)


def check_time_step(sm) -> None:
    """Refuse a time step the chosen integrator cannot hold (linear analysis,
    the exact highest mode of the model; for a multirate symplectic step, of
    its soft and its stiff part)."""
    sim = sm.scene.simulation
    if sim.integrator == "implicit":
        return
    damping = sm.scene.materials.damping
    sub_dt = sim.dt / sim.substeps
    integrator = sm.integrator
    if integrator.multirate:
        w_soft, w_stiff = integrator.frequencies()
        h = sub_dt / integrator.stiff_substeps
        for w, step, what, fix in (
                (w_soft, sub_dt, f"its soft part ({integrator.soft_part.cells.size} cells)",
                 "more substeps"),
                (w_stiff, h, f"its stiff part ({integrator.stiff.sum()} cells, "
                 f"{integrator.stiff_substeps} stiff substeps)", "more stiff_substeps")):
            if w * step >= 2.0:
                raise ValueError(
                    f"scene {sm.scene.name!r}: dt = {sim.dt:g} s is past what the multirate "
                    f"symplectic step holds for {what}: highest mode {w:.0f} rad/s, stable step "
                    f"{2.0 / w:.3g} s, step taken {step:.3g} s. Use {fix}, or the implicit "
                    f"integrator")
        return
    w = sm.info["max_frequency_rad_s"]
    if w == 0:
        return
    limit = 2.0 / w if sim.integrator == "symplectic" else damping / w**2
    if sub_dt > limit:
        why = (f"its stable step is {limit:.3g} s" if limit > 0 else
               "forward Euler is unstable at every step without damping")
        raise ValueError(
            f"scene {sm.scene.name!r}: dt = {sim.dt:g} s in {sim.substeps} substep(s) is past "
            f"what the {sim.integrator} integrator can hold for this model (highest elastic mode "
            f"{w:.0f} rad/s; {why}). Use integrator = 'implicit' or 'symplectic' with dt <= "
            f"{2.0 / w:.3g} s, more substeps, or stiff_substeps (multirate)")
