"""An animated scene as the writers take it (:mod:`.gltf`, :mod:`.usd`):
deforming meshes, rigid meshes moved by their nodes, frame times; and its
resampling to a frame rate.

Units: metres and seconds; our Z-up world (each writer declares or turns it).
"""

from __future__ import annotations

import dataclasses

import numpy as np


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


@dataclasses.dataclass
class Animation:
    """``times (F,)`` s, strictly increasing, and what moves over them;
    ``fps``: the frame rate the times are sampled at (frames per second)."""

    name: str
    times: np.ndarray
    fps: float
    morphs: list
    rigids: list

    def check(self) -> None:
        """Refuse times or shapes a writer cannot store."""
        t = np.asarray(self.times, float)
        if len(t) < 1 or not np.isfinite(t).all() or np.any(np.diff(t) <= 0):
            raise ValueError("an animation needs strictly increasing, finite frame times")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"an animation's frame rate must be positive, got {self.fps}")
        for m in self.morphs:
            f = np.asarray(m.frames)
            if f.ndim != 3 or f.shape[0] != len(t) or f.shape[2] != 3 or not np.isfinite(f).all():
                raise ValueError(f"mesh {m.name!r}: frames must be finite, ({len(t)}, V, 3)")
        for r in self.rigids:
            if (len(r.translation) != len(t) or len(r.rotation) != len(t)
                    or not np.isfinite(r.translation).all() or not np.isfinite(r.rotation).all()):
                raise ValueError(f"bone {r.name!r}: finite poses for each of {len(t)} frames")


def frame_rate(times) -> float:
    """Frames per second of results frames ``times`` (their median spacing)."""
    t = np.asarray(times, float)
    return 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else 1.0


def resample_weights(times, fps: float):
    """``(new_times, lo, w)``: frames every ``1 / fps`` s from ``times[0]``
    to at most ``times[-1]``; each is ``(1 - w) * frame[lo] + w * frame[lo + 1]``
    (``lo + 1`` clipped to the last frame)."""
    t = np.asarray(times, float)
    n = int(np.floor((t[-1] - t[0]) * fps + 1e-9)) + 1
    new = t[0] + np.arange(n) / fps
    lo = np.clip(np.searchsorted(t, new, side="right") - 1, 0, len(t) - 1)
    hi = np.minimum(lo + 1, len(t) - 1)
    span = t[hi] - t[lo]
    w = np.where(span > 0, (new - t[lo]) / np.where(span > 0, span, 1.0), 0.0)
    return new, lo, np.clip(w, 0.0, 1.0)


def blend(a: np.ndarray, lo: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Frames ``a (F, ...)`` linearly blended at :func:`resample_weights`' ``lo, w``."""
    hi = np.minimum(lo + 1, len(a) - 1)
    shape = (-1,) + (1,) * (a.ndim - 1)
    return a[lo] * (1 - w).reshape(shape) + a[hi] * w.reshape(shape)


def blend_rotations(r: np.ndarray, lo: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Rotations ``(F, 3, 3)`` interpolated (spherically) at ``lo, w``."""
    from scipy.spatial.transform import Rotation
    hi = np.minimum(lo + 1, len(r) - 1)
    a, b = Rotation.from_matrix(r[lo]), Rotation.from_matrix(r[hi])
    step = (a.inv() * b).as_rotvec()
    return (a * Rotation.from_rotvec(step * w[:, None])).as_matrix()


def resample(anim: Animation, fps: float) -> Animation:
    """``anim`` at ``fps`` frames per second (linear in positions, spherical in rotations)."""
    new, lo, w = resample_weights(anim.times, fps)
    morphs = [dataclasses.replace(m, frames=blend(np.asarray(m.frames, float), lo, w))
              for m in anim.morphs]
    rigids = [dataclasses.replace(r, translation=blend(np.asarray(r.translation, float), lo, w),
                                  rotation=blend_rotations(np.asarray(r.rotation, float), lo, w))
              for r in anim.rigids]
    return Animation(anim.name, new, float(fps), morphs, rigids)
