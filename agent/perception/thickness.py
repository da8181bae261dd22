"""Distance transform and the hand-core opening (wrappers over :mod:`thickness_kernels`).

Why: seen from above, what a hand holds or touches (a part, the assembly lying on the bench, the
screwgun) joins the hand's blob without a depth jump, and its far end becomes the geodesically
farthest pixel. Those objects are thinner than a hand or a forearm (the virtual cell's parts are
4-5.6 cm across, the gun 5.2 cm; a hand 8.6 cm, a forearm 7.2 cm), so an opening by a disc of
~3.4 cm radius removes them and keeps the hand (docs/perception.md, "Hand core").

:func:`open_by_radius_reference` is the scipy version of :func:`open_by_radius` (tests only).
"""

from __future__ import annotations

import numpy as np

from agent.perception.thickness_kernels import open_body_by_radius as _open_body_kernel
from agent.perception.thickness_kernels import open_by_radius as _open_kernel


def _check_2d(a, name, dtypes, shape=None):
    if not isinstance(a, np.ndarray):
        raise ValueError(f"{name}: must be a numpy array, got {type(a).__name__}")
    if a.ndim != 2:
        raise ValueError(f"{name}: must be 2-D (H, W), got ndim={a.ndim}")
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name}: shape {a.shape} differs from {shape}")
    if a.dtype not in dtypes:
        raise ValueError(f"{name}: dtype must be one of {[np.dtype(d).name for d in dtypes]}, got {a.dtype}")
    a = np.ascontiguousarray(a)
    return a.view(np.uint8) if a.dtype == np.bool_ else a


def open_by_radius(inside, mask, mm_per_px, radius_mm: float) -> np.ndarray:
    """(H, W) uint8: the ``mask`` pixels that a disc of ``radius_mm`` lying in ``inside`` covers.

    Parameters
    ----------
    inside : (H, W) bool/uint8, where the disc may lie; the image border is outside.
    mask : (H, W) bool/uint8, the pixels that may be kept.
    mm_per_px : (H, W) float64 > 0 where ``mask``, the pixel size (mm) at each pixel.
    radius_mm : float > 0.
    """
    ins = _check_2d(inside, "inside", (np.bool_, np.uint8))
    m = _check_2d(mask, "mask", (np.bool_, np.uint8), ins.shape)
    s = _check_2d(mm_per_px, "mm_per_px", (np.float64,), ins.shape)
    radius_mm = float(radius_mm)
    if not np.isfinite(radius_mm) or radius_mm <= 0:
        raise ValueError(f"radius_mm: must be finite and > 0, got {radius_mm!r}")
    if m.size and np.any(~(s[m != 0] > 0.0)):
        raise ValueError("mm_per_px: must be > 0 (and not NaN) at every mask pixel")
    opened = np.zeros(ins.shape, np.uint8)
    if ins.size:
        _open_kernel(ins, m, s, radius_mm, opened)
    return opened


def body_hand_core(
    depth,
    mask,
    inv_focal_px: float,
    radius_mm: float,
    height_mm=None,
    edge_mm: float = 0.0,
    low_mm: float = np.inf,
    border_inside: bool = False,
) -> np.ndarray:
    """(H, W) uint8: :func:`open_by_radius` of a body mask on its bounding box, from the depth.

    ``inside`` = ``mask`` or no reading (``depth == 0``: a dropout or shadow is no edge of the
    body, else every dropout inside a hand would shrink its core), the box's edge is outside,
    ``mm_per_px = depth * inv_focal_px``. Zero outside the box; all zero for an empty mask.
    With ``edge_mm > 0`` the low side of a step is outside too: a body pixel lower than
    ``low_mm`` with a 4-neighbour in the mask more than ``edge_mm`` higher (the gun lying on the
    bench beside a forearm reaching over it then does not widen the forearm for the disc).

    Parameters
    ----------
    depth : (H, W) uint16 mm.
    mask : (H, W) uint8, the body (depth > 0 wherever it is set).
    inv_focal_px : float > 0, 1 / focal length (px).
    radius_mm : float > 0.
    height_mm : (H, W) int32, height of each pixel (mm); needed when ``edge_mm > 0``.
    edge_mm : float >= 0, 0 = steps are no edge.
    low_mm : float, only pixels lower than this can be the low side of an edge.
    border_inside : bool, beyond the image border counts as inside (the body goes on there):
        the disc fits a hand the border cuts.
    """
    d = _check_2d(depth, "depth", (np.uint16,))
    m = _check_2d(mask, "mask", (np.bool_, np.uint8), d.shape)
    inv_focal_px, radius_mm = float(inv_focal_px), float(radius_mm)
    if not (np.isfinite(inv_focal_px) and inv_focal_px > 0):
        raise ValueError(f"inv_focal_px: must be finite and > 0, got {inv_focal_px!r}")
    if not np.isfinite(radius_mm) or radius_mm <= 0:
        raise ValueError(f"radius_mm: must be finite and > 0, got {radius_mm!r}")
    edge_mm = float(edge_mm)
    if not (np.isfinite(edge_mm) and edge_mm >= 0):
        raise ValueError(f"edge_mm: must be finite and >= 0, got {edge_mm!r}")
    low_mm = float(low_mm)
    if np.isnan(low_mm):
        raise ValueError("low_mm: must not be NaN")
    if edge_mm > 0:
        if height_mm is None:
            raise ValueError("height_mm: needed when edge_mm > 0")
        hgt = _check_2d(height_mm, "height_mm", (np.int32,), d.shape)
    else:
        hgt = np.zeros((1, 1), np.int32)
    out = np.zeros(d.shape, np.uint8)
    rows = np.flatnonzero(m.any(axis=1))
    if rows.size == 0:
        return out
    cols = np.flatnonzero(m.any(axis=0))
    # The image border is no edge of the body (a hand at the border goes on beyond the field of
    # view), the window's edges inside the image are: with the window grown by the disc's
    # largest radius in pixels, the only edges within a disc of the mask are the image's.
    grow = int(np.ceil(radius_mm / (float(d[m != 0].min()) * inv_focal_px))) + 1 if border_inside else 0
    h, w = d.shape
    _open_body_kernel(
        d,
        m,
        hgt,
        max(0, int(rows[0]) - grow),
        min(h, int(rows[-1]) + 1 + grow),
        max(0, int(cols[0]) - grow),
        min(w, int(cols[-1]) + 1 + grow),
        inv_focal_px,
        radius_mm,
        edge_mm,
        low_mm,
        out,
        border_inside,
    )
    return out


def open_by_radius_reference(inside, mask, mm_per_px, radius_mm: float) -> np.ndarray:
    """``scipy.ndimage`` version of :func:`open_by_radius` (tests only)."""
    from scipy import ndimage

    ins = np.pad(np.asarray(inside, bool), 1)
    m = np.pad(np.asarray(mask, bool), 1)
    s = np.pad(np.asarray(mm_per_px, np.float64), 1, constant_values=1.0)
    r2 = float(radius_mm) ** 2
    core = m & (ndimage.distance_transform_edt(ins) ** 2 * s * s >= r2)
    if not core.any():
        return np.zeros(np.asarray(inside).shape, np.uint8)
    near = ndimage.distance_transform_edt(~core) ** 2 * s * s <= r2
    return (m & near)[1:-1, 1:-1].astype(np.uint8)
