"""Label volumes: the slice images tissues are built from.

A :class:`LabelVolume` is an integer array ``labels (nslice, nrow, ncol)``
(0 = background) with its geometry in SI units:

* ``spacing (3,)``: slice distance, row pitch, column pitch, m;
* ``origin (3,)``: physical position ``(x, y, z)`` of voxel ``[0, 0, 0]``, m.

Axis convention (the phantom's, and what the rest of the package assumes):
column index grows along +x (lateral for the right limb), row index along +y
(anterior), slice index along +z (up, superior). Voxel ``[k, i, j]`` sits at
``origin + (j * spacing[2], i * spacing[1], k * spacing[0])``.

Files: HDF5 with a dataset ``labels`` and attributes ``spacing_m``,
``origin_m``; NIfTI (``.nii``, ``.nii.gz``: the geometry from its affine,
:mod:`hybrid.formats.nifti`); or ``.npy`` with the geometry given by the
caller (or in the tissue table JSON as ``spacing_m`` / ``origin_m``).
"""

from __future__ import annotations

import dataclasses
import pathlib

import h5py
import numpy as np

from .table import SPACING_RANGE_M, TissueTable

#: bounds on a label volume (each axis; all voxels), so one file cannot make a
#: build run for minutes or fill the memory
MAX_AXIS = 4096
MAX_VOXELS = 200_000_000
AXES = "labels[k, i, j]: k -> +z (superior), i -> +y (anterior), j -> +x (lateral, right limb)"


@dataclasses.dataclass(frozen=True, eq=False)
class LabelVolume:
    labels: np.ndarray
    spacing: np.ndarray
    origin: np.ndarray

    def __post_init__(self):
        if self.labels.ndim != 3:
            raise ValueError(f"a label volume must be 3-D (slice, row, col), got shape "
                             f"{self.labels.shape}")
        if not np.issubdtype(self.labels.dtype, np.integer):
            raise ValueError(f"labels must be integers, got {self.labels.dtype}")
        if min(self.labels.shape) < 1 or max(self.labels.shape) > MAX_AXIS \
                or self.labels.size > MAX_VOXELS:
            raise ValueError(f"a label volume must have 1 to {MAX_AXIS} voxels along each axis "
                             f"and at most {MAX_VOXELS:,} in all, got shape {self.labels.shape}")
        if self.labels.min() < 0:
            raise ValueError(f"labels must be >= 0 (0 is background), found {self.labels.min()}")
        sp = np.asarray(self.spacing, float)
        lo, hi = SPACING_RANGE_M
        if sp.shape != (3,) or not np.all(np.isfinite(sp)) or np.any(sp < lo) or np.any(sp > hi):
            raise ValueError(f"spacing must be 3 numbers in [{lo:g}, {hi:g}] m (slice, row, "
                             f"col), got {np.asarray(self.spacing).tolist()!r}: check the "
                             f"file's voxel size and unit")
        og = np.asarray(self.origin, float)
        if og.shape != (3,) or not np.all(np.isfinite(og)):
            raise ValueError(f"origin must be 3 finite numbers in metres, got {self.origin!r}")
        object.__setattr__(self, "spacing", sp)
        object.__setattr__(self, "origin", og)

    @property
    def nslice(self) -> int:
        return self.labels.shape[0]

    def slice_z(self, k) -> np.ndarray:
        return self.origin[2] + np.asarray(k) * self.spacing[0]

    def pixel_to_xy(self, colrow: np.ndarray) -> np.ndarray:
        """``(n, 2)`` pixel ``(col, row)`` -> ``(n, 2)`` physical ``(x, y)``, m."""
        return self.origin[:2] + colrow * self.spacing[[2, 1]]

    def save(self, path) -> None:
        with h5py.File(path, "w") as f:
            f.create_dataset("labels", data=self.labels, compression="gzip", compression_opts=9,
                             shuffle=True, chunks=(1,) + self.labels.shape[1:])
            f.attrs["spacing_m"] = self.spacing
            f.attrs["origin_m"] = self.origin
            f.attrs["axes"] = AXES


def load_volume(path, spacing=None, origin=None) -> LabelVolume:
    """Read a label volume from ``.h5``/``.hdf5``, ``.nii``/``.nii.gz`` or ``.npy``.

    ``spacing``/``origin`` (m) override or, for ``.npy``, supply the geometry.
    """
    from ..formats.nifti import is_nifti, read_nifti_labels
    path = pathlib.Path(path)
    if not path.exists():
        raise ValueError(f"label volume {path} does not exist")
    if path.is_dir():
        raise ValueError(f"label volume {path} is a directory; give the file")
    if is_nifti(path):
        labels, nspacing, norigin = read_nifti_labels(path, spacing, MAX_VOXELS)
        spacing = nspacing
        origin = norigin if origin is None else origin
    elif path.suffix in (".h5", ".hdf5"):
        try:
            with h5py.File(path, "r") as f:
                if not isinstance(f.get("labels"), h5py.Dataset):
                    raise ValueError(f"{path}: no dataset 'labels'")
                d = f["labels"]
                if d.ndim != 3 or d.size > MAX_VOXELS:
                    raise ValueError(f"{path}: 'labels' must be 3-D with at most "
                                     f"{MAX_VOXELS:,} voxels, got shape {d.shape}")
                labels = d[()]
                spacing = f.attrs.get("spacing_m") if spacing is None else spacing
                origin = f.attrs.get("origin_m", (0.0, 0.0, 0.0)) if origin is None else origin
        except OSError as e:
            raise ValueError(f"{path} is not a readable HDF5 file: {e}") from None
    elif path.suffix == ".npy":
        try:
            labels = np.load(path, allow_pickle=False, mmap_mode="r")
        except (ValueError, OSError, EOFError) as e:
            raise ValueError(f"{path} is not a readable .npy array: {e}") from None
        if labels.ndim != 3 or labels.size > MAX_VOXELS:
            raise ValueError(f"{path}: labels must be 3-D with at most {MAX_VOXELS:,} voxels, "
                             f"got shape {labels.shape}")
        labels = np.array(labels)
        origin = (0.0, 0.0, 0.0) if origin is None else origin
    else:
        raise ValueError(f"{path}: unsupported format; use .h5, .nii, .nii.gz or .npy")
    if spacing is None:
        raise ValueError(f"{path}: spacing is missing; give spacing_m (slice, row, col) in "
                         f"metres in the file's attributes or the tissue table")
    try:
        spacing = np.asarray(spacing, float)
        origin = np.asarray(origin, float)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: spacing_m and origin_m must be 3 numbers each (m), got "
                         f"{spacing!r} and {origin!r}") from None
    return LabelVolume(np.asarray(labels), spacing, origin)


def check_against_table(volume: LabelVolume, table: TissueTable) -> None:
    """Every table label is in the volume and every volume label in the table."""
    present = set(np.unique(volume.labels).tolist()) - {0}
    if not present:
        raise ValueError("the label volume is empty (only background, label 0)")
    known = {t.label for t in table.tissues}
    missing = sorted(known - present)
    if missing:
        names = [t.name for t in table.tissues if t.label in missing]
        raise ValueError(f"tissues {names} (labels {missing}) are in the table but not in the "
                         f"volume; remove them from the table or fix the segmentation")
    extra = sorted(present - known)
    if extra:
        raise ValueError(f"labels {extra} are in the volume but not in the tissue table; add "
                         f"them to the table (or relabel them 0)")
