"""The MuJoCo scene that draws a run, off screen (``MUJOCO_GL=egl``).

Built with ``MjSpec`` from a :class:`~hybrid.render.topology.Topology`:

* every bone as its mesh (the topology's: the anatomy's own where it has
  them, :func:`hybrid.render.topology.scene_bones`) on a mocap body posed
  from the frame;
* every muscle as a closed surface (a MuJoCo skin, below), opaque, in its
  own colour (contracting muscles in saturated reds, passive ones in muted
  tones);
* the skin semi-transparent (alpha 0.16, which MuJoCo's two-pass blending
  shows as ~0.3) without a colour map, opaque with one (a 256x1 texture
  indexed by per-vertex texture coordinates).

Two looks (``surface``): ``smooth`` (the default where the topology has
render surfaces) draws the skin and the muscles as the smooth surfaces of
the label volume carried by the cells (:mod:`hybrid.render.binding`), the
colour maps interpolated onto them from the cells; ``cells`` draws the
simulation mesh itself: each muscle's prism stack, and the skin with four
vertices of its own per fat cell, so each cell's face carries a flat colour.

Each frame gives every surface its deformed vertices and fresh area-weighted
normals. A surface whose colours do not change (every muscle; the skin
without a colour map) is a MuJoCo ``<skin>`` bound to the world body: its
vertices and normals are written into the scene's ``skinvert``/``skinnormal``
after ``mjv_updateScene``, and ``mjr_render`` streams them to the GPU (or
Mesa) itself. The skin with a colour map needs per-vertex texture
coordinates every frame, which a MuJoCo skin keeps fixed, so it is a mesh:
its vertices, normals and texture coordinates written into
``model.mesh_vert``/``mesh_normal``/``mesh_texcoord`` (converted into the
geom's compiled frame, since the compiler re-centres meshes) and uploaded
with ``mjr_uploadMesh``. The skin route is the cheaper one: on the knee's
smooth surfaces (48k vertices, 96k triangles) ``mjr_uploadMesh`` of them all
cost ~29 ms a frame, writing them into the scene ~1 ms, the same pixels.
Shadows are off by default (they cost most of a frame); ``antialias``
(4x multisampling, on by default) costs about two thirds of a frame drawn in
software (Mesa's llvmpipe: ~60 against ~21 ms at 640x480 on one core), so
the videos leave it off unless asked (:mod:`hybrid.render.draw`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from . import colormap as cmap
from .binding import normals
from .topology import SKIN, Topology
from .video import MAX_SIDE, SURFACES

#: the views, looking from the lateral side (Figs. 6, 7): name -> (azimuth deg,
#: elevation deg); ``side`` frames the whole model, ``close`` a joint close up
#: (the camera named after a moving joint frames that one; ``close``, the first)
CAMERAS = {"side": (180.0, -5.0), "close": (160.0, -10.0)}


def check_camera(name: str, joints, where: str = "--camera") -> str:
    """``name`` if it is a camera of a scene whose moving joints are ``joints``
    (:data:`CAMERAS`, or a joint's name: that joint close up); else
    ValueError naming the choices."""
    if name in CAMERAS or name in joints:
        return name
    raise ValueError(f"{where} {name!r}: choose side (the whole model), close (the first moving "
                     f"joint close up) or a moving joint of the scene to frame close up: "
                     f"{', '.join(joints) or 'none'}")
FAT_RGBA = (0.96, 0.82, 0.62, 0.16)
def check_surface(name: str, where: str = "--surface") -> str:
    """``name`` if it is one of :data:`SURFACES`; else ValueError naming them."""
    if name not in SURFACES:
        raise ValueError(f"{where} {name!r}: choose smooth (the render surfaces carried by the "
                         f"cells) or cells (the simulation mesh)")
    return name


def _muscle_rgba(i: int, active: bool) -> list:
    if active:
        shades = [(0.85, 0.08, 0.08), (0.95, 0.35, 0.05), (0.75, 0.0, 0.3), (0.95, 0.15, 0.45)]
        r, g, b = shades[i % len(shades)]
    else:
        h = (i * 0.137) % 1.0
        r, g, b = 0.55 + 0.25 * h, 0.35 + 0.15 * (1 - h), 0.35 + 0.2 * h
    return [r, g, b, 1.0]


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``(8, 3)`` corners of the axis-aligned box ``[lo, hi]``."""
    pick = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    return np.where(pick, hi, lo)


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3)


class _Mesh:
    """One deforming mesh: where its vertices come from (``src``, ids into the
    frame's vertices, or ``binding``, a render surface's), its faces, its ids
    in the compiled model."""

    def __init__(self, name: str, faces: np.ndarray, src=None, binding=None, surface=None):
        self.name = name
        #: the render surface it draws (with ``binding``)
        self.surface = surface
        self.faces = np.ascontiguousarray(faces, np.int64)
        self.src = src
        self.binding = binding
        self.mesh_id = -1
        self.geom_id = -1
        #: the model's skin id where it is drawn as a MuJoCo skin (-1: a mesh)
        self.skin_id = -1

    def add_skin(self, spec, rest: np.ndarray, rgba) -> None:
        """Declare this surface as a skin on the world body (its vertices are
        the scene's to overwrite each frame: :meth:`Stage.render`)."""
        n = len(rest)
        sk = spec.add_skin(name=self.name, vert=np.asarray(rest, float).ravel().tolist(),
                           face=self.faces.astype(np.int32).ravel().tolist(), rgba=list(rgba),
                           inflate=0.0)
        sk.bodyname = ["world"]
        sk.bindpos = [0.0, 0.0, 0.0]
        sk.bindquat = [1.0, 0.0, 0.0, 0.0]
        sk.vertid = [list(range(n))]
        sk.vertweight = [[1.0] * n]
        self.skin_id = 0  # resolved by finish
        self._rest = np.array(rest, float)

    def finish(self, model, nvert: int):
        self.buf = np.empty((nvert, 3))
        self.nrm = np.empty((nvert, 3))
        if self.skin_id >= 0:
            self.skin_id = model.skin(self.name).id
            if int(model.skin_vertnum[self.skin_id]) != nvert:
                raise RuntimeError(f"skin {self.name}: the compiler changed its vertex count")
            self.buf[:] = self._rest  # until the first frame
            normals(self.buf, self.faces, self.nrm)
            return
        self.mesh_id = model.mesh(self.name).id
        self.geom_id = model.geom(self.name).id
        self.adr = int(model.mesh_vertadr[self.mesh_id])
        self.n = int(model.mesh_vertnum[self.mesh_id])
        self.nadr = int(model.mesh_normaladr[self.mesh_id])
        self.tadr = int(model.mesh_texcoordadr[self.mesh_id])
        if self.n != nvert or int(model.mesh_normalnum[self.mesh_id]) != nvert:
            raise RuntimeError(f"mesh {self.name}: the compiler changed its vertex count")
        self.pos = model.geom_pos[self.geom_id].copy()
        self.rot = _quat_to_mat(model.geom_quat[self.geom_id])

    def points(self, topo, vert_pos: np.ndarray, folds: np.ndarray) -> np.ndarray:
        """This mesh's vertices at the frame ``vert_pos`` (a render surface's
        held by the frame's fold planes ``folds``, :meth:`Topology.carried`)."""
        if self.binding is not None:
            return topo.carried(self.surface, vert_pos, folds, self.buf)
        return vert_pos[self.src]


def view_rotation(down) -> np.ndarray | None:
    """``(3, 3)`` the smallest rotation taking the unit vector ``down`` to
    ``-z``; None where it is ``-z`` already."""
    a = np.asarray(down, float) / np.linalg.norm(down)
    b = np.array([0.0, 0.0, -1.0])
    c = float(a @ b)
    if c > 1.0 - 1e-12:
        return None
    if c < -1.0 + 1e-12:  # straight up: half a turn about x
        return np.diag([1.0, -1.0, -1.0])
    v = np.cross(a, b)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


class Stage:
    """A renderer for one topology. ``render(vert_pos, body_pos, body_rot, ...)`` -> image.

    Args:
        topo: the run's topology.
        width, height: image size, pixels.
        colormap: ``none``, ``area`` or ``deformation``.
        shadows: draw shadows (slow on a CPU).
        surface: ``smooth`` or ``cells`` (module docstring); a topology
            without render surfaces is drawn as its cells.
    """

    def __init__(self, topo: Topology, width: int = 640, height: int = 480,
                 colormap: str = "none", shadows: bool = False, surface: str = "smooth",
                 antialias: bool = True):
        if colormap not in cmap.COLORMAPS:
            raise ValueError(f"unknown colour map {colormap!r}; choose one of "
                             f"{', '.join(cmap.COLORMAPS)}")
        check_surface(surface, "surface")
        self.topo = topo
        self.colormap = colormap
        self.smooth = surface == "smooth" and bool(topo.surfaces)
        self.width, self.height = int(width), int(height)
        if not (16 <= self.width <= MAX_SIDE and 16 <= self.height <= MAX_SIDE):
            raise ValueError(f"width and height must be 16 to {MAX_SIDE} pixels, got "
                             f"{self.width} x {self.height}")
        spec = mujoco.MjSpec()
        spec.visual.global_.offwidth = max(self.width, 640)
        spec.visual.global_.offheight = max(self.height, 480)
        spec.visual.quality.shadowsize = 1024 if shadows else 0
        # 4x multisampling; off, a frame costs a third (Mesa draws every sample)
        spec.visual.quality.offsamples = 4 if antialias else 0
        spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
        spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
        spec.worldbody.add_light(pos=[-1.5, -1.0, 2.0], dir=[1.0, 0.6, -1.0],
                                 castshadow=bool(shadows))
        spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=[1.0, 1.0, 1.0],
                         rgb2=[0.82, 0.85, 0.9], width=64, height=64)
        nv = len(topo.vert_rest)
        # bones on mocap bodies
        self._bone_body = {}
        for name, (verts, faces, body) in topo.bones.items():
            spec.add_mesh(name=f"bone_{name}", uservert=np.asarray(verts, float).ravel(),
                          userface=np.asarray(faces, np.int32).ravel(),
                          inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL)
            b = spec.worldbody.add_body(name=f"bone_{name}", mocap=True)
            b.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"bone_{name}",
                       contype=0, conaffinity=0, rgba=[0.93, 0.9, 0.82, 1.0])
            self._bone_body[name] = body
        # muscles
        self._muscles = []
        x0 = np.asarray(topo.vert_rest, float)
        for i, name in enumerate(topo.muscle_names):
            if self.smooth and name in topo.surfaces:
                mesh = _Mesh(f"muscle_{name}", topo.surfaces[name].faces,
                             binding=topo.binding(name), surface=name)
                pts = topo.surfaces[name].vertices
            else:
                faces, rings = topo.muscle_surface(name)
                used = np.unique(faces[faces < nv])
                local = np.full(nv + 2, -1, np.int64)
                local[used] = np.arange(len(used))
                local[nv], local[nv + 1] = len(used), len(used) + 1
                # the prism stack and its two cap centres (appended to the frame)
                mesh = _Mesh(f"muscle_{name}", local[faces],
                             src=np.concatenate([used, [nv, nv + 1]]))
                mesh.rings = (rings[0], rings[-1])
                pts = np.concatenate([x0[used], x0[rings[0]].mean(0, keepdims=True),
                                      x0[rings[-1]].mean(0, keepdims=True)])
            mesh.add_skin(spec, pts, _muscle_rgba(i, name in topo.active))
            self._muscles.append(mesh)
        # skin: 4 own vertices per fat cell
        self._skin = None
        if len(topo.fat_cells):
            quads = topo.skin_quads()
            self._quads = quads
            self._rest_area = cmap.quad_areas(x0, quads)
            if self.smooth and SKIN in topo.surfaces:
                skin = _Mesh("skin", topo.surfaces[SKIN].faces, binding=topo.binding(SKIN),
                             surface=SKIN)
                skin_rest = topo.surfaces[SKIN].vertices
            else:
                nq = len(quads)
                b = 4 * np.arange(nq)
                skin = _Mesh("skin", np.concatenate([np.stack([b, b + 1, b + 2], 1),
                                                     np.stack([b, b + 2, b + 3], 1)]),
                             src=quads.ravel())
                skin_rest = x0[skin.src]
            if colormap == "none":
                skin.add_skin(spec, skin_rest, FAT_RGBA)
            else:
                tex = spec.add_texture(name="cmap", type=mujoco.mjtTexture.mjTEXTURE_2D,
                                       width=cmap.NTEX, height=1, nchannel=3)
                tex.data = np.tile(cmap.texture(colormap)[None], (1, 1, 1)).tobytes()
                mat = spec.add_material(name="cmap", emission=0.55, specular=0.1)
                mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "cmap"
                mat.texuniform = False
                spec.add_mesh(name="skin", uservert=skin_rest.ravel(),
                              userface=skin.faces.astype(np.int32).ravel(),
                              usertexcoord=np.full((len(skin_rest), 2), 0.5).ravel(),
                              inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL)
                spec.worldbody.add_geom(name="skin", type=mujoco.mjtGeom.mjGEOM_MESH,
                                        meshname="skin", contype=0, conaffinity=0,
                                        material="cmap", rgba=[1, 1, 1, 1])
            self._skin = skin
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        for m in self._muscles + ([self._skin] if self._skin is not None else []):
            m.finish(self.model, len(m.binding.base) if m.binding is not None else len(m.src))
        self._mocap = {name: self.model.body(f"bone_{name}").mocapid[0] for name in topo.bones}
        self._bone_rest = {name: np.asarray(v, float).mean(axis=0)
                           for name, (v, _, _) in topo.bones.items()}
        try:
            self.renderer = mujoco.Renderer(self.model, self.height, self.width)
        except (mujoco.FatalError, ValueError, RuntimeError) as e:
            raise ValueError(f"could not make a {self.width} x {self.height} off-screen image "
                             f"({e}); try a smaller --width/--height") from None
        self.scene_option = mujoco.MjvOption()
        self.scene_option.flags[mujoco.mjtVisFlag.mjVIS_LIGHT] = False
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        self.camera = mujoco.MjvCamera()
        # bone boxes (8 corners each, reference pose) and the framed points, which
        # follow the limb: updated with every frame
        self._bone_corners = {}
        for name, (v, _, _) in topo.bones.items():
            self._bone_corners[name] = _box_corners(np.min(v, axis=0), np.max(v, axis=0))
        #: the rotation the render applies to the leg's frame so that its gravity
        #: points down (None: it does already)
        self.view = view_rotation(topo.down)
        origin = topo.body_origin if self.view is None else topo.body_origin @ self.view.T
        self._frame_points(x0 if self.view is None else x0 @ self.view.T,
                           self._bone_corners if self.view is None else
                           {k: c @ self.view.T for k, c in self._bone_corners.items()}, origin)
        self.values = None
        #: seconds spent updating and uploading meshes (for the benchmark)
        self.mesh_seconds = 0.0

    # ------------------------------------------------------------------
    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None

    #: a close-up camera frames what lies within this distance of its joint, m
    CLOSE_RADIUS = 0.2

    def _frame_points(self, vert_pos: np.ndarray, bone_corners: dict,
                      body_pos: np.ndarray) -> None:
        """The current points each camera keeps in view: everything (side);
        what lies near its joint (a close-up: the joint's body's origin now,
        ``body_pos (nbody, 3)``; the file's first joint where it names none)."""
        pts = np.concatenate([vert_pos] + list(bone_corners.values()))
        self._framed = {"side": pts}
        joints = self.topo.joint_body
        names = self.topo.body_names
        # the first moving joint: the one whose body is first (parents first)
        first = min(joints, key=lambda j: names.index(joints[j])) if joints else None
        for joint in [None] if first is None else joints:
            centre = (body_pos[names.index(joints[joint])] if joint is not None
                      else self.topo.first_joint_point if self.view is None
                      else self.view @ self.topo.first_joint_point)
            near = pts[np.linalg.norm(pts - centre, axis=1) < self.CLOSE_RADIUS]
            self._framed[joint] = near if len(near) >= 4 else pts
        self._framed["close"] = self._framed[first]

    def set_camera(self, name: str) -> None:
        """Aim camera ``name`` (its azimuth and elevation fixed) at the current
        frame's points and back off until their bounding box fills the image
        with a 10 % margin: the camera follows the moving limb."""
        check_camera(name, list(self.topo.joint_body), "camera")
        az, el = CAMERAS["side" if name == "side" else "close"]
        pts = self._framed[name]
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        centre = 0.5 * (lo + hi)
        a, e = np.radians(az), np.radians(el)
        fwd = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        right = np.cross(fwd, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, fwd)
        corners = _box_corners(lo, hi) - centre
        half_w = np.abs(corners @ right).max()
        half_h = np.abs(corners @ up).max()
        depth = np.abs(corners @ fwd).max()
        tan = np.tan(np.radians(self.model.vis.global_.fovy) / 2)
        aspect = self.width / self.height
        self.camera.lookat[:] = centre
        self.camera.distance = max(1.1 * max(half_h, half_w / aspect) / tan + depth, 0.2)
        self.camera.azimuth = az
        self.camera.elevation = el

    def _upload(self, mesh: _Mesh, pts: np.ndarray, u=None) -> None:
        if mesh.skin_id >= 0:  # kept for render to write into the scene
            if pts is not mesh.buf:
                mesh.buf[:] = pts
            normals(mesh.buf, mesh.faces, mesh.nrm)
            return
        m = self.model
        local = (pts - mesh.pos) @ mesh.rot  # R^T (p - pos), row vectors
        m.mesh_vert[mesh.adr:mesh.adr + mesh.n] = local
        m.mesh_normal[mesh.nadr:mesh.nadr + mesh.n] = normals(local, mesh.faces, mesh.nrm)
        if u is not None and mesh.tadr >= 0:
            m.mesh_texcoord[mesh.tadr:mesh.tadr + mesh.n, 0] = u
        self.renderer._gl_context.make_current()
        mujoco.mjr_uploadMesh(m, self.renderer._mjr_context, mesh.mesh_id)

    def skin_u(self, values: np.ndarray) -> np.ndarray:
        """Texture coordinates of the skin mesh's vertices for per-fat-cell
        ``values``: flat per cell on the cells, interpolated onto the smooth
        skin (cell values averaged to their vertices, then carried as the
        surface is)."""
        if self._skin.binding is None:
            return np.repeat(cmap.to_u(values, self.colormap), 4)
        return cmap.to_u(self._skin.binding.values(self.topo.fat_vertex_mean @ values),
                         self.colormap)

    def colour_values(self, vert_pos: np.ndarray) -> np.ndarray | None:
        """Per-fat-cell values of the colour map at ``vert_pos`` (None for ``none``)."""
        if self.colormap == "area":
            return cmap.area_change(vert_pos, self._rest_area, self._quads)
        if self.colormap == "deformation":
            out = np.empty(len(self.topo.fat_cells))
            n = self.topo.cell_nvert[self.topo.fat_cells]
            for k in np.unique(n):  # one batch per vertex count (fat cells: one)
                sel = n == k
                out[sel] = cmap.deformation_degree(vert_pos, self.topo,
                                                   self.topo.fat_cells[sel])
            return out
        return None

    def update(self, vert_pos: np.ndarray, body_pos: np.ndarray, body_rot: np.ndarray) -> None:
        """Pose the bones and deform the meshes for one frame."""
        import time
        t = time.perf_counter()
        if self.view is not None:  # the leg's frame turned so its gravity points down
            vert_pos = vert_pos @ self.view.T
            body_pos = body_pos @ self.view.T
            body_rot = np.einsum("ij,njk->nik", self.view, body_rot)
        names = self.topo.body_names
        for bone, body in self._bone_body.items():
            b = names.index(body)
            mid = self._mocap[bone]
            # bone meshes are in world coordinates at the reference pose; the
            # body's motion since then: x -> R x + (p - R p0), p0 its rest origin
            self.data.mocap_pos[mid] = body_pos[b] - body_rot[b] @ self._origin_of(body)
            q = np.zeros(4)
            mujoco.mju_mat2Quat(q, np.ascontiguousarray(body_rot[b]).ravel())
            self.data.mocap_quat[mid] = q
        mujoco.mj_kinematics(self.model, self.data)
        corners = {}
        for bone, c in self._bone_corners.items():
            b = names.index(self._bone_body[bone])
            corners[bone] = (c - self._origin_of(self._bone_body[bone])) @ body_rot[b].T \
                + body_pos[b]
        self._frame_points(vert_pos, corners, body_pos)
        folds = self.topo.fold_frames(body_pos, body_rot) if self.smooth else None
        ext = None
        for mesh in self._muscles:
            if mesh.binding is None:  # the prism stack: its cap centres appended
                if ext is None:
                    ext = np.concatenate([vert_pos, np.zeros((2, 3))])
                ext[-2:] = vert_pos[mesh.rings[0]].mean(0), vert_pos[mesh.rings[1]].mean(0)
                self._upload(mesh, ext[mesh.src])
            else:
                self._upload(mesh, mesh.points(self.topo, vert_pos, folds))
        if self._skin is not None:
            self.values = self.colour_values(vert_pos)
            u = None if self.values is None else self.skin_u(self.values)
            self._upload(self._skin, self._skin.points(self.topo, vert_pos, folds), u)
        self.mesh_seconds += time.perf_counter() - t

    def _origin_of(self, body: str) -> np.ndarray:
        return self.topo.body_origin[self.topo.body_names.index(body)]

    def render(self, camera: str = "side") -> np.ndarray:
        """``(height, width, 3)`` uint8 image of the current frame."""
        self.set_camera(camera)
        self.renderer.update_scene(self.data, self.camera, self.scene_option)
        scn = self.renderer.scene
        for mesh in self._muscles + ([self._skin] if self._skin is not None else []):
            if mesh.skin_id >= 0:  # the frame's vertices over MuJoCo's skinning
                a = 3 * int(scn.skinvertadr[mesh.skin_id])
                scn.skinvert[a:a + mesh.buf.size] = mesh.buf.ravel()
                scn.skinnormal[a:a + mesh.nrm.size] = mesh.nrm.ravel()
        return self.renderer.render()
