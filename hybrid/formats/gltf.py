"""glTF 2.0 binary (``.glb``) with animation: deforming meshes and moving nodes.

One file, one scene, that Blender (File > Import > glTF 2.0) and other
viewers open as an animation (:class:`hybrid.formats.animation.Animation`):

* a deforming mesh (:class:`MorphMesh`) stores its first frame as the base
  shape and every later frame as a morph target (a displacement per
  vertex, in one buffer view a mesh); its node's ``weights`` are animated
  so that frame k > 0 has target k - 1 at weight 1, linearly blended in
  between. Every mesh has one target per later frame, so all of them share
  one weights accessor, and it is sparse (the F x (F - 1) weight matrix
  holds F - 1 ones): the file grows linearly with the frames, the vertex
  positions being nearly all of it (JSON bounds of each target beside);
* a rigid mesh (:class:`RigidMesh`) stays as it is and its node moves:
  ``translation`` and ``rotation`` tracks;
* every track shares one time accessor; everything hangs under one root
  node that turns our Z-up world into glTF's Y-up (so the limb stands
  upright after import).

Written with numpy and the standard library (the format is a JSON chunk and
a binary chunk); units metres and seconds, as glTF's are.
"""

from __future__ import annotations

import json
import struct

import numpy as np

from ..outputs import AtomicFile
from .animation import Animation, MorphMesh, RigidMesh

_FLOAT, _UINT = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
#: Z-up (ours) to Y-up (glTF): -90 degrees about x, as a quaternion (x, y, z, w)
Z_UP_TO_Y_UP = (-np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5))

__all__ = ["MorphMesh", "RigidMesh", "Z_UP_TO_Y_UP", "mat_to_quat", "morph_position_bytes",
           "read_glb_json", "write_animated_glb"]


def mat_to_quat(r: np.ndarray) -> np.ndarray:
    """``(F, 3, 3)`` rotations -> ``(F, 4)`` unit quaternions ``(x, y, z, w)``."""
    from scipy.spatial.transform import Rotation
    return Rotation.from_matrix(np.asarray(r, float)).as_quat()


class _Builder:
    def __init__(self):
        self.bin = bytearray()
        self.views, self.accessors = [], []

    def view(self, a: np.ndarray, target=None) -> int:
        """A buffer view holding ``a``'s bytes."""
        while len(self.bin) % 4:
            self.bin.append(0)
        view = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": a.nbytes}
        if target is not None:
            view["target"] = target
        self.bin += a.tobytes()
        self.views.append(view)
        return len(self.views) - 1

    def one_hot_frames(self, nframe: int) -> int:
        """The weights of ``F - 1`` targets over F frames as a sparse
        accessor (zeros, F - 1 ones): frame 0 shows none (the base shape),
        frame k target k - 1."""
        k = np.arange(1, nframe, dtype=np.uint32)
        self.accessors.append({
            "componentType": _FLOAT, "count": nframe * (nframe - 1), "type": "SCALAR",
            "sparse": {"count": nframe - 1,
                       "indices": {"bufferView": self.view(k * np.uint32(nframe) - 1),
                                   "componentType": _UINT},
                       "values": {"bufferView": self.view(np.ones(nframe - 1, np.float32))}}})
        return len(self.accessors) - 1

    def add(self, array: np.ndarray, kind: str, target=None, minmax: bool = False) -> int:
        a = np.ascontiguousarray(array, np.uint32 if kind == "SCALAR_UINT" else np.float32)
        self.view(a, target)
        gl_type = "SCALAR" if kind == "SCALAR_UINT" else kind
        comps = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[gl_type]
        acc = {"bufferView": len(self.views) - 1, "componentType":
               _UINT if kind == "SCALAR_UINT" else _FLOAT,
               "count": int(a.size // comps), "type": gl_type}
        if minmax:
            acc.update(_bounds(a.reshape(-1, comps)))
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def add_frames(self, frames: np.ndarray) -> list[int]:
        """``(F, V, 3)`` vertex displacements as F VEC3 accessors into one buffer view."""
        a = np.ascontiguousarray(frames, np.float32)
        view = self.view(a, _ARRAY_BUFFER)
        self.views[view]["byteStride"] = 12  # shared by the F accessors
        step = a.shape[1] * 12
        for k in range(len(a)):
            self.accessors.append({"bufferView": view, "byteOffset": k * step,
                                   "componentType": _FLOAT, "count": a.shape[1], "type": "VEC3",
                                   **_bounds(a[k])})
        return list(range(len(self.accessors) - len(a), len(self.accessors)))


def _short(values: np.ndarray) -> list[float]:
    """float32 values as the shortest decimals that read back as the same
    float32 (the JSON stays small; the bounds stay exact)."""
    return [float(np.format_float_positional(v, unique=True, trim="0")) for v in values]


def _bounds(flat: np.ndarray) -> dict:
    """An accessor's ``min`` and ``max`` (every POSITION accessor needs them)."""
    return {"min": _short(flat.min(axis=0)), "max": _short(flat.max(axis=0))}


def write_animated_glb(path, anim: Animation):
    """Write ``anim`` into ``path`` (``.glb``)."""
    anim.check()
    times = np.asarray(anim.times, float)
    nframe = len(times)
    b = _Builder()
    meshes, nodes, materials, channels, samplers = [], [], [], [], []
    t_acc = b.add(times, "SCALAR", minmax=True)
    weights = b.one_hot_frames(nframe) if nframe > 1 and anim.morphs else None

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

    for m in anim.morphs:
        f = np.asarray(m.frames, float)
        base = f[0]
        prim = {"attributes": {"POSITION": b.add(base, "VEC3", _ARRAY_BUFFER, minmax=True)},
                "indices": b.add(np.asarray(m.faces).ravel(), "SCALAR_UINT",
                                 _ELEMENT_ARRAY_BUFFER),
                "material": material(m.rgba)}
        if nframe > 1:
            prim["targets"] = [{"POSITION": a} for a in b.add_frames(f[1:] - base)]
        meshes.append({"name": m.name, "primitives": [prim]})  # default weights: zeros
        nodes.append({"name": m.name, "mesh": len(meshes) - 1})
        if nframe > 1:
            channels.append({"sampler": sampler(weights),
                             "target": {"node": len(nodes) - 1, "path": "weights"}})
    for r in anim.rigids:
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
    name = anim.name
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


def read_glb_json(path) -> dict:
    """The JSON chunk of a ``.glb`` file."""
    with open(path, "rb") as fh:
        head = fh.read(20)
        n = struct.unpack("<I", head[12:16])[0]
        return json.loads(fh.read(n))


def morph_position_bytes(doc: dict) -> int:
    """The vertex positions a glTF animation must carry: each deforming
    mesh's vertices at every frame (base shape and targets), float32 bytes;
    what its file size is compared with."""
    total = 0
    for m in doc["meshes"]:
        prim = m["primitives"][0]
        if "targets" in prim:
            n = doc["accessors"][prim["attributes"]["POSITION"]]["count"]
            total += 12 * n * (1 + len(prim["targets"]))
    return total

