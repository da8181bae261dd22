"""numba kernel: an opening of a pixel mask by a disc of metric radius (the hand core).

No I/O, no validation: call through :func:`agent.perception.thickness.open_by_radius`.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _column_distance(src, border_is_src, cap, out):
    """Per pixel: rows (px) to the nearest ``src`` pixel of its column, capped at ``cap``.

    ``border_is_src``: the rows just beyond the image count as ``src`` pixels.
    """
    h, w = src.shape
    for c in range(w):
        run = 0 if border_is_src else cap
        for r in range(h):
            if src[r, c]:
                run = 0
            elif run < cap:
                run += 1
            out[r, c] = run
        run = 0 if border_is_src else cap
        for r in range(h - 1, -1, -1):
            if src[r, c]:
                run = 0
            elif run < cap:
                run += 1
            if run < out[r, c]:
                out[r, c] = run


@njit(cache=True)
def open_by_radius(inside, mask, mm_per_px, radius_mm, opened):
    """Mask pixels covered by a disc of metric radius ``radius_mm`` lying inside ``inside``.

    A morphological opening with a disc whose size in pixels follows the local scale: a mask
    pixel is a *core* pixel when its Euclidean distance (px) to the nearest pixel outside
    ``inside`` (the image border counts as outside), times its ``mm_per_px``, is at least
    ``radius_mm``; a mask pixel is *opened* when a core pixel lies within ``radius_mm`` of it at
    its own scale. Thin things (narrower than ``2 radius_mm``) lose all their pixels; wide ones
    keep theirs up to rounded corners.

    Distances are only needed up to the radius, so the exact Euclidean distance is bounded:
    per column the distance to the nearest source pixel capped just above the largest radius in
    pixels, then per pixel the minimum of ``du^2 + column^2`` over the columns within the
    radius. Thresholded, that equals the unbounded transform (tested against scipy).

    Parameters
    ----------
    inside : (H, W) uint8, non-zero where the disc may lie.
    mask : (H, W) uint8, the pixels that may be kept (a subset of ``inside``).
    mm_per_px : (H, W) float64 > 0 at ``mask`` pixels, the pixel size (mm) there.
    radius_mm : float > 0.
    opened : (H, W) uint8 out.

    Returns
    -------
    n_core : int, number of core pixels (0 = nothing survives the opening).
    """
    h, w = inside.shape
    for r in range(h):
        for c in range(w):
            opened[r, c] = 0
    # largest radius in pixels over the mask; columns are capped just above it
    s_min = np.inf
    for r in range(h):
        for c in range(w):
            if mask[r, c] != 0 and mm_per_px[r, c] < s_min:
                s_min = mm_per_px[r, c]
    if s_min == np.inf:
        return 0
    k_max = int(np.ceil(radius_mm / s_min))
    cap = k_max + 1
    outside = np.empty((h, w), np.uint8)
    for r in range(h):
        for c in range(w):
            outside[r, c] = 1 if inside[r, c] == 0 else 0
    col = np.empty((h, w), np.int32)
    _column_distance(outside, True, cap, col)
    r2 = radius_mm * radius_mm
    core = np.zeros((h, w), np.uint8)
    n_core = 0
    for r in range(h):
        for c in range(w):
            if mask[r, c] == 0:
                continue
            s = mm_per_px[r, c]
            t2 = r2 / (s * s)  # threshold in px^2
            g = col[r, c]
            if g * g < t2:
                continue
            k = int(np.ceil(np.sqrt(t2)))
            is_core = True
            for du in range(1, k + 1):
                d2 = du * du
                if d2 >= t2:
                    break
                for cc in (c - du, c + du):
                    if cc < 0 or cc >= w:
                        gg = 0  # beyond the image: outside
                    else:
                        gg = col[r, cc]
                    if d2 + gg * gg < t2:
                        is_core = False
                        break
                if not is_core:
                    break
            if is_core:
                core[r, c] = 1
                n_core += 1
    if n_core == 0:
        return 0
    _column_distance(core, False, cap, col)
    for r in range(h):
        for c in range(w):
            if mask[r, c] == 0:
                continue
            s = mm_per_px[r, c]
            t2 = r2 / (s * s)
            g = col[r, c]
            if g * g <= t2:
                opened[r, c] = 1
                continue
            k = int(np.ceil(np.sqrt(t2)))
            for du in range(1, k + 1):
                d2 = du * du
                if d2 > t2:
                    break
                hit = False
                for cc in (c - du, c + du):
                    if cc >= 0 and cc < w:
                        gg = col[r, cc]
                        if d2 + gg * gg <= t2:
                            hit = True
                            break
                if hit:
                    opened[r, c] = 1
                    break
    return n_core
