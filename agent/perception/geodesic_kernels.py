"""numba kernel: single-source geodesic distances on the 8-neighbour pixel grid (Dial's algorithm).

No I/O, no validation: call through :func:`agent.perception.geodesic.geodesic_field`.

The graph is implicit: a node per pixel with ``mask != 0``; an edge between 8-neighbours that are
both nodes and whose depths differ by at most ``jump_limit``; its weight is
``|depth_a - depth_b| + w_step`` with ``w_step = w_straight`` for the 4 axis neighbours and
``w_diag`` for the 4 diagonal ones. Optionally, steps up to ``max_jump`` between pixels of a
``jump_ok`` zone are kept at the price of ``jump_penalty`` more (a body part seen only across a
depth edge stays reachable, behind). All weights are integers in ``[0, max_w]``, so a circular
bucket queue of ``max_w + 1`` buckets (Dial 1969) replaces the heap: every queued distance lies
in ``[cur, cur + max_w]``, so ``dist % n_buckets`` never collides.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: distance of a node not reached (also the kernel's "not yet queued" marker)
UNREACHED = np.int32(-1)
_INF = np.int32(2**31 - 1)


@njit(cache=True)
def dial_geodesic(depth, mask, jump_ok, source, jump_limit, max_jump, jump_penalty, w_straight, w_diag, dist, parent, order):
    """Fill ``dist``, ``parent`` and ``order`` for the geodesic field from pixel ``source``.

    Parameters
    ----------
    depth : (H, W) unsigned/int array, C-contiguous; the node values (mm).
    mask : (H, W) uint8, C-contiguous; non-zero = node.
    jump_ok : (H, W) uint8, C-contiguous; a penalised jump needs both ends non-zero here.
    source : int, flat index ``v * W + u`` of the source pixel (must be a node).
    jump_limit : int, edges with a larger depth difference are cut ...
    max_jump, jump_penalty : int, ... unless ``max_jump > jump_limit``: then edges with
        ``jump_limit < |delta| <= max_jump`` between two ``jump_ok`` pixels are kept with
        ``jump_penalty`` added to their weight.
    w_straight, w_diag : int >= 0, step cost added to axis / diagonal edges.
    dist : (H * W,) int32 out; distance, or -1 where not reached.
    parent : (H * W,) int32 out; predecessor's flat index on a shortest path, -1 for the source
        and for pixels not reached.
    order : (H * W,) int32 out; the first ``n`` entries are the reached pixels in the order they
        were settled (non-decreasing distance).

    Returns
    -------
    n : int, number of reached pixels (including the source).
    """
    h, w = depth.shape
    n_pix = h * w
    d_flat = depth.ravel()
    m_flat = mask.ravel()
    j_flat = jump_ok.ravel()
    top = jump_limit
    if max_jump > jump_limit:
        top = max_jump + jump_penalty
    max_w = top + max(w_straight, w_diag)
    n_buckets = max_w + 1
    head = np.full(n_buckets, -1, np.int32)
    nxt = np.empty(n_pix, np.int32)
    prv = np.empty(n_pix, np.int32)
    for i in range(n_pix):
        dist[i] = _INF
        parent[i] = -1

    dist[source] = 0
    head[0] = source
    nxt[source] = -1
    prv[source] = -1
    n_queued = 1
    n_settled = 0
    cur = 0
    while n_queued > 0:
        b = cur % n_buckets
        while head[b] != -1:
            node = head[b]
            # pop the bucket's first node
            nx = nxt[node]
            head[b] = nx
            if nx != -1:
                prv[nx] = -1
            n_queued -= 1
            order[n_settled] = node
            n_settled += 1

            d0 = np.int64(d_flat[node])
            v = node // w
            u = node - v * w
            for dv in range(-1, 2):
                vv = v + dv
                if vv < 0 or vv >= h:
                    continue
                for du in range(-1, 2):
                    if du == 0 and dv == 0:
                        continue
                    uu = u + du
                    if uu < 0 or uu >= w:
                        continue
                    nb = vv * w + uu
                    if m_flat[nb] == 0:
                        continue
                    dd = np.int64(d_flat[nb]) - d0
                    if dd < 0:
                        dd = -dd
                    step = w_diag if (du != 0 and dv != 0) else w_straight
                    if dd > jump_limit:
                        if dd > max_jump or j_flat[node] == 0 or j_flat[nb] == 0:
                            continue
                        step += jump_penalty
                    nd = cur + dd + step
                    old = dist[nb]
                    if nd < old:
                        if old != _INF:
                            # unlink nb from the bucket of its old distance
                            p = prv[nb]
                            q = nxt[nb]
                            if p != -1:
                                nxt[p] = q
                            else:
                                head[old % n_buckets] = q
                            if q != -1:
                                prv[q] = p
                        else:
                            n_queued += 1
                        dist[nb] = nd
                        parent[nb] = node
                        nb_b = nd % n_buckets
                        q = head[nb_b]
                        nxt[nb] = q
                        prv[nb] = -1
                        if q != -1:
                            prv[q] = nb
                        head[nb_b] = nb
        cur += 1

    for i in range(n_pix):
        if dist[i] == _INF:
            dist[i] = -1
    return n_settled
