"""numba kernel: an opening of a pixel mask by a disc of metric radius (the hand core).

No I/O, no validation: call through :func:`agent.perception.thickness.open_by_radius`.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _column_distance(img, src_value, border_is_src, cap, out):
    """Per pixel: rows (px) to the nearest source pixel (``(img != 0) == src_value``) of its
    column, capped at ``cap``.

    ``border_is_src``: the rows just beyond the image count as source pixels. Swept row by
    row with one running count per column (contiguous inner loops, not strided columns).
    """
    h, w = img.shape
    run = np.empty(w, np.int32)
    start = 0 if border_is_src else cap
    for c in range(w):
        run[c] = start
    for r in range(h):
        for c in range(w):
            if (img[r, c] != 0) == src_value:
                run[c] = 0
            elif run[c] < cap:
                run[c] += 1
            out[r, c] = run[c]
    for c in range(w):
        run[c] = start
    for r in range(h - 1, -1, -1):
        for c in range(w):
            if (img[r, c] != 0) == src_value:
                run[c] = 0
            elif run[c] < cap:
                run[c] += 1
            if run[c] < out[r, c]:
                out[r, c] = run[c]


@njit(cache=True)
def open_by_radius(inside, mask, mm_per_px, radius_mm, opened, border_inside=False):
    """Mask pixels covered by a disc of metric radius ``radius_mm`` lying inside ``inside``.

    A morphological opening with a disc whose size in pixels follows the local scale: a mask
    pixel is a *core* pixel when its Euclidean distance (px) to the nearest pixel outside
    ``inside`` (beyond the image border counts as outside, or with ``border_inside`` as
    inside: a body cut by the field of view goes on beyond it), times its ``mm_per_px``, is at least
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
    col = np.empty((h, w), np.int32)
    _column_distance(inside, False, not border_inside, cap, col)  # distance to the outside
    beyond = cap if border_inside else 0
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
                        gg = beyond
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
    _column_distance(core, True, False, cap, col)  # distance to the core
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


@njit(cache=True)
def open_body_by_radius(
    depth, mask, height, v0, v1, u0, u1, inv_f, radius_mm, edge_mm, low_mm, out, border_inside=False
):
    """:func:`open_by_radius` on the window ``[v0:v1, u0:u1]`` of a depth frame's body mask.

    ``inside`` = mask or no reading (a pixel without a reading is no edge of the body), except,
    with ``edge_mm > 0``, a mask pixel lower than ``low_mm`` with a 4-neighbour in the mask more
    than ``edge_mm`` higher (``height``, (H, W) mm; read only then): the lower side of a step
    from something lying low to a body part over it; ``mm_per_px`` = depth * ``inv_f``
    (``inv_f`` = 1 / focal length in px); the window's edge is outside, or with
    ``border_inside`` inside (for a window reaching the image border). Writes the window of
    ``out`` ((H, W) uint8, zero elsewhere left as it is). Returns the number of core pixels.
    """
    hh = v1 - v0
    ww = u1 - u0
    inside = np.empty((hh, ww), np.uint8)
    m = np.empty((hh, ww), np.uint8)
    s = np.empty((hh, ww), np.float64)
    h, w = depth.shape
    for r in range(hh):
        for c in range(ww):
            d = depth[v0 + r, u0 + c]
            mk = mask[v0 + r, u0 + c]
            m[r, c] = 1 if mk != 0 else 0
            inside[r, c] = 1 if (mk != 0 or d == 0) else 0
            s[r, c] = d * inv_f
            if edge_mm > 0 and mk != 0 and height[v0 + r, u0 + c] < low_mm:
                hp = float(height[v0 + r, u0 + c])
                vv = v0 + r
                uu = u0 + c
                for k in range(4):
                    if k == 0:
                        nv, nu = vv - 1, uu
                    elif k == 1:
                        nv, nu = vv + 1, uu
                    elif k == 2:
                        nv, nu = vv, uu - 1
                    else:
                        nv, nu = vv, uu + 1
                    if nv < 0 or nv >= h or nu < 0 or nu >= w:
                        continue
                    if mask[nv, nu] != 0 and float(height[nv, nu]) - hp > edge_mm:
                        inside[r, c] = 0
                        break
    opened = np.empty((hh, ww), np.uint8)
    n_core = open_by_radius(inside, m, s, radius_mm, opened, border_inside)
    for r in range(hh):
        for c in range(ww):
            out[v0 + r, u0 + c] = opened[r, c]
    return n_core
