"""NIfTI label maps (``.nii``, ``.nii.gz``): what TotalSegmentator, 3D Slicer
and ITK-SNAP write.

A NIfTI image is a voxel array with an affine from voxel indices to world
coordinates in RAS+ (x to the subject's right, y anterior, z superior), in
the header's spatial unit. :func:`read_nifti_labels` turns it into the
package's layout (:mod:`hybrid.anatomy.volume`: ``labels[k, i, j]``, slices
along +z, rows along +y, columns along +x, SI metres): nibabel's
``as_closest_canonical`` reorders and flips the voxel axes so that the affine
is as close to RAS+ as axis swaps allow; what remains must be a positive
diagonal (an axis-aligned grid). Decisions:

* An **oblique** affine (a rotation left after the axis swaps, any
  off-diagonal term above 1e-4 of the voxel size) is refused: resample the
  segmentation onto an axis-aligned grid first (3D Slicer "Resample Scalar
  Volume", ``nibabel.processing.resample_from_to``, SimpleITK ``Resample``).
* The **spatial unit** comes from the header (``mm``, ``meter``, ``micron``);
  a header that states none (``unknown``, what a bare ``nibabel.Nifti1Image``
  writes) is refused unless the caller gives the spacing (a tissue table's
  ``spacing_m``), because the voxel sizes could then be millimetres or
  anything: most of all for an anisotropic grid, where a wrong guess also
  distorts the shape.
* **Labels** must be whole numbers >= 0 (stored as integers or as floats
  holding integers, after the header's scaling); a trailing axis of length
  1 (``(x, y, z, 1)``) is dropped, other 4-D images are refused.
"""

from __future__ import annotations

import pathlib

import numpy as np

#: metres per header spatial unit
UNITS = {"mm": 1e-3, "meter": 1.0, "micron": 1e-6}
#: largest off-diagonal term of the canonical affine, relative to the voxel size
OBLIQUE_TOL = 1e-4
SUFFIXES = (".nii", ".nii.gz")


def is_nifti(path) -> bool:
    name = pathlib.Path(path).name.lower()
    return any(name.endswith(s) for s in SUFFIXES)


def read_nifti_labels(path, spacing=None, max_voxels: int | None = None):
    """``(labels (nslice, nrow, ncol) int, spacing (3,) m, origin (3,) m)`` of a
    NIfTI label map, in the package's axis layout. ``spacing`` (slice, row,
    col, m) overrides the header's (and is what a header without a spatial
    unit needs). ValueError names the problem and the fix."""
    try:
        import nibabel as nib
    except ImportError:  # pragma: no cover - a dependency
        raise ValueError("reading NIfTI needs nibabel: pip install nibabel") from None
    path = pathlib.Path(path)
    try:
        img = nib.load(str(path))
    except Exception as e:  # nibabel raises several kinds for a bad file
        raise ValueError(f"{path} is not a readable NIfTI image: {e}") from None
    if len(img.shape) == 4 and img.shape[3] == 1:
        img = img.slicer[..., 0]
    if len(img.shape) != 3:
        raise ValueError(f"{path}: a label map must be 3-D, got shape {img.shape}")
    if max_voxels is not None and int(np.prod(img.shape)) > max_voxels:
        raise ValueError(f"{path}: at most {max_voxels:,} voxels, got shape {img.shape}")
    if not np.all(np.isfinite(img.affine)):
        raise ValueError(f"{path}: the image's affine is not finite "
                         f"({np.round(img.affine, 4).tolist()}); fix its header (qform/sform)")
    if np.any(np.abs(np.linalg.det(img.affine[:3, :3])) == 0):
        raise ValueError(f"{path}: the image's affine is singular (a voxel size of 0); fix its "
                         f"header's pixdim")
    try:
        canon = nib.as_closest_canonical(img)
    except Exception as e:  # nibabel's own, for an affine it cannot orient
        raise ValueError(f"{path}: the image's orientation cannot be read ({e}); fix its "
                         f"header (qform/sform)") from None
    a = canon.affine[:3, :3]
    diag = np.diag(a)
    off = a - np.diag(diag)
    if np.any(diag <= 0) or np.abs(off).max() > OBLIQUE_TOL * np.abs(diag).max():
        raise ValueError(
            f"{path}: the image grid is oblique to the RAS axes (affine {np.round(a, 4).tolist()}); "
            f"resample the segmentation onto an axis-aligned grid first (3D Slicer: Resample "
            f"Scalar Volume; nibabel.processing.resample_from_to; SimpleITK Resample)")
    unit = canon.header.get_xyzt_units()[0]
    if spacing is None and unit not in UNITS:
        raise ValueError(
            f"{path}: the header states no spatial unit ({unit!r}), so its voxel sizes "
            f"{tuple(float(z) for z in np.abs(diag))} could be millimetres or anything; set it "
            f"(nibabel: img.header.set_xyzt_units('mm'); the tools above write mm) or give "
            f"spacing_m (slice, row, col) in metres in the tissue table")
    scale = UNITS.get(unit, 1e-3)
    try:
        data = np.asanyarray(canon.dataobj)
    except Exception as e:  # a truncated or damaged file: zlib's, gzip's, nibabel's errors
        raise ValueError(f"{path}: its voxel data cannot be read ({type(e).__name__}: {e}); "
                         f"the file is truncated or damaged: write it again") from None
    if not np.issubdtype(data.dtype, np.integer):
        if not np.issubdtype(data.dtype, np.floating) or not np.all(np.isfinite(data)) \
                or np.any(data != np.round(data)):
            raise ValueError(f"{path}: a label map holds whole numbers; this image holds "
                             f"{data.dtype} values that are not (an intensity image, or "
                             f"interpolated labels: resample with nearest neighbour)")
        if data.size and (data.min() < 0 or data.max() > 2**31 - 1):
            raise ValueError(f"{path}: labels must be in [0, 2^31), found "
                             f"{data.min():g} to {data.max():g}")
        data = data.astype(np.int64)
    # canonical voxel axes (i, j, k) run along (x, y, z): ours are (z, y, x)
    labels = np.ascontiguousarray(np.transpose(data, (2, 1, 0)))
    zooms = diag * scale
    out_spacing = np.array([zooms[2], zooms[1], zooms[0]]) if spacing is None \
        else np.asarray(spacing, float)
    origin = canon.affine[:3, 3] * scale
    return labels, out_spacing, origin


def write_nifti_labels(path, labels: np.ndarray, spacing, origin) -> None:
    """Write ``labels[k, i, j]`` (the package's layout, SI) as a NIfTI label map
    in RAS+ millimetres (``.nii`` or ``.nii.gz``): for exchanging a phantom or
    a build with Slicer or ITK-SNAP."""
    import nibabel as nib
    sp = np.asarray(spacing, float) * 1e3
    affine = np.diag([sp[2], sp[1], sp[0], 1.0])
    affine[:3, 3] = np.asarray(origin, float) * 1e3
    data = np.transpose(np.asarray(labels), (2, 1, 0))
    img = nib.Nifti1Image(data.astype(np.int16 if data.max() < 2**15 else np.int32), affine)
    img.header.set_xyzt_units("mm")
    nib.save(img, str(path))
