"""numba depth-sensor noise model (no I/O); see agent/sim/depth_noise.py for the model."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def apply_depth_noise(
    depth_m, seed, axial_a, axial_b, axial_c, disparity_step, edge_dropout_prob, edge_jump_m,
    random_dropout_prob, flying_pixel_prob, min_range_m, max_range_m,
):
    """Noise-free depth (H, W) metres (inf = nothing) -> (H, W) uint16 millimetres, 0 = no reading."""
    np.random.seed(seed)
    height, width = depth_m.shape
    out = np.zeros((height, width), np.uint16)
    for v in range(height):
        for u in range(width):
            z = depth_m[v, u]
            if not np.isfinite(z):
                continue
            # Far side of a depth jump: the projector's shadow (projector on the left of the
            # lens, so shadows fall right of near edges) or a "flying" mixed reading.
            nearest = z
            shadow = False
            if u > 0:
                zl = depth_m[v, u - 1]
                if z - zl > edge_jump_m:
                    shadow = True
                    nearest = min(nearest, zl)
            if u < width - 1:
                nearest = min(nearest, depth_m[v, u + 1])
            if v > 0:
                nearest = min(nearest, depth_m[v - 1, u])
            if v < height - 1:
                nearest = min(nearest, depth_m[v + 1, u])
            if z - nearest > edge_jump_m:
                if shadow and np.random.random() < edge_dropout_prob:
                    continue
                if np.random.random() < flying_pixel_prob:
                    w = 0.2 + 0.6 * np.random.random()
                    z = w * z + (1.0 - w) * nearest
            if np.random.random() < random_dropout_prob:
                continue
            dz = z - axial_c
            sigma = axial_a + axial_b * dz * dz
            z = z + sigma * np.random.standard_normal()
            if disparity_step > 0.0:
                # structured light measures disparity ~ 1/z in fixed steps
                inv = 1.0 / z
                q = disparity_step
                z = 1.0 / (np.floor(inv / q + 0.5) * q)
            if z < min_range_m or z > max_range_m:
                continue
            out[v, u] = np.uint16(z * 1000.0 + 0.5)
    return out
