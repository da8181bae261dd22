"""numba kernel: the upper-body mask (pixels above the bench inside the workspace) and per-pixel
cell coordinates. No I/O, no validation: call through :mod:`agent.perception.segment`.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _lower_ok(f, lo, strict):
    return f > lo if strict else f >= lo


@njit(cache=True)
def _holds(f, which, lo, hi, strict):
    """Test ``which`` (0: the lower bound, 1: the upper bound) of :func:`_axis_range` at ``f``."""
    return _lower_ok(f, lo, strict) if which == 0 else f <= hi


@njit(cache=True)
def _switch(pos, dirn, which, lo, hi, strict, l, r):
    """The last ``d`` in ``[l, r)`` where test ``which`` has the value it has at ``l`` (it has the
    other at ``r``): a binary search, the test being monotone in ``d``."""
    at_l = _holds(pos + float(l) * dirn, which, lo, hi, strict)
    while r - l > 1:
        m = (l + r) // 2
        if _holds(pos + float(m) * dirn, which, lo, hi, strict) == at_l:
            l = m
        else:
            r = m
    return l


@njit(cache=True)
def _axis_range(pos, dirn, lo, hi, strict, a0, b0):
    """The integer depths ``d`` in ``[a0, b0]`` with ``lo < pos + d * dirn <= hi`` (``lo <=`` unless
    ``strict``), as ``(a, b)``; ``a > b`` if there are none.

    ``pos + d * dirn`` is evaluated exactly as :func:`upper_body` evaluates it, and it is monotone
    in ``d`` (IEEE rounding is monotone): each of the two tests holds on a run of depths that
    reaches ``a0`` or ``b0``, and a binary search finds the run's other end.
    """
    if a0 > b0:
        return a0, b0
    if dirn == 0.0:
        f = pos + float(a0) * dirn
        if _lower_ok(f, lo, strict) and f <= hi:
            return a0, b0
        return 1, 0
    a, b = a0, b0
    for which in range(2):  # 0: the lower test, 1: the upper test
        up = (dirn > 0.0) == (which == 0)  # the test holds on the depths from some d up
        ok_a = _holds(pos + float(a) * dirn, which, lo, hi, strict)
        ok_b = _holds(pos + float(b) * dirn, which, lo, hi, strict)
        if up:
            if not ok_b:
                return 1, 0
            if not ok_a:
                a = _switch(pos, dirn, which, lo, hi, strict, a, b) + 1
        else:
            if not ok_a:
                return 1, 0
            if not ok_b:
                b = _switch(pos, dirn, which, lo, hi, strict, a, b)
    return a, b


@njit(cache=True)
def box_depth_ranges(dir_x, dir_y, dir_z, pos_mm, box_mm, keep_out_mm, d_lo, d_span, ko_bits):
    """Per pixel, the readings whose cell point lies in the workspace box, once per camera.

    The box test of a pixel depends on its reading ``d`` only, and each of its six comparisons
    holds on a run of ``d`` values (the cell point moves monotonically along the ray), so the
    readings that pass are exactly ``d_lo <= d <= d_lo + d_span`` (``d >= 1``): :func:`upper_body`
    then tests two integers instead of computing the point of every pixel. Likewise bit ``k`` of
    ``ko_bits`` is set when some reading in that range puts the point in keep-out volume ``k``
    (only those volumes are tested, with the same float comparisons as before).

    Parameters
    ----------
    dir_x, dir_y, dir_z : (H, W) float64, cell-frame ray direction per metre of camera depth.
    pos_mm : (3,) float64; box_mm : (6,) float64; keep_out_mm : (n <= 8, 6) float64, as in
        :func:`upper_body`.
    d_lo, d_span : (H, W) uint16 out; a pixel no reading of which is in the box gets 0, 0.
    ko_bits : (H, W) uint8 out.
    """
    h, w = dir_z.shape
    for v in range(h):
        for u in range(w):
            a, b = _axis_range(pos_mm[2], dir_z[v, u], box_mm[4], box_mm[5], True, 1, 65535)
            a, b = _axis_range(pos_mm[0], dir_x[v, u], box_mm[0], box_mm[1], False, a, b)
            a, b = _axis_range(pos_mm[1], dir_y[v, u], box_mm[2], box_mm[3], False, a, b)
            if a > b:
                d_lo[v, u] = 0
                d_span[v, u] = 0
                ko_bits[v, u] = 0
                continue
            d_lo[v, u] = a
            d_span[v, u] = b - a
            bits = 0
            for k in range(keep_out_mm.shape[0]):
                p, q = _axis_range(pos_mm[2], dir_z[v, u], keep_out_mm[k, 4], keep_out_mm[k, 5], False, a, b)
                p, q = _axis_range(pos_mm[0], dir_x[v, u], keep_out_mm[k, 0], keep_out_mm[k, 1], False, p, q)
                p, q = _axis_range(pos_mm[1], dir_y[v, u], keep_out_mm[k, 2], keep_out_mm[k, 3], False, p, q)
                if p <= q:
                    bits |= 1 << k
            ko_bits[v, u] = bits


@njit(cache=True)
def upper_body(
    depth,
    d_lo,
    d_span,
    ko_bits,
    dir_x,
    dir_y,
    dir_z,
    pos_mm,
    keep_out_mm,
    jump_limit,
    min_support,
    flags,
    clear,
    mask,
    x_mm,
    y_mm,
    h_mm,
    kept,
):
    """Segment the upper body and compute the cell coordinates of its pixels.

    A pixel is kept when its reading is non-zero, its cell point lies in the workspace box
    ``x in [box[0], box[1]]``, ``y in [box[2], box[3]]``, height in ``(box[4], box[5]]`` (mm),
    outside every keep-out volume (known fixtures: the parts box's walls and bottom), and at
    least ``min_support`` of its 8 neighbours are kept too with a depth within ``jump_limit`` of
    its own. The support test drops flying pixels (in-between readings on depth edges) and
    speckle, which would otherwise bridge body parts in the graph.

    The box test is the per-pixel reading range of :func:`box_depth_ranges` (exactly the float
    test, precomputed per camera): a branch-free pass flags the pixels in range, then only those
    are visited, eight flags at a time.

    Parameters
    ----------
    depth : (H, W) uint16 mm, C-contiguous.
    d_lo, d_span, ko_bits : (H, W) from :func:`box_depth_ranges` for this camera and box.
    dir_x, dir_y, dir_z : (H, W) float64, cell-frame ray direction per metre of camera depth.
    pos_mm : (3,) float64, camera centre in the cell frame, mm.
    keep_out_mm : (n, 6) float64, closed volumes x_lo, x_hi, y_lo, y_hi, z_lo, z_hi in mm.
    jump_limit : int mm; min_support : int in 0..8.
    flags : (8 * ceil(H * W / 8),) uint8 scratch: the pixels in the box on return.
    clear : bool, the outputs hold the previous call's results (with ``flags`` as it returned):
        zero them where it wrote them first; else they arrive zeroed.
    mask : (H, W) uint8 out, zero on entry (or as ``clear`` says).
    x_mm, y_mm, h_mm : (H, W) int32 out, cell coordinates (mm) of the pixels inside the workspace
        box (before the keep-out and support tests), 0 elsewhere; zero on entry (or as ``clear`` says).
    kept : (H * W,) int32 out; the first ``n_kept`` entries are the kept pixels' flat indices in
        raster order.

    Returns
    -------
    n_kept : int
    """
    h, w = depth.shape
    n_pix = h * w
    d_flat = depth.ravel()
    lo_flat = d_lo.ravel()
    sp_flat = d_span.ravel()
    kb_flat = ko_bits.ravel()
    dx_flat = dir_x.ravel()
    dy_flat = dir_y.ravel()
    dz_flat = dir_z.ravel()
    m_flat = mask.ravel()
    x_flat = x_mm.ravel()
    y_flat = y_mm.ravel()
    z_flat = h_mm.ravel()
    px, py, pz = pos_mm[0], pos_mm[1], pos_mm[2]
    f64 = flags.view(np.uint64)
    if clear:
        # the previous call wrote only its box pixels (its flags)
        for j in range(f64.shape[0]):
            if f64[j] == 0:
                continue
            for i in range(8 * j, 8 * j + 8):
                if flags[i] != 0:
                    m_flat[i] = 0
                    x_flat[i] = 0
                    y_flat[i] = 0
                    z_flat[i] = 0
    # d in [lo, lo + span] <=> (d - lo) mod 2^16 <= span (lo + span <= 65535); d = 0 never passes
    for i in range(n_pix):
        flags[i] = (np.uint16(d_flat[i] - lo_flat[i]) <= sp_flat[i]) & (d_flat[i] != 0)
    for i in range(n_pix, flags.shape[0]):
        flags[i] = 0
    n_cand = 0
    for j in range(f64.shape[0]):
        if f64[j] == 0:
            continue
        for i in range(8 * j, 8 * j + 8):
            if flags[i] == 0:
                continue
            d = d_flat[i]
            # height first, as the box test computed it
            z = pz + d * dz_flat[i]
            x = px + d * dx_flat[i]
            y = py + d * dy_flat[i]
            x_flat[i] = np.int32(np.round(x))
            y_flat[i] = np.int32(np.round(y))
            z_flat[i] = np.int32(np.round(z))
            bits = kb_flat[i]
            if bits != 0:
                out = False
                for k in range(keep_out_mm.shape[0]):
                    if (bits >> k) & 1 and (
                        keep_out_mm[k, 0] <= x <= keep_out_mm[k, 1]
                        and keep_out_mm[k, 2] <= y <= keep_out_mm[k, 3]
                        and keep_out_mm[k, 4] <= z <= keep_out_mm[k, 5]
                    ):
                        out = True
                        break
                if out:
                    continue
            m_flat[i] = 1
            kept[n_cand] = i
            n_cand += 1
    if min_support <= 0:
        return n_cand
    # support pass on the first-pass mask (counting stops at min_support); the survivors are
    # compacted in place (raster order kept), the dropped ones cleared from the mask after it
    n = 0
    n_drop = 0
    dropped = np.empty(n_cand, np.int32)
    for c in range(n_cand):
        node = kept[c]
        v = node // w
        u = node - v * w
        d0 = np.int32(d_flat[node])
        count = 0
        for dv in range(-1, 2):
            vv = v + dv
            if vv < 0 or vv >= h:
                continue
            for du in range(-1, 2):
                uu = u + du
                if (du == 0 and dv == 0) or uu < 0 or uu >= w:
                    continue
                nb = node + dv * w + du
                if m_flat[nb] != 0:
                    dd = np.int32(d_flat[nb]) - d0
                    if -jump_limit <= dd <= jump_limit:
                        count += 1
            if count >= min_support:
                break
        if count >= min_support:
            kept[n] = node
            n += 1
        else:
            dropped[n_drop] = node
            n_drop += 1
    for c in range(n_drop):
        m_flat[dropped[c]] = 0
    return n
