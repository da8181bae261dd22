"""numba depth-sensor noise model (no I/O); the model is described in docs/virtual-cell.md."""

from __future__ import annotations

import numpy as np
from numba import njit, uint64

#: Standard-normal draws looked up by a fast per-pixel generator (a table keeps the per-pixel
#: cost to a few integer operations; 2^16 values are plenty for sensor noise).
NORMAL_TABLE = np.random.default_rng(20140812).standard_normal(1 << 16)


@njit(cache=True, inline="always")
def _next(state):
    # xorshift64*: a tiny, well-mixed generator; the state lives in a 1-element array
    x = state[0]
    x ^= x >> uint64(12)
    x ^= x << uint64(25)
    x ^= x >> uint64(27)
    state[0] = x
    return x * uint64(2685821657736338717)


@njit(cache=True, inline="always")
def _uniform(state):
    return (_next(state) >> uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def apply_depth_noise(
    depth_m,
    seed,
    axial_a,
    axial_b,
    axial_c,
    disparity_step,
    edge_dropout_prob,
    edge_jump_m,
    random_dropout_prob,
    flying_pixel_prob,
    min_range_m,
    max_range_m,
    normal_table,
):
    """Noise-free depth (H, W) metres (inf = nothing) -> (H, W) uint16 millimetres, 0 = no reading."""
    state = np.empty(1, np.uint64)
    state[0] = uint64(seed) * uint64(0x9E3779B97F4A7C15) + uint64(0x632BE59BD9B4E019)
    if state[0] == 0:
        state[0] = uint64(1)
    mask = uint64(normal_table.shape[0] - 1)
    height, width = depth_m.shape
    out = np.zeros((height, width), np.uint16)
    for v in range(height):
        for u in range(width):
            z = depth_m[v, u]
            if z > max_range_m * 2.0:
                continue  # nothing there (inf) or far beyond range
            # Far side of a depth jump: the projector's shadow (projector left of the lens, so
            # shadows fall right of near edges) or a "flying" mixed reading.
            nearest = z
            shadow = False
            if u > 0:
                zl = depth_m[v, u - 1]
                if z - zl > edge_jump_m:
                    shadow = True
                    nearest = zl
            if u < width - 1 and depth_m[v, u + 1] < nearest:
                nearest = depth_m[v, u + 1]
            if v > 0 and depth_m[v - 1, u] < nearest:
                nearest = depth_m[v - 1, u]
            if v < height - 1 and depth_m[v + 1, u] < nearest:
                nearest = depth_m[v + 1, u]
            if z - nearest > edge_jump_m:
                if shadow and _uniform(state) < edge_dropout_prob:
                    continue
                if _uniform(state) < flying_pixel_prob:
                    w = 0.2 + 0.6 * _uniform(state)
                    z = w * z + (1.0 - w) * nearest
            r = _next(state)
            if (r >> uint64(11)) * (1.0 / 9007199254740992.0) < random_dropout_prob:
                continue
            dz = z - axial_c
            z = z + (axial_a + axial_b * dz * dz) * normal_table[(r >> uint64(3)) & mask]
            if disparity_step > 0.0:
                # structured light measures disparity ~ 1/z in fixed steps; a disparity that
                # rounds to none is beyond the sensor's reach: no reading
                steps = np.floor(1.0 / (z * disparity_step) + 0.5)
                if steps < 1.0:
                    continue
                z = 1.0 / (steps * disparity_step)
            if z < min_range_m or z > max_range_m:
                continue
            out[v, u] = np.uint16(z * 1000.0 + 0.5)
    return out


@njit(cache=True)
def apply_flicker_multipath(
    depth_m,
    fx,
    fy,
    cx,
    cy,
    rotation,
    position,
    edge_y,
    edge_z,
    edge_x0,
    edge_x1,
    multipath_m,
    multipath_decay_m,
    flicker_grid,
    flicker_ref_m,
):
    """Noise-free depth (H, W) metres -> a copy with multipath near the bench edge and flicker.

    Multipath: ``multipath_m * exp(-d / multipath_decay_m)`` more depth at a distance d from the
    edge segment (x in [edge_x0, edge_x1] at y = edge_y, z = edge_z; cell frame, the camera's
    ``rotation`` and ``position``). Flicker: ``flicker_grid`` (gh, gw) bilinearly spread over the
    image, times (z / flicker_ref_m)^2.
    """
    height, width = depth_m.shape
    gh, gw = flicker_grid.shape
    out = depth_m.copy()
    for v in range(height):
        gy = v * (gh - 1.0) / max(height - 1, 1)
        iy = min(int(gy), gh - 2)
        fy_ = gy - iy
        for u in range(width):
            z = depth_m[v, u]
            if not np.isfinite(z):
                continue
            dz = 0.0
            if multipath_m > 0.0:
                xc = (u - cx) / fx * z
                yc = (v - cy) / fy * z
                px = rotation[0, 0] * xc + rotation[0, 1] * yc + rotation[0, 2] * z + position[0]
                py = rotation[1, 0] * xc + rotation[1, 1] * yc + rotation[1, 2] * z + position[1]
                pz = rotation[2, 0] * xc + rotation[2, 1] * yc + rotation[2, 2] * z + position[2]
                ex = max(max(edge_x0 - px, px - edge_x1), 0.0)
                d = np.sqrt(ex * ex + (py - edge_y) ** 2 + (pz - edge_z) ** 2)
                dz += multipath_m * np.exp(-d / multipath_decay_m)
            if gh > 1 and gw > 1:
                gx = u * (gw - 1.0) / max(width - 1, 1)
                ix = min(int(gx), gw - 2)
                fx_ = gx - ix
                f = (1.0 - fy_) * (
                    (1.0 - fx_) * flicker_grid[iy, ix] + fx_ * flicker_grid[iy, ix + 1]
                ) + fy_ * ((1.0 - fx_) * flicker_grid[iy + 1, ix] + fx_ * flicker_grid[iy + 1, ix + 1])
                r = (z + dz) / flicker_ref_m
                dz += f * r * r
            out[v, u] = z + dz
    return out
