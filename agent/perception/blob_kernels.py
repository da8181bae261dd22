"""numba kernels: 8-connected blob labelling and a top-fraction threshold by histogram.

No I/O, no validation: call through :mod:`agent.perception.blobs`.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _flood(img, lab, start, label, h, w, stack):
    """Give ``label`` to the unlabelled 8-connected pixels of ``start``'s value in the flat (h, w)
    image ``img`` (``lab`` flat, 0 = unlabelled; ``stack`` has room for every pixel of the blob).

    Returns (number of pixels labelled, lowest flat index among them).
    """
    c = img[start]
    lab[start] = label
    stack[0] = start
    top = 1
    count = 0
    lo = start
    while top > 0:
        top -= 1
        node = stack[top]
        count += 1
        if node < lo:
            lo = node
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
                if img[nb] == c and lab[nb] == 0:
                    lab[nb] = label
                    stack[top] = nb
                    top += 1
    return count, lo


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
        sizes[n_blobs] = _flood(m, labels, start, n_blobs, h, w, stack)[0]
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
    n_pix = v_flat.shape[0]
    n_words = n_pix // 8
    # the mask is mostly zero: skip it eight pixels at a time (the tail pixel by pixel)
    m64 = m_flat[: 8 * n_words].view(np.uint64)
    n = 0
    for j in range(n_words + 1):
        if j < n_words:
            if m64[j] == 0:
                continue
            i0, i1 = 8 * j, 8 * j + 8
        else:
            i0, i1 = 8 * n_words, n_pix
        for i in range(i0, i1):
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


@njit(cache=True)
def label_pixel_set(idx, cls, n_pix, w, labels):
    """8-connected blobs of a set of distinct pixels, labelled on their bounding box only.

    Parameters
    ----------
    idx : (n,) integer flat indices ``v * w + u``, n >= 1, distinct.
    cls : (n,) uint8 in 1..255, the pixels' classes; neighbours join only within a class.
    n_pix, w : int, image size (H * W) and width.
    labels : (n,) int32 out, the blob (1..n_blobs) of each pixel, numbered in raster order of the
        blobs' first pixels (as :func:`label8` numbers them on the whole image).

    Returns
    -------
    n_blobs : int, or -1 if an index is outside ``[0, n_pix)``, -2 if a class is 0 (nothing
        written then).

    One pass from the given pixels (each blob flooded from its first pixel in input order, its
    raster-first pixel noted), then the blobs renumbered by their raster-first pixels: no scan of
    the bounding box for seeds.
    """
    n = idx.shape[0]
    for i in range(n):
        if idx[i] < 0 or idx[i] >= n_pix:
            return -1
        if cls[i] == 0:
            return -2
    u0 = w
    u1 = -1
    v0 = idx[0] // w
    v1 = v0
    for i in range(n):
        v = idx[i] // w
        u = idx[i] - v * w
        if u < u0:
            u0 = u
        if u > u1:
            u1 = u
        if v < v0:
            v0 = v
        if v > v1:
            v1 = v
    bw = u1 - u0 + 1
    bh = v1 - v0 + 1
    img = np.zeros(bh * bw, np.uint8)
    lab = np.zeros(bh * bw, np.int32)
    pos = np.empty(n, np.int64)
    for i in range(n):
        v = idx[i] // w
        p = (v - v0) * bw + (idx[i] - v * w - u0)
        pos[i] = p
        img[p] = cls[i]
    stack = np.empty(n, np.int64)
    first = np.empty(n + 1, np.int64)  # per blob, its raster-first pixel in the box
    n_blobs = 0
    for i in range(n):
        start = pos[i]
        if lab[start] != 0:
            continue
        n_blobs += 1
        first[n_blobs] = _flood(img, lab, start, n_blobs, bh, bw, stack)[1]
    # renumber: rank of each blob's raster-first pixel (box raster order = image raster order)
    rank = np.argsort(first[1 : n_blobs + 1])
    new = np.empty(n_blobs + 1, np.int32)
    new[0] = 0
    for r in range(n_blobs):
        new[rank[r] + 1] = r + 1
    for i in range(n):
        labels[i] = new[lab[pos[i]]]
    return n_blobs
