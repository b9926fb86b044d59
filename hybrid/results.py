"""Results files: one HDF5 file per run, written frame by frame.

Memory stays flat (frames go to disk in blocks of ``ResultsWriter.BLOCK``
frames as they are made) and a run that is stopped keeps every frame made so
far: a divergence, Ctrl-C (SIGINT) or SIGTERM writes the block in memory
before the file is closed; its ``complete`` attribute turns true only at a
normal end, and ``error`` says why a run stopped (``"interrupted by SIGINT
..."`` or the divergence). The file is written under a temporary name beside
the target and renamed when closed (:mod:`hybrid.outputs`): a crash or a
killed process never leaves a half file under the final name nor destroys a
previous one. No frame holding a non-finite value is ever stored (the
simulator's ``frame()`` raises the typed divergence error first). JSON
attributes are strict JSON (no NaN/Infinity tokens; an infinite scene value
is the string ``"inf"``). Attributes ``stiff_substeps`` and ``backend``
record the multirate setting and the force backend used.

Schema ``hybrid-results`` version 5 (F frames, SI units; J the scene's
moving joints, each a group ``/joints/<joint>``; version 1 files, without
the excitation, activation and fibre-length series, version 2 files, without
the normalised fibre length and velocity, version 3 files, without the hinge
torque's parts, and version 4 files, the knee alone with each muscle's
``knee_torque``, ``moment_arm``, ``insertion_arm`` and ``excursion_arm`` as
one series, are still read, as joint ``knee``):

=================================  ==========================================
attributes                         ``schema``, ``schema_version``, ``scene``,
                                   ``scene_json``, ``solver``, ``integrator``,
                                   ``dt``, ``substeps``, ``duration``,
                                   ``wall_time_s``, ``steps``, ``version``,
                                   ``complete``, ``error``, ``info_json``
``/time``                          (F,) s
``/joints/<joint>/angle``          (F,) rad (knee flexion positive)
``/joints/<joint>/velocity``       (F,) rad/s
``/joints/<joint>/tissue_torque``  (F,) N m, all tissue forces on the bodies
                                   the joint moves, about its axis (the last
                                   step's: what MuJoCo received)
``/joints/<joint>/external_torque`` (F,) N m, the scene's external torque on
                                   the joint (``[joints.<name>] torque``)
``/joints/<joint>/fat_torque``     (F,) N m, the fat cells' part of it
                                   (also ``constraint_torque``, the
                                   projected constraints', and
                                   ``unattributed_torque``: what the muscles'
                                   ``torque``, these two leave of it, 0 to
                                   round-off with one substep and no stiff ones)
``/muscles/<name>/tension``        (F,) N (also ``tension_origin``,
                                   ``tension_insertion``)
``/muscles/<name>/torque/<joint>`` (F,) N m, its cells' and fibre force's
                                   part of the joint's ``tissue_torque``
``/muscles/<name>/moment_arm/<joint>`` (F,) m (torque / tension)
``/muscles/<name>/volume``         (F,) m^3
``/muscles/<name>/force_at_origin`` (F,) N, what the pinned origin passes
                                   to its bone (also ``force_at_insertion``;
                                   0 where the ends are not pinned)
``/muscles/<name>/insertion_arm/<joint>`` (F,) m, the insertion force's
                                   line-of-action moment arm about the joint
``/muscles/<name>/excursion_arm/<joint>`` (F,) m, ``-dL/dtheta`` of the path
                                   when the bones the joint moves turn with
                                   their riding vertices (with pinned ends,
                                   the ``paper`` model's, the pinned end
                                   polygons do not ride and it misses them:
                                   read ``insertion_arm`` there)
``/muscles/<name>/excitation``     (F,) 0..1; ``activation``: the activation
                                   dynamics' output (the schedule's level
                                   where no excitation drives the muscle)
``/muscles/<name>/fibre_length``   (F,) m, path through the centroids of
                                   the cells' cross-sections; attributes
                                   ``rest_length`` (m), ``opensim_name``,
                                   ``optimal_fibre_length`` (m, the Hill
                                   model's; 0 for ``paper``)
``/muscles/<name>/mtu_length``     (F,) m, the musculotendon length: the
                                   belly's path (``fibre_length`` less its
                                   tendons' stretch) and its tendons' paths,
                                   as OpenSim's MuscleAnalysis ``Length``;
                                   a belly with a fleshy origin (the tissue
                                   table's ``mtu_top``) counted from that
                                   height (files before this field lack it)
``/muscles/<name>/fibre_length_norm`` (F,) the Hill model's normalised fibre
                                   length (``paper`` model: length / rest
                                   length); ``fibre_velocity_norm``: its rate in
                                   maximum shortening velocities (0 for
                                   ``paper``)
``/joints/<joint>`` attributes     ``opensim_name`` (the OpenSim coordinate),
                                   ``point``, ``axis`` (its line at the
                                   reference pose, m), ``body`` (the body it
                                   moves), ``parent`` (that body's parent,
                                   where it has one) and ``segment_end`` (the
                                   farthest origin of the bodies it moves, m):
                                   the render surfaces' fold planes
                                   (:mod:`hybrid.render.fold`)
``/tissue/vert_pos``               (F, nvert, 3) m, float32
``/bodies/pos``, ``/bodies/rot``   (F, nbody, 3), (F, nbody, 3, 3)
static ``/tissue/*``               ``vert_rest``, ``cell_adr``, ``cell_nvert``,
                                   ``slot_vert``, ``slot_rest``, ``cell_kind``
                                   (0 muscle, 1 fat), ``cell_tissue`` (index
                                   into ``tissue_names``), ``vert_class``,
                                   ``vert_body``, ``fat_cells``
static ``/bones/<name>/``          ``vertices`` (reference pose, m),
                                   ``faces``, attribute ``body``: the meshes
                                   drawn (the anatomy's own where it has
                                   them: MyoLeg's, the whole foot;
                                   :func:`hybrid.render.topology.scene_bones`)
static ``/surfaces/<name>/``       the smooth render surfaces (``skin`` and
                                   each muscle; :mod:`hybrid.anatomy.render_surfaces`):
                                   ``vertices`` (rest, m), ``faces``; files
                                   without them are drawn as their cells
``/bodies/names``, ``origin``      body names; (nbody, 3) frame origins at
                                   the reference pose, m
``/root/<coordinate>/value``,      (F,) each, where a recorded motion moved
``/root/<coordinate>/speed``       the skeleton's root: its coordinates by
                                   their OpenSim names (``pelvis_tilt``, ...,
                                   ``pelvis_tx``, ...), rad or m (and per s)
                                   as the group's attribute ``kind``
                                   (``rotation``, ``translation``) says, the
                                   motion file's values and its spline's rates
=================================  ==========================================
"""

from __future__ import annotations

import json
import os
import pathlib

import h5py
import numpy as np

from . import __version__
from .outputs import AtomicFile
from .scene import strict_json

SCHEMA = "hybrid-results"
SCHEMA_VERSION = 5
#: versions this hybrid reads (version 1 lacks the excitation, activation and
#: fibre length series and the OpenSim names; version 2 the normalised fibre
#: length and velocity; version 3 the hinge torque's parts; version 4 has the
#: knee alone, its per-muscle series flat)
READS = (1, 2, 3, 4, 5)
#: each joint's series, in a frame's ``joints[name]`` keys
JOINT_FIELDS = ("angle", "velocity", "tissue_torque", "external_torque", "fat_torque",
                "constraint_torque", "unattributed_torque")
#: per muscle, one series each
MUSCLE_FIELDS = ("tension", "tension_origin", "tension_insertion",
                 "force_at_origin", "force_at_insertion",
                 "excitation", "activation", "fibre_length", "fibre_length_norm",
                 "fibre_velocity_norm", "mtu_length")
#: the moving root's series per coordinate (``/root/<coordinate>/<field>``)
ROOT_FIELDS = ("value", "speed")
#: per muscle, one series per joint (``/muscles/<name>/<quantity>/<joint>``)
MUSCLE_JOINT_FIELDS = ("torque", "moment_arm", "insertion_arm", "excursion_arm")
#: version <= 4 names of the per-joint series (the knee's)
_FLAT_V4 = {"torque": "knee_torque", "moment_arm": "moment_arm",
            "insertion_arm": "insertion_arm", "excursion_arm": "excursion_arm"}


class ResultsWriter:
    """Streams frames of a simulator into an HDF5 file (see the module docstring)."""

    def __init__(self, path, sim):
        self.path = pathlib.Path(path)
        self.file = AtomicFile(self.path)
        sm = sim.sm
        self.sim = sim
        # no chunk cache: every series is written in whole blocks of chunks, and
        # HDF5's default 1 MiB cache per dataset (~250 of them) only held memory
        self.f = h5py.File(self.file.tmp, "w", rdcc_nbytes=0)
        try:
            self._start(sm)
        except BaseException:
            self.abort()
            raise

    def _start(self, sm) -> None:
        sim = self.sim
        f = self.f
        scene = sm.scene
        f.attrs.update(schema=SCHEMA, schema_version=SCHEMA_VERSION, scene=scene.name,
                       scene_json=scene.to_json(),
                       solver=sim.solver, integrator=scene.simulation.integrator,
                       dt=sim.dt, substeps=sim.substeps,
                       stiff_substeps=scene.simulation.stiff_substeps,
                       backend=sim.integrator.backend, duration=scene.simulation.duration,
                       wall_time_s=0.0, steps=0, version=__version__, complete=False, error="",
                       info_json=strict_json(sm.info))
        cm = sm.cell
        t = f.create_group("tissue")
        t["vert_rest"] = cm.vert_rest
        t["cell_adr"] = cm.cell_adr
        t["cell_nvert"] = cm.cell_nvert
        t["slot_vert"] = cm.slot_vert
        t["slot_rest"] = cm.slot_rest
        t["cell_kind"] = (sm.cell_kind == "fat").astype(np.int8)
        t["cell_tissue"] = sm.tissue.cell_tissue[sm.cell_index]
        t["tissue_names"] = np.array([x.name for x in sm.tissue.table.tissues], dtype="S")
        t["vert_class"] = sm.tissue.vert_class[sm.vert_index]
        t["vert_body"] = sm.vert_body
        t["fat_cells"] = np.flatnonzero(sm.cell_kind == "fat")
        t.attrs["muscle_names"] = json.dumps(sm.muscles.names)
        t.attrs["active_muscles"] = json.dumps([sm.muscles.names[i] for i in sm.muscles.active])
        bones = f.create_group("bones")
        from .render.topology import fold_joints, scene_bones, scene_surfaces
        for name, (verts, faces, body) in scene_bones(sm).items():
            g = bones.create_group(name)
            g["vertices"] = verts
            g["faces"] = faces
            g.attrs["body"] = body
        fat = bool(np.any(sm.cell_kind == "fat"))
        for name, surf in scene_surfaces(scene, sm.muscles.names, fat).items():
            g = f.create_group(f"surfaces/{name}")
            g.create_dataset("vertices", data=surf.vertices, compression="gzip",
                             compression_opts=1)
            g.create_dataset("faces", data=surf.faces, compression="gzip", compression_opts=1)
        f["bodies/names"] = np.array(sm.body_names, dtype="S")
        f["bodies/origin"] = sm.body_origin
        f["bodies"].attrs["hinge_point"] = sm.first_joint.point  # the first joint's (cameras)
        nv, nb = cm.nvert, len(sm.body_names)
        self._series = {}
        from h5py import h5d, h5p, h5s, h5t
        plists = {}  # (shape, dtype) -> the creation property list, dataspace and type
        groups = {"": f}

        def series(name, shape=(), dtype="f8"):
            # h5py's low-level calls: ~4x cheaper than create_dataset for the
            # ~450 series (0.05 s a run), the same datasets (chunks of 64
            # frames for scalars, of 1 for arrays; growable along frames)
            key = (shape, dtype)
            if key not in plists:
                dcpl = h5p.create(h5p.DATASET_CREATE)
                dcpl.set_chunk((64 if not shape else 1,) + shape)
                plists[key] = (dcpl, h5s.create_simple((0,) + shape, (h5s.UNLIMITED,) + shape),
                               h5t.py_create(np.dtype(dtype)))
            dcpl, space, tid = plists[key]
            group, _, leaf = name.rpartition("/")
            if group not in groups:
                groups[group] = f.require_group(group)
            self._series[name] = h5py.Dataset(h5d.create(groups[group].id, leaf.encode(), tid,
                                                         space, dcpl=dcpl))
        series("time")
        folds = fold_joints(sm)
        for h in sm.hinges:
            for q in JOINT_FIELDS:
                series(f"joints/{h.name}/{q}")
            f[f"joints/{h.name}"].attrs.update(opensim_name=h.opensim, point=h.point,
                                               axis=h.axis, body=sm.body_names[h.body])
            if h.name in folds:  # what the render surfaces' fold planes need
                parent, _, _, _, end = folds[h.name]
                f[f"joints/{h.name}"].attrs.update(parent=parent, segment_end=end)
        opensim = {t.name: t.opensim for t in sm.tissue.table.muscles}
        for i, m in enumerate(sm.muscles.names):
            for q in MUSCLE_FIELDS + ("volume",):
                series(f"muscles/{m}/{q}")
            for q in MUSCLE_JOINT_FIELDS:
                for j in sm.joint_names:
                    series(f"muscles/{m}/{q}/{j}")
            hill = sm.muscles.hill
            f[f"muscles/{m}"].attrs.update(
                opensim_name=opensim.get(m) or "", rest_length=float(sm.muscles.rest_length[i]),
                optimal_fibre_length=float(hill.l_opt[i]) if hill is not None else 0.0)
        root = sm.root
        self._root = [] if root is None else list(root.names)
        for name, kind in zip(self._root, [] if root is None else root.kinds):
            series(f"root/{name}/value")
            series(f"root/{name}/speed")
            f[f"root/{name}"].attrs["kind"] = kind
        series("tissue/vert_pos", (nv, 3), "f4")
        series("bodies/pos", (nb, 3))
        series("bodies/rot", (nb, 3, 3))
        self.nframe = 0
        self._rows = []
        self._arrays = {name: [] for name in self.ARRAYS}
        self._dtypes = {name: self._series[name].dtype for name in self.ARRAYS}
        self._joints = sm.joint_names
        self._scalar_order = self._scalar_names()

    #: frames are written in blocks of this many (each of the ~150 series
    #: costs an HDF5 call per block, not per frame); a block still in memory
    #: is written on close, also after an error
    BLOCK = 128
    #: the array series and the frame keys that fill them
    ARRAYS = {"tissue/vert_pos": "vert_pos", "bodies/pos": "body_pos", "bodies/rot": "body_rot"}

    def append(self, fr: dict) -> None:
        n = self.nframe
        for name, key in self.ARRAYS.items():
            self._arrays[name].append(np.array(fr[key], dtype=self._dtypes[name]))
        meas = fr["muscle"]
        joints = fr["joints"]
        row = np.concatenate([[fr["time"]]]
                             + [[joints[j][q] for q in JOINT_FIELDS] for j in self._joints]
                             + [meas[q] for q in MUSCLE_FIELDS] + [fr["muscle_volume"]]
                             + [meas[q].T.ravel() for q in MUSCLE_JOINT_FIELDS]
                             + [[fr["root"][n][q] for n in self._root for q in ROOT_FIELDS]])
        self._rows.append(row)
        self.nframe = n + 1
        if len(self._rows) >= self.BLOCK:
            self._write_rows()

    def _scalar_names(self) -> list[str]:
        """The scalar series in a row's order (:meth:`append`)."""
        names = ["time"] + [f"joints/{j}/{q}" for j in self._joints for q in JOINT_FIELDS]
        muscles = self.sim.sm.muscles.names
        for q in MUSCLE_FIELDS + ("volume",):
            names += [f"muscles/{m}/{q}" for m in muscles]
        for q in MUSCLE_JOINT_FIELDS:  # (nmuscle, njoint) transposed: joint-major
            names += [f"muscles/{m}/{q}/{j}" for j in self._joints for m in muscles]
        return names + [f"root/{n}/{q}" for n in self._root for q in ROOT_FIELDS]

    def _write_rows(self) -> None:
        if not self._rows:
            return
        block = np.ascontiguousarray(np.stack(self._rows).T)
        start = self.nframe - len(self._rows)
        for j, name in enumerate(self._scalar_order):
            _append(self._series[name], start, block[j])
        for name, frames in self._arrays.items():
            d = self._series[name]
            _append(d, start, np.ascontiguousarray(np.stack(frames), dtype=d.dtype))
            frames.clear()
        self._rows = []
        self.f.flush()

    def close(self, wall_time: float, steps: int, error: str = "") -> pathlib.Path:
        """Write what is left, the run's totals and why it stopped (``error``;
        empty: it ran to the end, ``complete = true``), and put the file under its name."""
        if self.f:
            try:
                self._write_rows()
                self.f.attrs.update(wall_time_s=float(wall_time), steps=int(steps),
                                    complete=not error, error=error)
                self.f.close()
            except BaseException:
                self.abort()
                raise
            self.f = None
            self.file.commit()
        return self.path

    def abort(self) -> None:
        """Drop the unfinished file (a previous file of that name stays as it
        was). Its bytes are dropped first: on a full device HDF5's closing
        flush then finds room, and the library is left in a state it can
        shut down from (a failed close left it to crash at exit)."""
        if self.f:
            self._series = {}
            try:
                os.truncate(self.file.tmp, 0)
            except OSError:
                pass
            try:
                self.f.close()
            except Exception:
                pass
            self.f = None
        self.file.discard()


def _append(dset, start: int, data: np.ndarray) -> None:
    """Grow ``dset`` along its first axis and write ``data`` at ``start``: h5py's
    low-level calls, ~5x cheaper than ``resize`` plus a slice assignment (a
    block of ~150 series costs ~4 ms instead of ~22)."""
    from h5py import h5s
    count = data.shape[0]
    dset.id.set_extent((start + count,) + dset.shape[1:])
    fspace = dset.id.get_space()
    fspace.select_hyperslab((start,) + (0,) * (data.ndim - 1), data.shape)
    dset.id.write(h5s.create_simple(data.shape), fspace, data)


def open_file(path, check: bool = True) -> h5py.File:
    """Open a results file for reading, checking that it is one of ours and
    (``check``) that its layout holds together (:func:`check_layout`; ~50 ms
    for a 16 MB file: a reader that has checked it once passes False)."""
    from .outputs import check_input
    p = check_input(path, "results file")
    if not p.exists():
        raise ValueError(f"results file {p} does not exist")
    try:
        f = h5py.File(p, "r")
    except OSError as e:
        raise ValueError(f"{p} is not a readable HDF5 file ({e})") from None
    if f.attrs.get("schema") != SCHEMA:
        f.close()
        raise ValueError(f"{p} is not a hybrid results file (no schema '{SCHEMA}')")
    raw = f.attrs.get("schema_version", -1)
    try:
        v = int(raw)
    except (TypeError, ValueError):
        f.close()
        raise ValueError(f"results file {p} is damaged: its schema_version is {raw!r}, not a "
                         f"number; simulate the scene again") from None
    if v not in READS:
        f.close()
        raise ValueError(f"{p} has results schema version {v}; this hybrid {__version__} reads "
                         f"versions {', '.join(map(str, READS))}: simulate the scene again")
    try:
        if check:
            check_layout(f)
    except ValueError as e:
        f.close()
        raise ValueError(f"results file {p} is damaged: {e}; simulate the scene again") from None
    return f


def _json(f_or_group, key: str, kind: type):
    try:
        value = json.loads(f_or_group.attrs[key])
    except KeyError:
        raise ValueError(f"its {key} attribute is missing") from None
    except (TypeError, ValueError):
        raise ValueError(f"its {key} attribute is not JSON") from None
    if not isinstance(value, kind):
        raise ValueError(f"its {key} attribute is not a JSON {kind.__name__}")
    return value


def check_layout(f: h5py.File) -> None:
    """ValueError, naming what, where an open results file's layout does not
    hold together: the datasets every reader uses present, their frame counts
    and shapes agreeing, the cells' vertex indices inside the vertices, the
    muscle and scene attributes well-formed JSON, the stored positions and
    poses finite. (The writer never stores a non-finite frame: one here is
    damage.)"""
    need = ("time", "tissue/vert_pos", "tissue/vert_rest", "tissue/slot_vert",
            "tissue/cell_adr", "tissue/cell_nvert", "bodies/pos", "bodies/rot", "bodies/names",
            "bodies/origin")
    missing = [k for k in need if k not in f or not isinstance(f[k], h5py.Dataset)]
    if missing or "joints" not in f:
        raise ValueError(f"it has no {(missing or ['joints'])[0]}")
    scene = _json(f, "scene_json", dict)
    if not isinstance(scene.get("body", {}), dict):
        raise ValueError("its scene_json has no [body] table")
    names = _json(f["tissue"], "muscle_names", list)
    if not all(isinstance(n, str) for n in names):
        raise ValueError("its muscle_names are not all names")
    nframe = f["time"].shape[0] if f["time"].ndim == 1 else -1
    if nframe < 0:
        raise ValueError(f"its time has shape {f['time'].shape}, not (frames,)")
    nvert = f["tissue/vert_rest"].shape[0]
    nbody = f["bodies/names"].shape[0]
    shapes = {"tissue/vert_rest": (nvert, 3), "tissue/vert_pos": (nframe, nvert, 3),
              "bodies/pos": (nframe, nbody, 3), "bodies/rot": (nframe, nbody, 3, 3),
              "bodies/origin": (nbody, 3)}
    for key, want in shapes.items():
        if f[key].shape != want:
            raise ValueError(f"its {key} has shape {f[key].shape}, not {want} "
                             f"({nframe} frames, {nvert} vertices, {nbody} bodies)")
    for name, g in f["joints"].items():
        for q, d in g.items():
            if isinstance(d, h5py.Dataset) and d.shape[:1] != (nframe,):
                raise ValueError(f"its joints/{name}/{q} has {d.shape[:1]} frames, not {nframe}")
    for name, g in f.get("root", {}).items():
        if not isinstance(g, h5py.Group) or g.attrs.get("kind") not in ("rotation",
                                                                       "translation"):
            raise ValueError(f"its root/{name} is no group with a kind (rotation or "
                             f"translation)")
        for q in ROOT_FIELDS:
            d = g.get(q)
            if not isinstance(d, h5py.Dataset) or d.shape != (nframe,) or d.dtype.kind != "f":
                raise ValueError(f"its root/{name}/{q} is not {nframe} numbers")
    for m in names:
        if f"muscles/{m}" not in f:
            raise ValueError(f"muscle {m!r} of its muscle_names has no group muscles/{m}")
    ints = ["tissue/slot_vert", "tissue/cell_adr", "tissue/cell_nvert"] + [
        k for k in ("tissue/fat_cells", "tissue/cell_tissue", "tissue/cell_kind") if k in f]
    for key in ints:
        if not isinstance(f[key], h5py.Dataset) or f[key].dtype.kind not in "iu" \
                or f[key].ndim != 1:
            raise ValueError(f"its {key} is not a list of integers (cell and vertex indices)")
    for key in ("time", "tissue/vert_pos", "tissue/vert_rest", "bodies/pos", "bodies/rot",
                "bodies/origin"):
        if f[key].dtype.kind != "f":
            raise ValueError(f"its {key} holds {f[key].dtype}, not numbers")
    for group in ("joints", "muscles"):
        if group not in f:  # a run without muscles (fat_sleeve) has no muscles group
            continue
        bad = []
        f[group].visititems(lambda k, o: bad.append(k) if isinstance(o, h5py.Dataset)
                            and o.dtype.kind not in "fiub" else None)
        if bad:
            raise ValueError(f"its {group}/{bad[0]} holds {f[group][bad[0]].dtype}, not numbers")
    for name, g in f.get("bones", {}).items():
        _check_mesh(g, f"bones/{name}")
    slot_vert = f["tissue/slot_vert"][()]
    if slot_vert.size and (slot_vert.min() < 0 or slot_vert.max() >= nvert):
        raise ValueError(f"its tissue/slot_vert indexes vertex {int(slot_vert.max())} of "
                         f"{nvert}")
    adr, count = f["tissue/cell_adr"][()], f["tissue/cell_nvert"][()]
    if adr.shape != count.shape or (adr.size and (adr + count).max() > slot_vert.size) \
            or (adr.size and min(adr.min(), count.min()) < 0):
        raise ValueError("its cells' slot ranges pass the end of tissue/slot_vert")
    if "tissue/fat_cells" in f:
        fat = f["tissue/fat_cells"][()]
        if fat.size and (fat.min() < 0 or fat.max() >= adr.size):
            raise ValueError(f"its tissue/fat_cells names cell {int(fat.max())} of {adr.size}")
    for name, g in f.get("surfaces", {}).items():
        if name != "skin" and name not in names:
            raise ValueError(f"its surfaces/{name} is neither the skin nor a muscle of its "
                             f"muscle_names")
        _check_mesh(g, f"surfaces/{name}")
    for key in ("tissue/vert_pos", "bodies/pos", "bodies/rot"):
        d = f[key]
        for start in range(0, nframe, 256):  # a block of frames at a time
            block = d[start:start + 256]
            if not np.isfinite(block).all():
                bad = (~np.isfinite(block)).reshape(len(block), -1).any(axis=1)
                k = start + int(np.flatnonzero(bad)[0])
                raise ValueError(f"its {key} is not finite at frame {k}")


def _check_mesh(g, where: str) -> None:
    """ValueError unless group ``g`` (at ``where``) holds a mesh: ``vertices``
    ``(n, 3)`` finite numbers and ``faces`` ``(f, 3)`` integers indexing them."""
    v, fc = g.get("vertices"), g.get("faces")
    if not (isinstance(v, h5py.Dataset) and isinstance(fc, h5py.Dataset)):
        raise ValueError(f"its {where} lacks vertices or faces")
    if v.ndim != 2 or v.shape[1:] != (3,) or fc.ndim != 2 or fc.shape[1:] != (3,) \
            or v.dtype.kind != "f" or fc.dtype.kind not in "iu":
        raise ValueError(f"its {where} vertices {v.shape} and faces {fc.shape} are not (n, 3) "
                         f"points and (f, 3) vertex indices")
    faces = fc[()]
    if faces.size and (faces.min() < 0 or faces.max() >= len(v)):
        raise ValueError(f"its {where}/faces index vertex {int(faces.max())} of {len(v)}")
    if not np.isfinite(v[()]).all():
        raise ValueError(f"its {where}/vertices are not finite")


class Table:
    """Named columns of equal length over one index (``time``, s): a small
    labelled array for notebooks. ``table["name"]`` is a numpy array;
    ``table.units`` names each column's unit; ``to_pandas()`` gives a
    ``pandas.DataFrame`` indexed by time where pandas is installed."""

    def __init__(self, index: np.ndarray, columns: dict, units: dict):
        self.index = index
        self.columns = columns
        self.units = units

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError(f"no column {name!r}; columns: {', '.join(self.columns)}") from None

    def __iter__(self):
        return iter(self.columns)

    def __len__(self) -> int:
        return len(self.index)

    def keys(self):
        return self.columns.keys()

    def to_pandas(self):
        import pandas as pd
        return pd.DataFrame(self.columns, index=pd.Index(self.index, name="time_s"))

    def __repr__(self) -> str:
        cols = ", ".join(f"{k} [{self.units.get(k, '')}]" for k in self.columns)
        return f"Table({len(self)} rows over time: {cols})"


#: unit of each stored series (results files are SI)
UNITS = {"angle": "rad", "velocity": "rad/s", "tissue_torque": "N m", "fat_torque": "N m",
         "external_torque": "N m",
         "constraint_torque": "N m", "unattributed_torque": "N m", "tension": "N",
         "tension_origin": "N", "tension_insertion": "N", "torque": "N m",
         "moment_arm": "m", "volume": "m^3", "excitation": "1", "activation": "1",
         "fibre_length": "m", "force_at_origin": "N", "force_at_insertion": "N",
         "insertion_arm": "m", "fibre_length_norm": "1", "fibre_velocity_norm": "1",
         "excursion_arm": "m", "mtu_length": "m"}


class Run:
    """A results file as labelled arrays (see :func:`open_results`).

    Attributes:
        path, scene (the scene as a dict), complete, error, attrs (all file
        attributes), time ``(F,)`` s;
        joints: joint name -> :class:`Table` (``angle``, ``velocity``,
            ``tissue_torque``, ...; also ``angle_deg``);
        muscles: quantity (``tension``, ``volume``, ..., and per joint
            ``torque/<joint>``, ``moment_arm/<joint>``, ``insertion_arm/<joint>``,
            ``excursion_arm/<joint>``) -> :class:`Table` with a column per muscle;
        muscle_names, active_muscles;
        root, root_speed: the skeleton's root's coordinates and their rates
            where a recorded motion moved it (:class:`Table`, ``pelvis_tilt``
            rad, ``pelvis_tx`` m, ..., and per s; ``root_kinds`` name ->
            ``"rotation"`` or ``"translation"``), else empty dicts.

    The per-frame vertex positions and body poses stay on disk:
    :meth:`positions` and :meth:`body_poses` read one frame.
    """

    def __init__(self, path):
        self.path = pathlib.Path(path)
        with open_file(self.path) as f:
            self.attrs = {k: (v.item() if isinstance(v, np.generic) else v)
                          for k, v in f.attrs.items()}
            self.scene = json.loads(self.attrs["scene_json"])
            self.complete = bool(self.attrs["complete"])
            self.error = str(self.attrs["error"])
            self.time = f["time"][()]
            self.joints = {}
            for name, g in f["joints"].items():
                cols = {q: g[q][()] for q in g if isinstance(g[q], h5py.Dataset)}
                cols["angle_deg"] = np.degrees(cols["angle"])
                self.joints[name] = Table(self.time, cols, {**UNITS, "angle_deg": "deg"})
            self.muscle_names = json.loads(f["tissue"].attrs["muscle_names"])
            self.active_muscles = json.loads(f["tissue"].attrs["active_muscles"])
            self.muscles = {}
            version = int(self.attrs["schema_version"])
            keys = {q: q for q in MUSCLE_FIELDS + ("volume",)}
            for q in MUSCLE_JOINT_FIELDS:
                for j in self.joints:  # version <= 4: the knee's, flat
                    keys[f"{q}/{j}"] = _FLAT_V4[q] if version <= 4 else f"{q}/{j}"
            for key, stored in keys.items():
                if self.muscle_names and f"muscles/{self.muscle_names[0]}/{stored}" not in f:
                    continue  # an older file
                cols = {m: f[f"muscles/{m}/{stored}"][()] for m in self.muscle_names}
                unit = UNITS[key.split("/")[0]]
                self.muscles[key] = Table(self.time, cols, {m: unit for m in cols})
            #: name -> OpenSim name ("" where none), and rest fibre length (m)
            self.opensim_names = {m: str(f[f"muscles/{m}"].attrs.get("opensim_name", ""))
                                  for m in self.muscle_names}
            self.rest_length = {m: float(f[f"muscles/{m}"].attrs.get("rest_length", np.nan))
                                for m in self.muscle_names}
            #: the Hill model's optimal fibre length, m (0 without one: the paper's model)
            self.optimal_fibre_length = {
                m: float(f[f"muscles/{m}"].attrs.get("optimal_fibre_length", 0.0))
                for m in self.muscle_names}
            self.joint_opensim_names = {j: str(f[f"joints/{j}"].attrs.get("opensim_name", j))
                                        for j in self.joints}
            self.root, self.root_speed, self.root_kinds = {}, {}, {}
            if "root" in f:
                self.root_kinds = {n: str(g.attrs["kind"]) for n, g in f["root"].items()}
                unit = {n: "rad" if k == "rotation" else "m" for n, k in self.root_kinds.items()}
                self.root = Table(self.time, {n: f[f"root/{n}/value"][()]
                                              for n in self.root_kinds}, unit)
                self.root_speed = Table(self.time, {n: f[f"root/{n}/speed"][()]
                                                    for n in self.root_kinds},
                                        {n: f"{u}/s" for n, u in unit.items()})
            self.nframe = len(self.time)

    def muscle(self, name: str) -> Table:
        """One muscle's quantities as a :class:`Table`."""
        if name not in self.muscle_names:
            raise KeyError(f"no muscle {name!r}; muscles: {', '.join(self.muscle_names)}")
        cols = {q: t[name] for q, t in self.muscles.items()}
        return Table(self.time, cols, {q: UNITS[q.split("/")[0]] for q in cols})

    def _frame(self, k: int) -> int:
        if not -self.nframe <= k < self.nframe:
            raise IndexError(f"frame {k} outside the run, which has frames 0..{self.nframe - 1}")
        return k % self.nframe

    def positions(self, k: int) -> np.ndarray:
        """``(nvert, 3)`` tissue vertex positions of frame ``k``, m."""
        with open_file(self.path, check=False) as f:  # checked when the Run was made
            return f["tissue/vert_pos"][self._frame(k)].astype(float)

    def body_poses(self, k: int) -> dict:
        """Body name -> ``(origin (3,), rotation (3, 3))`` at frame ``k``."""
        with open_file(self.path, check=False) as f:  # checked when the Run was made
            k = self._frame(k)
            names = [n.decode() for n in f["bodies/names"][()]]
            pos, rot = f["bodies/pos"][k], f["bodies/rot"][k]
        return {n: (pos[i], rot[i]) for i, n in enumerate(names)}

    def __repr__(self) -> str:
        state = "complete" if self.complete else f"incomplete: {self.error}"
        return (f"Run({str(self.path)!r}: scene {self.attrs['scene']!r}, {self.nframe} frames "
                f"over {self.time[-1] if self.nframe else 0:.3f} s, joints "
                f"{list(self.joints)}, {len(self.muscle_names)} muscles; {state})")


def open_results(path) -> Run:
    """A results file as labelled numpy arrays, for notebooks::

        run = open_results("out/knee_flexion.h5")
        plt.plot(run.time, run.joints["knee"]["angle_deg"])
        run.muscles["tension"].to_pandas().plot()   # where pandas is installed
    """
    return Run(path)
