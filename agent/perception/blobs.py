"""Blob labelling and top-fraction thresholds (wrappers over :mod:`blob_kernels`, plus references)."""

from __future__ import annotations

import numpy as np

from agent.perception.blob_kernels import label8, label_pixel_set, top_fraction_threshold


def _check_mask(mask, name="mask"):
    if not isinstance(mask, np.ndarray):
        raise ValueError(f"{name}: must be a numpy array, got {type(mask).__name__}")
    if mask.ndim != 2:
        raise ValueError(f"{name}: must be 2-D (H, W), got ndim={mask.ndim}")
    if mask.dtype not in (np.bool_, np.uint8):
        raise ValueError(f"{name}: dtype must be bool or uint8, got {mask.dtype}")
    m = np.ascontiguousarray(mask)
    return m.view(np.uint8) if m.dtype == np.bool_ else m


def label_blobs(mask) -> tuple[np.ndarray, np.ndarray]:
    """8-connected components of ``mask``; with a uint8 class image, of each class separately.

    Returns
    -------
    labels : (H, W) int32, 0 = background, blobs numbered 1..n in raster order of first pixel.
    sizes : (n + 1,) int32, ``sizes[k]`` pixel count of blob k (``sizes[0]`` = 0).
    """
    m = _check_mask(mask)
    h, w = m.shape
    labels = np.empty(h * w, np.int32)
    sizes = np.zeros(h * w + 1, np.int32)
    n = label8(m, labels, sizes)
    return labels.reshape(h, w), sizes[: n + 1].copy()


def label_blobs_reference(mask) -> tuple[np.ndarray, int]:
    """``scipy.ndimage.label`` with the 3x3 structure, run per class value (tests only)."""
    from scipy import ndimage

    m = np.asarray(mask)
    out = np.zeros(m.shape, np.int32)
    n_total = 0
    for cls in np.unique(m[m != 0]):
        lab, n = ndimage.label(m == cls, structure=np.ones((3, 3), int))
        out[lab > 0] = lab[lab > 0] + n_total
        n_total += int(n)
    return out, n_total


def _check_top_range(lo, hi, fraction) -> tuple[int, int]:
    if not (0.0 < fraction <= 1.0):
        raise ValueError(f"fraction: must be within (0, 1], got {fraction!r}")
    lo, hi = int(lo), int(hi)
    if hi < lo or hi - lo > 10_000_000:
        raise ValueError(f"lo, hi: need lo <= hi and a range of at most 1e7, got [{lo}, {hi}]")
    return lo, hi


def top_threshold(values, mask, lo: int, hi: int, fraction: float) -> tuple[int, int]:
    """Integer threshold ``t`` keeping (about) the ``fraction`` largest masked values (``>= t``).

    ``t`` is the smallest value with at most ``ceil(fraction * n)`` masked values ``>= t``, unless
    the largest value alone is more frequent, in which case it is kept whole. Values are clipped to
    ``[lo, hi]``. Returns ``(t, n_kept)``; ``n_kept = 0`` when nothing is masked.
    """
    m = _check_mask(mask)
    if not isinstance(values, np.ndarray) or values.ndim != 2:
        raise ValueError("values: must be a 2-D numpy array")
    if values.shape != m.shape:
        raise ValueError(f"values: shape {values.shape} differs from mask shape {m.shape}")
    if values.dtype != np.int32:
        raise ValueError(f"values: dtype must be int32, got {values.dtype}")
    lo, hi = _check_top_range(lo, hi, fraction)
    t, n = top_fraction_threshold(np.ascontiguousarray(values), m, lo, hi, float(fraction))
    return int(t), int(n)


def top_threshold_values(values, lo: int, hi: int, fraction: float) -> tuple[int, int]:
    """:func:`top_threshold` of a compact set of values: the same threshold as ``top_threshold``
    on an image holding ``values`` at its masked pixels (no image, no mask, no scan of either).

    Parameters
    ----------
    values : (n,) int32, e.g. the heights of the body's candidate pixels.
    lo, hi, fraction : as :func:`top_threshold`.
    """
    if not isinstance(values, np.ndarray) or values.ndim != 1:
        raise ValueError("values: must be a 1-D numpy array")
    if values.dtype != np.int32:
        raise ValueError(f"values: dtype must be int32, got {values.dtype}")
    lo, hi = _check_top_range(lo, hi, fraction)
    v = np.ascontiguousarray(values).reshape(1, -1)
    t, n = top_fraction_threshold(v, np.ones(v.shape, np.uint8), lo, hi, float(fraction))
    return int(t), int(n)


def top_threshold_reference(values, mask, lo: int, hi: int, fraction: float) -> tuple[int, int]:
    """Plain-numpy version of :func:`top_threshold` (tests only)."""
    x = np.clip(values[np.asarray(mask, bool)].astype(np.int64), lo, hi)
    if x.size == 0:
        return hi + 1, 0
    k = max(1, int(np.ceil(fraction * x.size)))
    top = int(x.max())
    n_top = int((x == top).sum())
    if n_top > k:
        return top, n_top
    too_many = np.unique(x)[[int((x >= t).sum()) > k for t in np.unique(x)]]
    if too_many.size == 0:
        return lo, int(x.size)
    t = int(too_many.max()) + 1
    return t, int((x >= t).sum())


def label_pixels(flat_idx, shape, classes=None) -> tuple[np.ndarray, int]:
    """8-connected blobs of a set of pixels, labelled on their bounding box only.

    Parameters
    ----------
    flat_idx : (n,) integer flat indices ``v * W + u`` of distinct pixels of an ``shape`` image.
    shape : (H, W).
    classes : (n,) uint8 in 1..255, optional; pixels join only within a class (default: one class).

    Returns
    -------
    labels : (n,) int32, the blob (1..n_blobs) of each pixel, numbered in raster order of the
        blobs' first pixels (as :func:`label_blobs` numbers them).
    n_blobs : int
    """
    idx = np.asarray(flat_idx)
    if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
        raise ValueError(f"flat_idx: must be a 1-D integer array, got {idx.dtype} ndim={idx.ndim}")
    h, w = (int(s) for s in shape)
    if idx.size == 0:
        return np.zeros(0, np.int32), 0
    if classes is None:
        cls = np.ones(idx.size, np.uint8)
    else:
        cls = np.asarray(classes)
        if cls.shape != idx.shape or cls.dtype != np.uint8:
            raise ValueError("classes: must be a uint8 array of flat_idx's shape with values in 1..255")
    labels = np.empty(idx.size, np.int32)
    # one kernel call: the range checks, the bounding box, the labelling and the gather
    n = label_pixel_set(idx, np.ascontiguousarray(cls), h * w, w, labels)
    if n == -1:
        raise ValueError(f"flat_idx: indices must be within [0, {h * w}), got [{idx.min()}, {idx.max()}]")
    if n == -2:
        raise ValueError("classes: must be a uint8 array of flat_idx's shape with values in 1..255")
    return labels, int(n)
