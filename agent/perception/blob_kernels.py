"""numba kernels: 8-connected blob labelling and a top-fraction threshold by histogram.

No I/O, no validation: call through :mod:`agent.perception.blobs`.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def label8(mask, labels, sizes):
    """Label the 8-connected components of ``mask``; neighbours join only if their values are equal.

    Parameters
    ----------
    mask : (H, W) uint8, C-contiguous; non-zero = foreground, the value is the pixel's class
        (a 0/1 mask gives plain connected components).
    labels : (H * W,) int32 out; 0 = background, 1..n_blobs in raster order of first pixel.
    sizes : (H * W + 1,) int32 out; ``sizes[k]`` = pixel count of blob k (entries 1..n_blobs).

    Returns
    -------
    n_blobs : int
    """
    h, w = mask.shape
    m = mask.ravel()
    n_pix = h * w
    for i in range(n_pix):
        labels[i] = 0
    stack = np.empty(n_pix, np.int32)
    n_blobs = 0
    for start in range(n_pix):
        if m[start] == 0 or labels[start] != 0:
            continue
        n_blobs += 1
        labels[start] = n_blobs
        cls = m[start]
        stack[0] = start
        top = 1
        count = 0
        while top > 0:
            top -= 1
            node = stack[top]
            count += 1
            v = node // w
            u = node - v * w
            for dv in range(-1, 2):
                vv = v + dv
                if vv < 0 or vv >= h:
                    continue
                for du in range(-1, 2):
                    uu = u + du
                    if uu < 0 or uu >= w:
                        continue
                    nb = vv * w + uu
                    if m[nb] == cls and labels[nb] == 0:
                        labels[nb] = n_blobs
                        stack[top] = nb
                        top += 1
        sizes[n_blobs] = count
    return n_blobs


@njit(cache=True)
def top_fraction_threshold(values, mask, lo, hi, fraction):
    """Smallest integer ``t`` such that at most ``ceil(fraction * n)`` masked values are >= ``t``,
    ``n`` = number of masked pixels; values are clipped to ``[lo, hi]`` first.

    Parameters
    ----------
    values : (H, W) int32 array.
    mask : (H, W) uint8.
    lo, hi : int, histogram range (``hi >= lo``).
    fraction : float in (0, 1].

    Returns
    -------
    (t, n_above) : the threshold and the number of masked values >= t (0 if ``n == 0``).
    """
    n_bins = hi - lo + 1
    hist = np.zeros(n_bins, np.int64)
    v_flat = values.ravel()
    m_flat = mask.ravel()
    n = 0
    for i in range(v_flat.shape[0]):
        if m_flat[i] != 0:
            x = v_flat[i]
            if x < lo:
                x = lo
            elif x > hi:
                x = hi
            hist[x - lo] += 1
            n += 1
    if n == 0:
        return hi + 1, 0
    k = int(np.ceil(fraction * n))
    if k < 1:
        k = 1
    acc = 0
    for b in range(n_bins - 1, -1, -1):
        if acc + hist[b] > k:
            if acc == 0:
                # the top bin alone exceeds k: keep it (ties cannot be split)
                return lo + b, hist[b]
            return lo + b + 1, acc
        acc += hist[b]
    return lo, acc
