"""Drawing runs: from a results file (stills, video, mesh sequence) or live.

All of it goes through :class:`hybrid.render.stage.Stage`; a results file is
read one frame at a time, so memory stays flat.
"""

from __future__ import annotations

import contextlib
import pathlib

import numpy as np

from ..outputs import AtomicDir, check_paths
from ..progress import each
from ..results import open_file
from . import colormap as cmap
from .stage import Stage, check_camera
from .topology import SKIN, Topology, from_results, from_scene_model
from .video import VideoSink, video_settings, write_sheet


def _label(kind: str, t: float) -> str:
    name = {"none": "", "area": "skin area change", "deformation": "fat deformation degree"}[kind]
    return f"t = {t:.3f} s  {name}".strip()


@contextlib.contextmanager
def _open_run(path):
    """``(file, topology, frame count)`` of a results file that holds frames."""
    with open_file(path) as f:
        n = f["time"].shape[0]
        if n == 0:
            raise ValueError(f"{path} holds no frames")
        yield f, from_results(f), n


def _check_frames(frames, n: int) -> list[int]:
    frames = list(frames)
    bad = [k for k in frames if not 0 <= k < n]
    if bad:
        raise ValueError(f"frame(s) {bad} outside the run, which has frames 0..{n - 1}")
    return frames


def render_results(path, out, camera: str = "side", colormap: str = "none", frames=None,
                   width: int = 640, height: int = 480, fps: int = 30,
                   progress: bool = False, surface: str = "smooth",
                   antialias: bool | None = None) -> pathlib.Path:
    """Draw a results file into ``out``: ``.mp4`` (every frame, or ``frames``) or
    ``.png`` (a sheet of ``frames``, default 100 200 300 as in the paper);
    ``surface`` ``smooth`` (the render surfaces, where the file has them) or
    ``cells``; ``antialias`` (4x multisampling) by default on for stills and
    off for videos, where it would triple the time a frame takes in software
    (a preview's choice, as a viewport's playblast; on, the edges are smoother)."""
    out = pathlib.Path(out)
    if out.suffix.lower() not in (".mp4", ".png"):
        raise ValueError(f"output must be .mp4 or .png, got {out.name!r}")
    video_settings(out, width=width, height=height, fps=fps, camera=camera,
                   colormap=colormap, surface=surface)
    check_paths({"results file": path}, {"--out": out})
    with _open_run(path) as (f, topo, n):
        if frames is None:
            frames = range(n) if out.suffix.lower() == ".mp4" else [100, 200, 300]
        frames = _check_frames(frames, n)
        check_camera(camera, list(topo.joint_body))
        if antialias is None:
            antialias = out.suffix.lower() == ".png"
        stage = Stage(topo, width, height, colormap, surface=surface, antialias=antialias)
        try:
            def image(k):
                stage.update(f["tissue/vert_pos"][k].astype(float), f["bodies/pos"][k],
                             f["bodies/rot"][k])
                return cmap.legend(stage.render(camera), colormap,
                                   _label(colormap, float(f["time"][k])))
            if out.suffix.lower() == ".png":
                return write_sheet(out, [image(k) for k in frames])
            sink = VideoSink(out, width, height, fps)
            try:
                for k in each(frames, out.name, "frame", progress):
                    sink.add(image(k))
            except BaseException:
                sink.abort()
                raise
            sink.close()
        finally:
            stage.close()
    return out


def export_mesh_sequence(path, out_dir, colormap: str = "area", fmt: str = "ply",
                         frames=None, progress: bool = False,
                         surface: str = "smooth") -> list[pathlib.Path]:
    """One mesh file per frame (skin with the colour map as vertex colours,
    muscles, bones posed) through trimesh, for Blender or MeshLab; the skin
    and muscles as ``surface`` (``smooth``: the render surfaces where the
    file has them, the colour map interpolated onto them; ``cells``: the
    simulation mesh, a flat colour per fat cell)."""
    import trimesh
    from .stage import check_surface
    check_surface(surface)
    if fmt not in ("ply", "glb"):
        raise ValueError(f"mesh sequence format must be ply or glb, got {fmt!r}")
    out_dir = pathlib.Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--out {out_dir} is a file; a mesh sequence goes into a directory")
    written = []
    # the meshes are written into a temporary directory and moved in together
    with _open_run(path) as (f, topo, n), AtomicDir(out_dir) as whole:
        frames = _check_frames(range(n) if frames is None else frames, n)
        quads = topo.skin_quads()
        rest_area = cmap.quad_areas(topo.vert_rest, quads)
        smooth = topo.surfaces if surface == "smooth" else {}
        for k in each(frames, "meshes", "frame", progress):
            x = f["tissue/vert_pos"][k].astype(float)
            folds = topo.fold_frames(f["bodies/pos"][k], f["bodies/rot"][k])
            parts = []
            if len(quads):
                if colormap == "area":
                    vals = cmap.area_change(x, rest_area, quads)
                elif colormap == "deformation":
                    vals = cmap.deformation_degree(x, topo, topo.fat_cells)
                else:
                    vals = None
            if SKIN in smooth:
                b = topo.binding(SKIN)
                colours = (cmap.colour_of(b.values(topo.fat_vertex_mean @ vals), colormap)
                           if vals is not None else np.tile([245, 210, 160], (len(b.base), 1)))
                parts.append(trimesh.Trimesh(topo.carried(SKIN, x, folds), smooth[SKIN].faces,
                                             vertex_colors=colours, process=False))
            elif len(quads):
                verts = x[quads.ravel()]
                nq = len(quads)
                b = 4 * np.arange(nq)
                faces = np.concatenate([np.stack([b, b + 1, b + 2], 1), np.stack([b, b + 2, b + 3], 1)])
                colours = (np.repeat(cmap.colour_of(vals, colormap), 4, axis=0) if vals is not None
                           else np.tile([245, 210, 160], (4 * nq, 1)))
                parts.append(trimesh.Trimesh(verts, faces, vertex_colors=colours, process=False))
            for name in topo.muscle_names:
                if name in smooth:
                    m = trimesh.Trimesh(topo.carried(name, x, folds), smooth[name].faces,
                                        process=False)
                else:
                    faces, rings = topo.muscle_surface(name)
                    pts = np.concatenate([x, x[rings[0]].mean(0, keepdims=True),
                                          x[rings[-1]].mean(0, keepdims=True)])
                    m = trimesh.Trimesh(pts, faces, process=False)
                    m.remove_unreferenced_vertices()
                m.visual.vertex_colors = [200, 40, 40, 255] if name in topo.active else [180, 120, 110, 255]
                parts.append(m)
            for bone, (v, fc, body) in topo.bones.items():
                bi = topo.body_names.index(body)
                r, p = f["bodies/rot"][k][bi], f["bodies/pos"][k][bi]
                parts.append(trimesh.Trimesh((v - topo.body_origin[bi]) @ r.T + p, fc,
                                             vertex_colors=[235, 228, 210, 255], process=False))
            name = f"frame_{k:05d}.{fmt}"
            trimesh.util.concatenate(parts).export(whole.tmp / name, file_type=fmt)
            written.append(out_dir / name)
    return written


def _compact(faces: np.ndarray):
    """``(used vertex ids, faces renumbered into them)``."""
    used, inv = np.unique(faces, return_inverse=True)
    return used, inv.reshape(faces.shape)


#: the animation formats :func:`export_animation` writes, by suffix
ANIMATION_SUFFIXES = (".glb", ".usd", ".usda", ".usdc", ".usdz")
#: frame rates an export may be resampled to, frames per second
FPS_RANGE = (1, 1000)


def export_animation(path, out, frames=None, fps=None, surface: str = "smooth") -> pathlib.Path:
    """One animated scene of a run: glTF 2.0 (``.glb``,
    :mod:`hybrid.formats.gltf`) for Blender, or USD (``.usdc``, ``.usda``,
    ``.usdz``, :mod:`hybrid.formats.usd`) for long runs and the film tools.
    The skin (one triangle pair per fat cell) and every muscle deform, the
    bones move with their bodies. ``frames`` (default all) picks results
    frames; ``fps`` resamples them to that rate (default: the run's own, one
    frame per results frame). Colour maps are not animated. ``surface``
    ``smooth`` writes the render surfaces where the file has them (each
    deformed per frame, :mod:`hybrid.render.binding`: ~0.6 MB a frame for
    the leg's ~48k vertices), ``cells`` the simulation mesh."""
    from ..formats.animation import Animation, MorphMesh, RigidMesh, frame_rate, resample
    from .stage import check_surface
    check_surface(surface)
    out = pathlib.Path(out)
    suffix = out.suffix.lower()
    if suffix not in ANIMATION_SUFFIXES:
        raise ValueError(f"an animation is written as {', '.join(ANIMATION_SUFFIXES)}, "
                         f"got {out.name!r}")
    if fps is not None and not (FPS_RANGE[0] <= fps <= FPS_RANGE[1]):
        raise ValueError(f"--fps must be {FPS_RANGE[0]}-{FPS_RANGE[1]} frames per second, "
                         f"got {fps}")
    if suffix != ".glb":
        from ..formats.usd import require
        require()  # before anything is read or written
    check_paths({"results file": path}, {"--out": out})
    with _open_run(path) as (f, topo, n):
        frames = _check_frames(range(n) if frames is None else frames, n)
        if len(set(frames)) != len(frames) or frames != sorted(frames):
            raise ValueError("animation frames must be increasing, each once")
        times = f["time"][frames]
        x = f["tissue/vert_pos"][frames].astype(float)  # (F, nvert, 3)
        body_pos, body_rot = f["bodies/pos"][frames], f["bodies/rot"][frames]
    if not (np.isfinite(x).all() and np.isfinite(body_pos).all()
            and np.isfinite(body_rot).all()):
        raise ValueError(f"{path} holds non-finite positions (a damaged results file)")
    morphs = []
    smooth = topo.surfaces if surface == "smooth" else {}

    folds = [topo.fold_frames(p, r) for p, r in zip(body_pos, body_rot)]

    def carried(name):  # (F, n, 3) a render surface over the frames
        return np.stack([topo.carried(name, xk, fk) for xk, fk in zip(x, folds)])
    quads = topo.skin_quads()
    skin_rgba = (0.96, 0.82, 0.62, 0.35)
    if SKIN in smooth:
        morphs.append(MorphMesh("skin", carried(SKIN), smooth[SKIN].faces, skin_rgba))
    elif len(quads):
        tri = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
        used, faces = _compact(tri)
        morphs.append(MorphMesh("skin", x[:, used], faces, skin_rgba))
    for name in topo.muscle_names:
        rgba = (0.8, 0.1, 0.1, 1.0) if name in topo.active else (0.7, 0.47, 0.43, 1.0)
        if name in smooth:
            morphs.append(MorphMesh(name, carried(name), smooth[name].faces, rgba))
            continue
        faces, rings = topo.muscle_surface(name)
        pts = np.concatenate([x, x[:, rings[0]].mean(1, keepdims=True),
                              x[:, rings[-1]].mean(1, keepdims=True)], axis=1)
        used, faces = _compact(faces)
        morphs.append(MorphMesh(name, pts[:, used], faces, rgba))
    rigids = []
    for bone, (v, fc, body) in topo.bones.items():
        bi = topo.body_names.index(body)
        r = body_rot[:, bi]
        t = body_pos[:, bi] - r @ topo.body_origin[bi]
        rigids.append(RigidMesh(f"bone_{bone}", np.asarray(v, float), fc, t, r))
    anim = Animation(pathlib.Path(path).stem, np.asarray(times, float), frame_rate(times),
                     morphs, rigids)
    if fps is not None:
        anim = resample(anim, fps)
    if suffix == ".glb":
        from ..formats.gltf import write_animated_glb
        return write_animated_glb(out, anim)
    from ..formats.usd import write_usd
    return write_usd(out, anim)


class LiveVideo:
    """Renders a running simulation frame by frame into an MP4 (streamed);
    ``antialias`` as :func:`render_results`' (off by default for a video).

    The drawing runs in a thread of its own, a few frames behind the
    simulation (:data:`QUEUE_FRAMES`): MuJoCo's renderer, Mesa and the
    compiled step all release the GIL, so on two cores the frames are drawn
    while the next steps run and on one the two take turns. Each frame's
    arrays are copied when it is queued (the simulation goes on changing its
    own). Anything the drawing or the encoder raises (a full disk, a dead
    encoder) is raised again here, at the next :meth:`add` or at
    :meth:`close`; the video is the one drawn in the calling thread, byte
    for byte."""

    #: frames queued at most before :meth:`add` waits for the drawing
    QUEUE_FRAMES = 4

    def __init__(self, sim, path, camera: str = "side", colormap: str = "none",
                 width: int = 640, height: int = 480, fps: int = 30, surface: str = "smooth",
                 antialias: bool = False):
        import queue
        import threading
        video_settings(path, width=width, height=height, fps=fps, camera=camera,
                       colormap=colormap, surface=surface)
        self.topo: Topology = from_scene_model(sim.sm, surfaces=surface == "smooth")
        self.camera = camera
        self.colormap = colormap
        self._queue = queue.Queue(maxsize=self.QUEUE_FRAMES)
        self._error = None
        self._aborting = False
        ready = threading.Event()
        args = (width, height, colormap, surface, antialias)
        self._thread = threading.Thread(target=self._draw, args=(args, ready),
                                        name="hybrid-video", daemon=True)
        self._thread.start()
        ready.wait()
        if self._error is not None:  # the stage could not be made: said now, not later
            self._thread.join()
            error, self._error = self._error, None
            raise error
        try:
            self.sink = VideoSink(path, width, height, fps)
        except BaseException:
            self._stop()
            raise

    def _draw(self, args, ready) -> None:
        """The drawing thread: its own stage (its GL context is this thread's),
        then every queued frame into the sink until ``None``."""
        width, height, colormap, surface, antialias = args
        try:
            stage = Stage(self.topo, width, height, colormap, surface=surface,
                          antialias=antialias)
            stage.set_camera(self.camera)  # validates the name now, not at the first frame
        except BaseException as e:  # noqa: BLE001 - handed to the caller
            self._error = e
            ready.set()
            return
        ready.set()
        try:
            while True:
                fr = self._queue.get()
                if fr is None or self._aborting:
                    break
                if self._error is not None:
                    continue  # drain the queue: the caller raises the error
                try:
                    stage.update(fr["vert_pos"], fr["body_pos"], fr["body_rot"])
                    self.sink.add(cmap.legend(stage.render(self.camera), self.colormap,
                                              _label(self.colormap, fr["time"])))
                except BaseException as e:  # noqa: BLE001 - handed to the caller
                    self._error = e
        finally:
            stage.close()

    def _stop(self) -> None:
        """End the drawing thread (the frames queued before are drawn first,
        unless aborting)."""
        import queue
        while self._thread.is_alive():  # (an aborting thread may leave the queue full)
            try:
                self._queue.put(None, timeout=0.1)
                break
            except queue.Full:
                continue
        self._thread.join()

    def add(self, fr: dict) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            self._stop()
            raise error
        self._queue.put({"vert_pos": np.array(fr["vert_pos"], float),
                         "body_pos": np.array(fr["body_pos"], float),
                         "body_rot": np.array(fr["body_rot"], float), "time": fr["time"]})

    def close(self) -> None:
        """Finish the video and put it under its name."""
        self._stop()
        if self._error is not None:
            error, self._error = self._error, None
            self.sink.abort()
            raise error
        self.sink.close()

    def abort(self) -> None:
        """Drop the unfinished video (a previous file of that name stays)."""
        self._aborting = True
        self._stop()
        self.sink.abort()
