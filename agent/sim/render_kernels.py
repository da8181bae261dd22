"""numba ray casting of solid primitives into a depth + part-id buffer (no I/O).

Everything is in the camera frame: a pixel (u, v) has the ray ``t * ((u-cx)/fx, (v-cy)/fy, 1)``,
so the ray parameter ``t`` *is* the depth (z in the camera frame). Each primitive is one row of
a float64 array:

- kind 0, capsule:   p0 (3), p1 (3), radius
- kind 1, ellipsoid: centre (3), M (9, row-major) with |M (x - centre)| = 1 on the surface
- kind 2, box:       centre (3), R^T (9, row-major: rows are the box axes), half sizes (3)

Row layout (width ``PRIM_WIDTH``): [kind, part_id, bound_centre(3), bound_radius, params...].
The bounding sphere gives each primitive a screen rectangle, so cost scales with what it covers.
"""

from __future__ import annotations

import numpy as np
from numba import njit

PRIM_WIDTH = 22
CAPSULE, ELLIPSOID, BOX = 0, 1, 2
INF = np.inf


@njit(cache=True, fastmath=False)
def _hit_capsule(ox, oy, oz, dx, dy, dz, p):
    # Inigo Quilez's capsule intersection, for a ray o + t d with non-unit d.
    ax, ay, az = p[6], p[7], p[8]
    bx, by, bz = p[9], p[10], p[11]
    r = p[12]
    bax, bay, baz = bx - ax, by - ay, bz - az
    oax, oay, oaz = ox - ax, oy - ay, oz - az
    baba = bax * bax + bay * bay + baz * baz
    bard = bax * dx + bay * dy + baz * dz
    baoa = bax * oax + bay * oay + baz * oaz
    rdoa = dx * oax + dy * oay + dz * oaz
    rdrd = dx * dx + dy * dy + dz * dz
    oaoa = oax * oax + oay * oay + oaz * oaz
    a = baba * rdrd - bard * bard
    b = baba * rdoa - baoa * bard
    c = baba * oaoa - baoa * baoa - r * r * baba
    best = INF
    if a > 1e-18:
        h = b * b - a * c
        if h >= 0.0:
            t = (-b - np.sqrt(h)) / a
            y = baoa + t * bard
            if y > 0.0 and y < baba and t > 0.0:
                return t
    # the two end caps
    for cap in range(2):
        if cap == 0:
            cx, cy, cz = ax, ay, az
        else:
            cx, cy, cz = bx, by, bz
        ocx, ocy, ocz = ox - cx, oy - cy, oz - cz
        bb = dx * ocx + dy * ocy + dz * ocz
        cc = ocx * ocx + ocy * ocy + ocz * ocz - r * r
        h = bb * bb - rdrd * cc
        if h >= 0.0:
            t = (-bb - np.sqrt(h)) / rdrd
            if t > 0.0 and t < best:
                best = t
    return best


@njit(cache=True, fastmath=False)
def _hit_ellipsoid(ox, oy, oz, dx, dy, dz, p):
    cx, cy, cz = p[6], p[7], p[8]
    qx, qy, qz = ox - cx, oy - cy, oz - cz
    # o' = M q, d' = M d
    o0 = p[9] * qx + p[10] * qy + p[11] * qz
    o1 = p[12] * qx + p[13] * qy + p[14] * qz
    o2 = p[15] * qx + p[16] * qy + p[17] * qz
    d0 = p[9] * dx + p[10] * dy + p[11] * dz
    d1 = p[12] * dx + p[13] * dy + p[14] * dz
    d2 = p[15] * dx + p[16] * dy + p[17] * dz
    a = d0 * d0 + d1 * d1 + d2 * d2
    b = o0 * d0 + o1 * d1 + o2 * d2
    c = o0 * o0 + o1 * o1 + o2 * o2 - 1.0
    h = b * b - a * c
    if h < 0.0:
        return INF
    t = (-b - np.sqrt(h)) / a
    if t > 0.0:
        return t
    return INF


@njit(cache=True, fastmath=False)
def _hit_box(ox, oy, oz, dx, dy, dz, p):
    cx, cy, cz = p[6], p[7], p[8]
    qx, qy, qz = ox - cx, oy - cy, oz - cz
    tmin = -INF
    tmax = INF
    for k in range(3):
        ux, uy, uz = p[9 + 3 * k], p[10 + 3 * k], p[11 + 3 * k]
        h = p[18 + k]
        oo = ux * qx + uy * qy + uz * qz
        dd = ux * dx + uy * dy + uz * dz
        if abs(dd) < 1e-15:
            if oo < -h or oo > h:
                return INF
        else:
            t1 = (-h - oo) / dd
            t2 = (h - oo) / dd
            if t1 > t2:
                t1, t2 = t2, t1
            if t1 > tmin:
                tmin = t1
            if t2 < tmax:
                tmax = t2
            if tmin > tmax:
                return INF
    if tmin > 0.0:
        return tmin
    return INF


@njit(cache=True, fastmath=False)
def render_primitives(prims, fx, fy, cx, cy, depth, part_id):
    """Ray-cast ``prims`` (n, PRIM_WIDTH) over ``depth`` (H, W) float64 metres and ``part_id`` (H, W) int16.

    Only hits nearer than what the buffers already hold are written, so a static background can
    be rendered once and the moving primitives drawn over a copy of it.
    """
    height, width = depth.shape
    for i in range(prims.shape[0]):
        p = prims[i]
        kind = int(p[0])
        pid = np.int16(p[1])
        bx, by, bz, br = p[2], p[3], p[4], p[5]
        if bz - br <= 1e-6:
            # touches or is behind the camera plane: cover the whole image conservatively
            u0, u1, v0, v1 = 0, width - 1, 0, height - 1
        else:
            zn = bz - br
            # conservative screen rectangle of the bounding sphere
            xl = min((bx - br) / zn, (bx - br) / (bz + br))
            xh = max((bx + br) / zn, (bx + br) / (bz + br))
            yl = min((by - br) / zn, (by - br) / (bz + br))
            yh = max((by + br) / zn, (by + br) / (bz + br))
            u0 = int(np.floor(fx * xl + cx)) - 1
            u1 = int(np.ceil(fx * xh + cx)) + 1
            v0 = int(np.floor(fy * yl + cy)) - 1
            v1 = int(np.ceil(fy * yh + cy)) + 1
            if u0 < 0:
                u0 = 0
            if v0 < 0:
                v0 = 0
            if u1 > width - 1:
                u1 = width - 1
            if v1 > height - 1:
                v1 = height - 1
        for v in range(v0, v1 + 1):
            dy = (v - cy) / fy
            for u in range(u0, u1 + 1):
                dx = (u - cx) / fx
                if kind == 0:
                    t = _hit_capsule(0.0, 0.0, 0.0, dx, dy, 1.0, p)
                elif kind == 1:
                    t = _hit_ellipsoid(0.0, 0.0, 0.0, dx, dy, 1.0, p)
                else:
                    t = _hit_box(0.0, 0.0, 0.0, dx, dy, 1.0, p)
                if t < depth[v, u]:
                    depth[v, u] = t
                    part_id[v, u] = pid


@njit(cache=True)
def render_plane(nx, ny, nz, d, fx, fy, cx, cy, depth, part_id, pid):
    """Draw the plane n . x = d (camera frame) where it is in front of the camera and nearer."""
    height, width = depth.shape
    for v in range(height):
        dy = (v - cy) / fy
        for u in range(width):
            dx = (u - cx) / fx
            den = nx * dx + ny * dy + nz
            if abs(den) > 1e-12:
                t = d / den
                if t > 0.0 and t < depth[v, u]:
                    depth[v, u] = t
                    part_id[v, u] = pid


@njit(cache=True)
def part_statistics(depth, part_id, fx, fy, cx, cy, n_parts):
    """Per part id: pixel count and the sum of camera-frame points of its visible pixels.

    Returns (n_parts,) int64 counts and (n_parts, 3) float64 sums.
    """
    counts = np.zeros(n_parts, np.int64)
    sums = np.zeros((n_parts, 3), np.float64)
    height, width = depth.shape
    for v in range(height):
        for u in range(width):
            k = part_id[v, u]
            if k >= 0 and k < n_parts:
                z = depth[v, u]
                counts[k] += 1
                sums[k, 0] += (u - cx) / fx * z
                sums[k, 1] += (v - cy) / fy * z
                sums[k, 2] += z
    return counts, sums
