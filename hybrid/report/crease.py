"""Deep flexion: whether the skin and fat hold their shape behind the knee.

The targets of a flexed knee's soft tissue, measured at each angle (120 and
125 degrees by default) with the tissue contact off, on the skin alone
(``skin``), and on the skin with the fat kept off the bones too (``skin+bones``,
``contact_bones``, and off the knee's capsule where the scene sets
``contact_capsule_radius``; :data:`CONTACTS`): the knee is
driven passively (no muscle active) to the angle over 0.5 s along a smooth
ramp and held to 0.7 s (:func:`hybrid.report.moment_arms.sweep_scene`), and
the final pose is probed; and the scene as it ships (its own excitations and
contact, the row ``scene``, :data:`AS_SHIPPED`) at its deepest frame:

* **skin in skin**: skin vertices more than 1 mm inside another part of the
  skin (:meth:`hybrid.elastic.contact.TissueContact.penetration`, always
  with the default 4-cm exclusion, whatever the run's contact used), and the
  deepest;
* **skin in muscle** and **skin in bone**: skin vertices more than 1 mm
  inside a muscle's boundary surface (a muscle's own merged vertices left
  out) or a bone's mesh posed by its body (generalized winding number above
  1/2; the depth the distance to that surface), and the deepest;
* **cells**: the smallest volume ratio J of any cell, the fat cells' range,
  and how many cells are inverted;
* **render skin**: the same questions of the smooth render surfaces
  (:func:`render_probe`): render skin vertices within 15 cm of the joint
  inside another part of the render skin, or inside a muscle's render
  surface, and the deepest; and how many pairs of its triangles there cut
  through each other. The render surfaces are probed as videos draw them:
  carried by the cells and held by the knee's fold plane
  (:mod:`hybrid.render.fold`).

Outputs in the directory you name: ``crease.csv`` (a row per angle and
contact setting, the columns of :data:`COLUMNS`), ``crease.md`` and
``crease_section.png`` (needs matplotlib, the ``report`` extra): the skin
and the bones (and the capsule, grey) cut by the sagittal plane through
the knee (:data:`SECTION_X`) at the deepest angle, one panel per contact
setting.
Six runs of 0.7 s and the scene's own twice, ~40 s on 2 cores.
"""

from __future__ import annotations

import csv
import dataclasses
import pathlib

import numpy as np

from ..data import MAIN_SCENE
from ..progress import log
from .cluster import each_run

ANGLES_DEG = (120.0, 125.0)
#: the contact settings compared: none, skin on skin, and skin on skin with the
#: fat on the bones
CONTACTS = ("off", "skin", "skin+bones")
#: what counts as inside, m
DEPTH_TOL = 1e-3
#: the probe's exclusion (the contact's default), m: pairs closer at rest are not checked
PROBE_EXCLUDE = 0.04
#: m: the section figure's plane, ``x`` this far from the first joint's point
#: (through the crease's deepest row on the MyoLeg-based knee)
SECTION_X = 0.005
COLUMNS = ["angle_deg", "contact", "skin_in_skin", "skin_in_skin_mm", "skin_in_muscle",
           "skin_in_muscle_mm", "skin_in_bone", "skin_in_bone_mm", "min_j", "fat_j_min",
           "fat_j_max", "inverted", "render_skin_in_skin", "render_skin_in_skin_mm",
           "render_skin_in_muscle", "render_skin_in_muscle_mm", "render_skin_crossings"]


def held_scene(scene: str, angle_deg: float, contact: str):
    """``scene`` driven passively to ``angle_deg`` in 0.5 s and held to 0.7 s,
    with the contact setting ``contact`` (one of :data:`CONTACTS`)."""
    from .moment_arms import sweep_scene
    if contact not in CONTACTS:
        raise ValueError(f"unknown contact setting {contact!r}; choose one of "
                         f"{', '.join(CONTACTS)}")
    sc = sweep_scene(scene, angle_deg, 0.5).with_overrides(duration=0.7)
    mat = dataclasses.replace(sc.materials, tissue_contact=contact != "off",
                              contact_bones=contact == "skin+bones")
    return dataclasses.replace(sc, materials=mat)


def _inside(points: np.ndarray, tri_pos: np.ndarray) -> np.ndarray:
    """``(n,)`` the depth of each point inside the closed surface ``tri_pos (m,
    3, 3)`` (its distance to it), 0 where the point is outside."""
    from ..elastic.geometry import closest_on_triangles, winding_numbers
    depth = np.zeros(len(points))
    if not len(points):
        return depth
    lo, hi = tri_pos.reshape(-1, 3).min(axis=0), tri_pos.reshape(-1, 3).max(axis=0)
    near = np.flatnonzero(np.all((points >= lo) & (points <= hi), axis=1))
    if not len(near):
        return depth
    inside = near[np.abs(winding_numbers(points[near], tri_pos)) > 0.5]
    if len(inside):
        q = closest_on_triangles(points[inside][:, None], tri_pos[None, :, 0],
                                 tri_pos[None, :, 1], tri_pos[None, :, 2])
        depth[inside] = np.linalg.norm(points[inside][:, None] - q, axis=2).min(axis=1)
    return depth


def _cut(pos: np.ndarray, tris: np.ndarray, x0: float) -> np.ndarray:
    """``(k, 2, 2)``: the segments, in ``(y, z)``, along which the plane ``x =
    x0`` cuts the triangles ``tris`` of the points ``pos``."""
    p = pos[tris]  # (m, 3 corners, 3)
    a, b = p, np.roll(p, -1, axis=1)  # each edge's ends
    da, db = a[..., 0] - x0, b[..., 0] - x0
    cross = da * db < 0
    t = np.where(cross, da / np.where(cross, da - db, 1.0), 0.0)
    hit = a + t[..., None] * (b - a)  # (m, 3 edges, 3)
    two = cross.sum(axis=1) == 2
    order = np.argsort(~cross[two], axis=1, kind="stable")[:, :2]  # the crossing edges first
    return np.take_along_axis(hit[two], order[..., None], axis=1)[..., 1:]


class TissueProbe:
    """The measures of the module docstring for one scene model, its tissue
    contact built once (:meth:`__call__` probes a simulator's current pose;
    the gait report probes every frame with one)."""

    def __init__(self, sm):
        from ..anatomy.tissue import SKIN
        from ..build import contacts
        self.sm = sm
        self.skin = np.flatnonzero((sm.tissue.vert_class[sm.vert_index] & SKIN) > 0)
        mat = dataclasses.replace(sm.scene.materials, tissue_contact=True,
                                  contact_exclude=PROBE_EXCLUDE)
        s = sm.scene.simulation
        self.contact = contacts.tissue_contact(sm.cell, sm.cell_kind, mat, s.dt / s.substeps,
                                               s.backend)

    def __call__(self, sim, section_x: float | None = None) -> dict:
        """The measures at ``sim``'s current pose (``sim`` on this model; see
        :func:`probe`)."""
        from ..build import contacts
        sm, pos, skin, contact = sim.sm, sim.state.vert_pos, self.skin, self.contact
        in_skin = contact.penetration(pos)
        m = sm.muscles
        in_muscle = np.zeros(len(skin))
        for k in range(m.nmuscle):  # a few dozen muscles
            tri = m.surface_triangles(k)
            if len(tri):
                own = np.isin(skin, tri)
                in_muscle = np.maximum(in_muscle,
                                       np.where(own, 0.0, _inside(pos[skin], pos[tri])))
        rot, origin, _, _ = sim.body_poses()
        in_bone = np.zeros(len(skin))
        bone_cut = []
        x0 = None if section_x is None else float(sm.first_joint.point[0]) + section_x
        for b, name in contacts.bone_meshes(sm.body_defs, sm.tissue.bone_meshes):  # a few
            mesh = sm.tissue.bone_meshes[name]
            v = origin[b] + (mesh.vertices - sm.body_origin[b]) @ rot[b].T
            in_bone = np.maximum(in_bone, _inside(pos[skin], v[mesh.faces]))
            if x0 is not None:
                bone_cut.append(_cut(v, np.asarray(mesh.faces), x0))
        capsule_cut = []  # the bones' contact's other obstacles (the joint's capsule)
        if x0 is not None and sm.scene.materials.contact_bones:
            given = sm.scene.materials
            joint = sm.scene.joint_or_main(given.contact_capsule_joint)
            for b, mesh in contacts.obstacles(sm.body_defs, sm.body_names, sm.tissue.bone_meshes,
                                              given, joint)[len(bone_cut):]:
                v = origin[b] + (mesh.vertices - sm.body_origin[b]) @ rot[b].T
                capsule_cut.append(_cut(v, np.asarray(mesh.faces), x0))
        j = sm.cell.volumes(pos) / sm.cell.cell_volume
        fat = sm.cell_kind == "fat"
        out = {"skin_in_skin": int((in_skin > DEPTH_TOL).sum()),
               "skin_in_skin_mm": 1e3 * in_skin.max(),
               "skin_in_muscle": int((in_muscle > DEPTH_TOL).sum()),
               "skin_in_muscle_mm": 1e3 * in_muscle.max(),
               "skin_in_bone": int((in_bone > DEPTH_TOL).sum()),
               "skin_in_bone_mm": 1e3 * in_bone.max(),
               "min_j": float(j.min()), "inverted": int((j <= 0).sum())}
        out.update(fat_j_min=float(j[fat].min()) if fat.any() else np.nan,
                   fat_j_max=float(j[fat].max()) if fat.any() else np.nan)
        if x0 is not None:
            out["section"] = {name: np.concatenate(cut) if cut else np.zeros((0, 2, 2))
                              for name, cut in (("bones", bone_cut), ("capsule", capsule_cut))}
            out["section"]["skin"] = _cut(pos, contact.tris, x0)
        return out


def probe(sim, section_x: float | None = None) -> dict:
    """The measures of the module docstring at ``sim``'s current pose (with
    ``section_x``, m from the first joint's point, also ``section``: the skin's
    and the posed bones' cut by that sagittal plane, :func:`_cut`)."""
    return TissueProbe(sim.sm)(sim, section_x)


#: the setting of the row that probes the scene as it ships, at its deepest frame
AS_SHIPPED = "scene"


def _deepest_step(scene: str) -> int:
    """The step of ``scene`` (as it ships) at which its first joint is bent most."""
    from ..scene import load_scene
    from ..solvers import make_simulator
    sim = make_simulator(load_scene(scene))
    best, at = -np.inf, 0
    for k in range(1, int(round(sim.sm.scene.simulation.duration / sim.dt)) + 1):
        sim.step()
        if sim.angle > best:
            best, at = sim.angle, k
    return at


def measure_held(scene: str, setting) -> dict:
    """One run: ``setting = (angle_deg, contact)``, the probe of its final
    pose; or ``(None, AS_SHIPPED)``, of the scene as it ships at its deepest
    frame (run twice: to find that step, then to it)."""
    from ..solvers import make_simulator
    angle, contact = setting
    if contact == AS_SHIPPED:
        from ..scene import load_scene
        sim = make_simulator(load_scene(scene))
        steps = _deepest_step(scene)
        angle = None
    else:
        sim = make_simulator(held_scene(scene, angle, contact))
        steps = int(round(sim.sm.scene.simulation.duration / sim.dt))
    for _ in range(steps):
        sim.step()
    if angle is None:
        angle = round(float(np.degrees(sim.angle)), 1)
    from ..render.topology import from_scene_model
    topo = from_scene_model(sim.sm)
    rot, origin, _, _ = sim.body_poses()
    centre = origin[sim.sm.first_joint.body]
    return dict(angle_deg=float(angle), contact=contact,
                reached_deg=float(np.degrees(sim.angle)), **probe(sim, SECTION_X),
                **render_probe(topo, sim.state.vert_pos, centre, topo.fold_frames(origin, rot)))


def run_crease(scene: str = MAIN_SCENE, out_dir="out/crease", angles=ANGLES_DEG,
               executor=None, progress: bool = True) -> list[dict]:
    """The runs of the module docstring, written to ``out_dir``."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    settings = [(float(a), c) for a in angles for c in CONTACTS] + [(None, AS_SHIPPED)]
    order = CONTACTS + (AS_SHIPPED,)
    rows = sorted((r for _, r in each_run(measure_held, scene, settings, "crease", "run",
                                          executor, progress)),
                  key=lambda r: (r["contact"] == AS_SHIPPED, r["angle_deg"],
                                 order.index(r["contact"])))
    with open(out / "crease.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    lines = [f"# Skin and fat in deep flexion ({scene}: held, and as it ships (`scene`) at "
             f"its deepest frame; skin vertices more than {DEPTH_TOL * 1e3:g} mm inside, and "
             f"the deepest)", "",
             "| angle (deg) | contact | in skin | in a muscle | in a bone | min J | fat J | "
             "inverted | render skin in skin | render skin in a muscle | render skin "
             "crossings |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['angle_deg']:g} | {r['contact']} | "
                     f"{r['skin_in_skin']} ({r['skin_in_skin_mm']:.1f} mm) | "
                     f"{r['skin_in_muscle']} ({r['skin_in_muscle_mm']:.1f} mm) | "
                     f"{r['skin_in_bone']} ({r['skin_in_bone_mm']:.1f} mm) | {r['min_j']:.3f} | "
                     f"{r['fat_j_min']:.3f}-{r['fat_j_max']:.3f} | {r['inverted']} | "
                     f"{r['render_skin_in_skin']} ({r['render_skin_in_skin_mm']:.1f} mm) | "
                     f"{r['render_skin_in_muscle']} ({r['render_skin_in_muscle_mm']:.1f} mm) | "
                     f"{r['render_skin_crossings']} |")
    (out / "crease.md").write_text("\n".join(lines) + "\n")
    try:
        _plot_sections(out / "crease_section.png", [r for r in rows
                                                    if r["angle_deg"] == max(angles)
                                                    and r["contact"] != AS_SHIPPED])
    except ImportError:
        log.warning("matplotlib not installed (pip install matplotlib): no "
                    "crease_section.png")
    log.info("crease %s: wrote %s", scene, out)
    return rows


def _plot_sections(path, rows) -> None:
    """One panel per run: its skin (black) and bones (blue) in the section."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    fig, axes = plt.subplots(1, len(rows), figsize=(4.2 * len(rows), 5.2), squeeze=False)
    for ax, r in zip(axes[0], rows):
        sec = r["section"]
        ax.add_collection(LineCollection(1e2 * sec["bones"], colors="tab:blue", linewidths=1))
        ax.add_collection(LineCollection(1e2 * sec["capsule"], colors="tab:gray", linewidths=1))
        ax.add_collection(LineCollection(1e2 * sec["skin"], colors="black", linewidths=1.2))
        ax.set_xlim(-15, 10)
        ax.set_ylim(40, 66)
        ax.set_aspect("equal")
        ax.set_xlabel("y (cm, anterior +)")
        ax.set_title(f"{r['angle_deg']:g} deg, contact {r['contact']}\n"
                     f"skin in skin {r['skin_in_skin_mm']:.1f} mm, in bone "
                     f"{r['skin_in_bone_mm']:.1f} mm", fontsize=9)
    axes[0][0].set_ylabel("z (cm)")
    fig.suptitle(f"sagittal section {SECTION_X * 1e3:g} mm from the knee's centre: skin "
                 f"(black), bones (blue), the knee's capsule where the bones' contact "
                 f"keeps the fat off it (grey)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    fig.savefig(path, dpi=100)
    plt.close(fig)


#: m: the render probe looks at the render skin within this distance of the joint
RENDER_RADIUS = 0.15


def _depth_to(points: np.ndarray, corners: np.ndarray, block: int = 64) -> np.ndarray:
    """``(n,)`` each point's distance to the triangles ``corners (m, 3, 3)``
    (a block of points at a time: bounded memory)."""
    from ..elastic.geometry import closest_on_triangles
    out = np.zeros(len(points))
    for i in range(0, len(points), block):
        p = points[i:i + block, None]
        q = closest_on_triangles(p, corners[None, :, 0], corners[None, :, 1],
                                 corners[None, :, 2])
        out[i:i + block] = np.linalg.norm(p - q, axis=2).min(axis=1)
    return out


def render_probe(topo, vert_pos: np.ndarray, centre: np.ndarray, folds: np.ndarray,
                 radius: float = RENDER_RADIUS) -> dict:
    """Whether the smooth render skin (carried by the frame ``vert_pos`` and
    held by its fold planes ``folds``, :meth:`hybrid.render.topology.Topology.carried`,
    as the videos draw it) passes through itself or through the muscles'
    render surfaces within ``radius`` of ``centre`` (the flexed joint's
    centre now), by the simulation mesh's own tests (:func:`probe`):
    ``render_skin_in_skin``, render skin vertices more than
    :data:`DEPTH_TOL` inside another part of the skin (of the triangles more
    than :data:`PROBE_EXCLUDE` away at rest, their winding number about the
    vertex above 3/4 and the vertex behind the nearest of them: the test of
    :meth:`hybrid.elastic.contact.TissueContact.penetration`), and
    ``render_skin_in_muscle``, inside a muscle's render surface (winding
    number above 1/2), each with its deepest (``_mm``); and
    ``render_skin_crossings``, the pairs of its triangles there that cut
    through each other (:func:`hybrid.elastic.geometry.self_intersections`:
    the surface passing through itself, its own neighbourhood included)."""
    from scipy.spatial import cKDTree
    from ..anatomy.render_surfaces import SKIN
    from ..elastic.distance import winding
    from ..elastic.geometry import closest_on_triangles, self_intersections, solid_angles
    skin = topo.surfaces[SKIN]
    y = topo.carried(SKIN, vert_pos, folds)
    near = np.flatnonzero(np.linalg.norm(y - centre, axis=1) < radius)
    corners = y[skin.faces]
    rest = skin.vertices
    excluded = cKDTree(rest[skin.faces].mean(axis=1)).query_ball_point(rest[near],
                                                                         PROBE_EXCLUDE)
    wind = winding(y[near], corners)
    for k, tris in enumerate(excluded):  # a vertex's own stretch of skin, ~100 triangles
        wind[k] -= solid_angles(y[near[k]][None], corners[tris]).sum()
    depth = np.zeros(len(near))
    for k in np.flatnonzero(wind > 0.75):  # the few surrounded by other skin
        free = np.ones(len(corners), bool)
        free[excluded[k]] = False
        c = corners[free]
        q = closest_on_triangles(y[near[k]][None], c[:, 0], c[:, 1], c[:, 2])
        j = np.argmin(np.linalg.norm(q - y[near[k]], axis=1))
        n = np.cross(c[j, 1] - c[j, 0], c[j, 2] - c[j, 0])
        side = float((y[near[k]] - q[j]) @ n) / max(np.linalg.norm(n), 1e-300)
        depth[k] = max(-side, 0.0)
    in_muscle = np.zeros(len(near))
    for name in topo.muscle_names:  # a few dozen muscles
        if name not in topo.surfaces:
            continue
        m = topo.surfaces[name]
        mc = topo.carried(name, vert_pos, folds)[m.faces]
        lo, hi = mc.reshape(-1, 3).min(0), mc.reshape(-1, 3).max(0)
        box = np.flatnonzero(np.all((y[near] >= lo) & (y[near] <= hi), axis=1))
        if not len(box):
            continue
        inside = box[winding(y[near][box], mc) > 0.5]
        if len(inside):
            in_muscle[inside] = np.maximum(in_muscle[inside], _depth_to(y[near][inside], mc))
    around = np.flatnonzero(np.linalg.norm(corners.mean(axis=1) - centre, axis=1) < radius)
    crossings = len(self_intersections(y, skin.faces, around)[0])
    return {"render_skin_vertices": int(len(near)), "render_skin_crossings": crossings,
            "render_skin_in_skin": int((depth > DEPTH_TOL).sum()),
            "render_skin_in_skin_mm": 1e3 * float(depth.max(initial=0.0)),
            "render_skin_in_muscle": int((in_muscle > DEPTH_TOL).sum()),
            "render_skin_in_muscle_mm": 1e3 * float(in_muscle.max(initial=0.0))}
