"""numba kernel: the upper-body mask (pixels above the bench inside the workspace) and per-pixel
cell coordinates. No I/O, no validation: call through :mod:`agent.perception.segment`.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def upper_body(
    depth,
    dir_x,
    dir_y,
    dir_z,
    pos_mm,
    box_mm,
    keep_out_mm,
    jump_limit,
    min_support,
    mask,
    x_mm,
    y_mm,
    h_mm,
    kept,
):
    """Segment the upper body and compute the cell coordinates of its pixels.

    A pixel is kept when its reading is non-zero, its cell point lies in the workspace box
    ``x in [box[0], box[1]]``, ``y in [box[2], box[3]]``, height in ``(box[4], box[5]]`` (mm),
    outside every keep-out volume (known fixtures: the parts box's walls and bottom), and at least ``min_support`` of its 8 neighbours are kept too with a depth within
    ``jump_limit`` of its own. The support test drops flying pixels (in-between readings on
    depth edges) and speckle, which would otherwise bridge body parts in the graph.

    Parameters
    ----------
    depth : (H, W) uint16 mm.
    dir_x, dir_y, dir_z : (H, W) float64, cell-frame ray direction per metre of camera depth.
    pos_mm : (3,) float64, camera centre in the cell frame, mm.
    box_mm : (6,) float64, x_lo, x_hi, y_lo, y_hi, h_lo, h_hi in mm.
    keep_out_mm : (n, 6) float64, closed volumes x_lo, x_hi, y_lo, y_hi, z_lo, z_hi in mm.
    jump_limit : int mm; min_support : int in 0..8.
    mask : (H, W) uint8 out, zeroed by the caller.
    x_mm, y_mm, h_mm : (H, W) int32 out, cell coordinates (mm) of the pixels inside the workspace
        box (before the keep-out and support tests), 0 elsewhere; zeroed by the caller.
    kept : (H * W,) int32 out; the first ``n_kept`` entries are the kept pixels' flat indices in
        raster order.

    Returns
    -------
    n_kept : int
    """
    h, w = depth.shape
    # the outputs arrive zeroed (np.zeros: untouched pages cost nothing); only box pixels are written
    n_cand = 0
    for v in range(h):
        for u in range(w):
            d = depth[v, u]
            if d == 0:
                continue
            # height first: most pixels (bench, floor) stop here
            z = pos_mm[2] + d * dir_z[v, u]
            if not (z > box_mm[4] and z <= box_mm[5]):
                continue
            x = pos_mm[0] + d * dir_x[v, u]
            y = pos_mm[1] + d * dir_y[v, u]
            if not (x >= box_mm[0] and x <= box_mm[1] and y >= box_mm[2] and y <= box_mm[3]):
                continue
            x_mm[v, u] = np.int32(np.round(x))
            y_mm[v, u] = np.int32(np.round(y))
            h_mm[v, u] = np.int32(np.round(z))
            keep = True
            for k in range(keep_out_mm.shape[0]):
                if (
                    keep_out_mm[k, 0] <= x <= keep_out_mm[k, 1]
                    and keep_out_mm[k, 2] <= y <= keep_out_mm[k, 3]
                    and keep_out_mm[k, 4] <= z <= keep_out_mm[k, 5]
                ):
                    keep = False
                    break
            if keep:
                mask[v, u] = 1
                kept[n_cand] = v * w + u
                n_cand += 1
    if min_support <= 0:
        return n_cand
    # support pass on the first-pass mask; the survivors are compacted in place (raster order kept)
    survives = np.empty(n_cand, np.bool_)
    for i in range(n_cand):
        node = kept[i]
        v = node // w
        u = node - v * w
        d0 = np.int64(depth[v, u])
        count = 0
        for dv in range(-1, 2):
            vv = v + dv
            if vv < 0 or vv >= h:
                continue
            for du in range(-1, 2):
                uu = u + du
                if (du == 0 and dv == 0) or uu < 0 or uu >= w:
                    continue
                if mask[vv, uu] != 0:
                    dd = np.int64(depth[vv, uu]) - d0
                    if -jump_limit <= dd <= jump_limit:
                        count += 1
        survives[i] = count >= min_support
    n = 0
    for i in range(n_cand):
        node = kept[i]
        if survives[i]:
            kept[n] = node
            n += 1
        else:
            mask[node // w, node % w] = 0
    return n
