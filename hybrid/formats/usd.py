"""Universal Scene Description (``.usdc``, ``.usda``, ``.usdz``) of an animation.

For long runs and the film tools (usdview, Blender, Houdini, Omniverse):
one stage with

* every deforming mesh (:class:`hybrid.formats.animation.MorphMesh`: the
  skin, each muscle) as a ``UsdGeom.Mesh`` whose ``points`` (and extent) are
  time-sampled, one sample per frame: the file grows linearly with the
  frames, with no per-frame bookkeeping beside the points;
* every bone (:class:`~hybrid.formats.animation.RigidMesh`) as a
  ``UsdGeom.Xform`` with a time-sampled transform and its mesh under it;
* time code k at ``k / fps`` s from the run's first frame:
  ``timeCodesPerSecond`` (and ``framesPerSecond``) the frame rate,
  ``startTimeCode``/``endTimeCode`` the run's frames, so a viewer plays the
  whole run; Z up and metres declared (``upAxis``, ``metersPerUnit``);
  ``subdivisionScheme = none`` (the meshes are drawn as they are).

Needs ``usd-core`` (Pixar's package, the ``usd`` extra): :func:`require`
names it when it is missing.
"""

from __future__ import annotations

import pathlib
import re
import tempfile

import numpy as np

from ..outputs import AtomicFile
from .animation import Animation

SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")


def require():
    """``pxr`` (Usd, UsdGeom, Sdf, Gf, Vt, UsdUtils), or a ``ValueError`` naming the package."""
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, UsdUtils, Vt
    except ImportError:
        raise ValueError("USD output needs Pixar's usd-core: pip install usd-core "
                         "(the 'usd' extra)") from None
    return Usd, UsdGeom, Sdf, Gf, Vt, UsdUtils


def _prim_name(name: str) -> str:
    """A valid USD prim name for ``name``."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return s if s and not s[0].isdigit() else f"_{s}"


def _write_stage(path: str, anim: Animation) -> None:
    Usd, UsdGeom, Sdf, Gf, Vt, _ = require()
    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    fps = float(anim.fps)
    codes = np.rint((np.asarray(anim.times, float) - anim.times[0]) * fps * 1e6) / 1e6
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(float(codes[0]))
    stage.SetEndTimeCode(float(codes[-1]))
    root = UsdGeom.Xform.Define(stage, f"/{_prim_name(anim.name)}")
    stage.SetDefaultPrim(root.GetPrim())
    base = root.GetPath()

    def mesh(where, faces, rgba):
        m = UsdGeom.Mesh.Define(stage, where)
        faces = np.asarray(faces, np.int32)
        m.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, np.int32)))
        m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.ravel()))
        m.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        m.CreateDoubleSidedAttr(True)
        m.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, rgba[:3]))]))
        if rgba[3] < 1:
            m.CreateDisplayOpacityAttr(Vt.FloatArray([float(rgba[3])]))
        return m

    for mm in anim.morphs:
        m = mesh(base.AppendChild(_prim_name(mm.name)), mm.faces, mm.rgba)
        pts, ext = m.CreatePointsAttr(), m.CreateExtentAttr()
        frames = np.asarray(mm.frames, np.float32)
        for code, x in zip(codes, frames):
            pts.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(x)), float(code))
            ext.Set(Vt.Vec3fArray([Gf.Vec3f(*map(float, x.min(0))),
                                   Gf.Vec3f(*map(float, x.max(0)))]), float(code))
    for r in anim.rigids:
        x = UsdGeom.Xform.Define(stage, base.AppendChild(_prim_name(r.name)))
        op = x.AddTransformOp()
        for code, rot, t in zip(codes, np.asarray(r.rotation, float),
                                np.asarray(r.translation, float)):
            m4 = np.eye(4)
            m4[:3, :3] = rot.T  # USD's row vectors: p' = p M
            m4[3, :3] = t
            op.Set(Gf.Matrix4d(m4.tolist()), float(code))
        m = mesh(x.GetPath().AppendChild("mesh"), r.faces, r.rgba)
        v = np.asarray(r.vertices, np.float32)
        m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(v)))
        m.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, v.min(0))),
                                          Gf.Vec3f(*map(float, v.max(0)))]))
    stage.GetRootLayer().Save()


def write_usd(path, anim: Animation) -> pathlib.Path:
    """Write ``anim`` into ``path`` (``.usd``/``.usdc`` binary, ``.usda`` text,
    ``.usdz`` a zipped ``.usdc``), under a temporary name until finished."""
    path = pathlib.Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(f"a USD file ends in {', '.join(SUFFIXES)}, got {path.name!r}")
    _, _, Sdf, _, _, UsdUtils = require()
    anim.check()
    with AtomicFile(path) as out:
        # USD picks the format by the suffix: write under a name that keeps it
        with tempfile.TemporaryDirectory(dir=out.tmp.parent, prefix=".usd-") as d:
            layer = pathlib.Path(d) / f"{_prim_name(path.stem)}{'.usdc' if suffix == '.usdz' else suffix}"
            _write_stage(str(layer), anim)
            if suffix == ".usdz":
                packed = pathlib.Path(d) / f"{_prim_name(path.stem)}.usdz"
                if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(layer)), str(packed)):
                    raise OSError(f"could not package {path.name} as usdz")
                layer = packed
            layer.replace(out.tmp)
    return out.path
