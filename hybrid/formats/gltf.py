"""glTF 2.0 binary (``.glb``) with animation: deforming meshes and moving nodes.

One file, one scene, that Blender (File > Import > glTF 2.0) and other
viewers open as an animation:

* a deforming mesh (:class:`MorphMesh`) stores its first frame as the base
  shape and every frame as a morph target (a displacement per vertex); its
  node's ``weights`` are animated so that frame k has target k at weight 1,
  linearly blended in between;
* a rigid mesh (:class:`RigidMesh`) stays as it is and its node moves:
  ``translation`` and ``rotation`` tracks;
* everything hangs under one root node that turns our Z-up world into
  glTF's Y-up (so the limb stands upright after import).

Written with numpy and the standard library (the format is a JSON chunk and
a binary chunk); units metres and seconds, as glTF's are.
"""

from __future__ import annotations

import dataclasses
import json
import struct

import numpy as np

from ..outputs import AtomicFile

_FLOAT, _UINT = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
#: Z-up (ours) to Y-up (glTF): -90 degrees about x, as a quaternion (x, y, z, w)
Z_UP_TO_Y_UP = (-np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5))


@dataclasses.dataclass
class MorphMesh:
    """``frames (F, V, 3)`` positions of ``V`` vertices; ``faces (T, 3)``."""

    name: str
    frames: np.ndarray
    faces: np.ndarray
    rgba: tuple = (0.8, 0.8, 0.8, 1.0)


@dataclasses.dataclass
class RigidMesh:
    """``vertices (V, 3)`` and ``faces`` moved by ``translation (F, 3)`` and
    ``rotation (F, 3, 3)``: ``x -> R x + t`` at frame k."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    translation: np.ndarray
    rotation: np.ndarray
    rgba: tuple = (0.9, 0.9, 0.85, 1.0)


def mat_to_quat(r: np.ndarray) -> np.ndarray:
    """``(F, 3, 3)`` rotations -> ``(F, 4)`` unit quaternions ``(x, y, z, w)``."""
    from scipy.spatial.transform import Rotation
    return Rotation.from_matrix(np.asarray(r, float)).as_quat()


class _Builder:
    def __init__(self):
        self.bin = bytearray()
        self.views, self.accessors = [], []

    def add(self, array: np.ndarray, kind: str, target=None, minmax: bool = False) -> int:
        a = np.ascontiguousarray(array, np.uint32 if kind == "SCALAR_UINT" else np.float32)
        while len(self.bin) % 4:
            self.bin.append(0)
        view = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": a.nbytes}
        if target is not None:
            view["target"] = target
        self.bin += a.tobytes()
        self.views.append(view)
        gl_type = "SCALAR" if kind == "SCALAR_UINT" else kind
        comps = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[gl_type]
        acc = {"bufferView": len(self.views) - 1, "componentType":
               _UINT if kind == "SCALAR_UINT" else _FLOAT,
               "count": int(a.size // comps), "type": gl_type}
        if minmax:
            flat = a.reshape(-1, comps)
            acc["min"] = flat.min(axis=0).astype(float).tolist()
            acc["max"] = flat.max(axis=0).astype(float).tolist()
        self.accessors.append(acc)
        return len(self.accessors) - 1


def write_animated_glb(path, times, morphs=(), rigids=(), name: str = "hybrid"):
    """Write ``morphs`` and ``rigids`` animated over ``times (F,)`` s into ``path``."""
    times = np.asarray(times, float)
    nframe = len(times)
    if nframe < 1 or np.any(np.diff(times) <= 0) or not np.isfinite(times).all():
        raise ValueError("an animation needs strictly increasing, finite frame times")
    b = _Builder()
    meshes, nodes, materials, channels, samplers = [], [], [], [], []
    t_acc = b.add(times, "SCALAR", minmax=True)

    def material(rgba):
        materials.append({"pbrMetallicRoughness": {"baseColorFactor": [float(c) for c in rgba],
                                                   "metallicFactor": 0.0,
                                                   "roughnessFactor": 0.8},
                          "doubleSided": True,
                          **({"alphaMode": "BLEND"} if rgba[3] < 1 else {})})
        return len(materials) - 1

    def sampler(output: int, interpolation: str = "LINEAR") -> int:
        samplers.append({"input": t_acc, "output": output, "interpolation": interpolation})
        return len(samplers) - 1

    for m in morphs:
        f = np.asarray(m.frames, float)
        if f.ndim != 3 or f.shape[0] != nframe or f.shape[2] != 3 or not np.isfinite(f).all():
            raise ValueError(f"mesh {m.name!r}: frames must be finite, ({nframe}, V, 3)")
        base = f[0]
        prim = {"attributes": {"POSITION": b.add(base, "VEC3", _ARRAY_BUFFER, minmax=True)},
                "indices": b.add(np.asarray(m.faces).ravel(), "SCALAR_UINT",
                                 _ELEMENT_ARRAY_BUFFER),
                "material": material(m.rgba)}
        if nframe > 1:
            prim["targets"] = [{"POSITION": b.add(f[k] - base, "VEC3", _ARRAY_BUFFER,
                                                  minmax=True)} for k in range(nframe)]
        meshes.append({"name": m.name, "primitives": [prim],
                       **({"weights": [0.0] * nframe} if nframe > 1 else {})})
        nodes.append({"name": m.name, "mesh": len(meshes) - 1})
        if nframe > 1:
            channels.append({"sampler": sampler(b.add(np.eye(nframe).ravel(), "SCALAR")),
                             "target": {"node": len(nodes) - 1, "path": "weights"}})
    for r in rigids:
        prim = {"attributes": {"POSITION": b.add(r.vertices, "VEC3", _ARRAY_BUFFER,
                                                 minmax=True)},
                "indices": b.add(np.asarray(r.faces).ravel(), "SCALAR_UINT",
                                 _ELEMENT_ARRAY_BUFFER),
                "material": material(r.rgba)}
        meshes.append({"name": r.name, "primitives": [prim]})
        q = mat_to_quat(r.rotation)
        nodes.append({"name": r.name, "mesh": len(meshes) - 1,
                      "translation": np.asarray(r.translation[0], float).tolist(),
                      "rotation": q[0].tolist()})
        n = len(nodes) - 1
        channels.append({"sampler": sampler(b.add(r.translation, "VEC3")),
                         "target": {"node": n, "path": "translation"}})
        channels.append({"sampler": sampler(b.add(q, "VEC4")),
                         "target": {"node": n, "path": "rotation"}})
    nodes.append({"name": name, "rotation": list(Z_UP_TO_Y_UP),
                  "children": list(range(len(nodes)))})
    doc = {"asset": {"version": "2.0", "generator": "hybrid"},
           "scene": 0, "scenes": [{"name": name, "nodes": [len(nodes) - 1]}],
           "nodes": nodes, "meshes": meshes, "materials": materials,
           "accessors": b.accessors, "bufferViews": b.views,
           "buffers": [{"byteLength": len(b.bin)}]}
    if channels:
        doc["animations"] = [{"name": name, "channels": channels, "samplers": samplers}]
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    binary = bytes(b.bin) + b"\0" * (-len(b.bin) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    with AtomicFile(path) as out:
        with open(out.tmp, "wb") as fh:
            fh.write(struct.pack("<4sII", b"glTF", 2, total))
            fh.write(struct.pack("<I4s", len(js), b"JSON") + js)
            fh.write(struct.pack("<I4s", len(binary), b"BIN\0") + binary)
    return out.path
