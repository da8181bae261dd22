"""The sensor's share of the realism additions: flicker, multipath, IR interference.

Applied around the noise model of agent.sim.depth_kernels: flicker and multipath change the
noise-free depth (metres) before it, IR interference the uint16 frame after it. Every frame's
draws come from a generator of its own (``[seed, stream, frame]``), so frames can be rendered in
any order. Sources: docs/virtual-cell.md, "Realism".
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from agent.config import CellConfig
from agent.geometry import Camera
from agent.sim.depth_kernels import apply_flicker_multipath

if TYPE_CHECKING:
    from agent.sim.realism import Realism

# --- temporal flicker: the depth of a still surface wanders from frame to frame by a few
# millimetres at 1-2 m, in smooth patches rather than per pixel (time-of-flight sensors:
# S. Fuersattel et al., "A Comparative Error Analysis of Current Time-of-Flight Sensors",
# IEEE Trans. Computational Imaging 2 (2016); H. Sarbolandi, D. Lefloch, A. Kolb, "Kinect range
# sensing: Structured-light versus Time-of-Flight Kinect", CVIU 139 (2015)).
FLICKER_SIGMA_M = 0.003  # at level 1 and FLICKER_REF_M, growing with the square of the depth
FLICKER_REF_M = 2.0
FLICKER_GRID = (4, 5)  # patches across the image (rows, columns)
# --- multipath: light bounced off the bench top reaches surfaces next to its front edge by a
# longer path, so they read too far: up to a few centimetres in concave corners (same sources)
MULTIPATH_M = 0.025
MULTIPATH_DECAY_M = 0.06
# --- IR interference from another sensor's pattern: bursts of holes in blocks and speckle
# (D. A. Butler et al., "Shake'n'Sense: Reducing Interference for Overlapping Structured Light
# Depth Cameras", CHI 2012; Sarbolandi et al. 2015 for time-of-flight cameras)
IR_BURSTS_PER_MIN = 3.0  # at level 1 (an assumption: a second sensor switched on now and then)
IR_BURST_S = (0.3, 1.5)
IR_REGION_FRACTION = (0.15, 0.45)  # half-axes of the affected ellipse, of the image size
IR_HOLE_PROB = 0.35
IR_SPECKLE_PROB = 0.05
IR_SPECKLE_M = 0.05
IR_BLOCK_PX = 4  # holes come in blocks at 320x240 (scaled with the image)
#: per-frame random streams [seed, stream, frame] (the additions' session streams are 10-15)
FLICKER_STREAM, IR_STREAM = 30, 31


class SensorRealism:
    def __init__(
        self,
        realism: Realism,
        cfg: CellConfig,
        camera: Camera,
        n_frames: int,
        rng_bursts: np.random.Generator,
        seed: int,
    ):
        self.r = realism
        self.seed = int(seed)
        self.bench_edge = (cfg.bench.y_range_m[0], cfg.bench.top_height_m, cfg.bench.x_range_m)
        h, w = camera.height, camera.width
        self.block = max(1, int(round(IR_BLOCK_PX * w / 320)))
        self.bursts: list[tuple[int, int, float, float, float, float]] = []
        if realism.ir_interference > 0:
            fps = cfg.camera.fps
            rate = IR_BURSTS_PER_MIN * realism.ir_interference / 60.0
            t = float(rng_bursts.exponential(1.0 / rate))
            while t * fps < n_frames:
                k0 = int(t * fps)
                k1 = k0 + max(1, int(rng_bursts.uniform(*IR_BURST_S) * fps))
                cu, cv = rng_bursts.uniform(0, w), rng_bursts.uniform(0, h)
                ru = rng_bursts.uniform(*IR_REGION_FRACTION) * w
                rv = rng_bursts.uniform(*IR_REGION_FRACTION) * h
                self.bursts.append((k0, k1, cu, cv, ru, rv))
                t = k1 / fps + float(rng_bursts.exponential(1.0 / rate))

    def _frame_rng(self, stream: int, k: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, stream, int(k) & 0x7FFFFFFF])

    def flicker_grid(self, k: int) -> np.ndarray:
        """FLICKER_GRID offsets (m at FLICKER_REF_M) of frame ``k``: zero-mean over frames."""
        return (
            self.r.flicker
            * FLICKER_SIGMA_M
            * self._frame_rng(FLICKER_STREAM, k).standard_normal(FLICKER_GRID)
        )

    def before_noise(self, depth_m: np.ndarray, k: int, camera: Camera) -> np.ndarray:
        """Noise-free depth with flicker and multipath; the input is not changed."""
        if self.r.flicker <= 0 and self.r.multipath <= 0:
            return depth_m
        y0, top, (x0, x1) = self.bench_edge
        grid = self.flicker_grid(k) if self.r.flicker > 0 else np.zeros((1, 1))
        return apply_flicker_multipath(
            depth_m,
            camera.fx,
            camera.fy,
            camera.cx,
            camera.cy,
            np.ascontiguousarray(camera.rotation, dtype=float),
            np.asarray(camera.position, dtype=float),
            y0,
            top,
            x0,
            x1,
            self.r.multipath * MULTIPATH_M,
            MULTIPATH_DECAY_M,
            grid,
            FLICKER_REF_M,
        )

    def after_noise(self, depth_mm: np.ndarray, k: int) -> np.ndarray:
        """The noisy uint16 frame with the IR bursts active at frame ``k``; the input is not changed."""
        active = [b for b in self.bursts if b[0] <= k < b[1]]
        if not active:
            return depth_mm
        out = depth_mm.copy()
        h, w = out.shape
        g = self._frame_rng(IR_STREAM, k)
        v, u = np.mgrid[0:h, 0:w]
        bh, bw = -(-h // self.block), -(-w // self.block)
        for _, _, cu, cv, ru, rv in active:
            inside = ((u - cu) / ru) ** 2 + ((v - cv) / rv) ** 2 <= 1.0
            blocks = g.random((bh, bw)) < IR_HOLE_PROB * min(1.0, self.r.ir_interference)
            holes = np.kron(blocks, np.ones((self.block, self.block), bool))[:h, :w] & inside
            speckle = (g.random((h, w)) < IR_SPECKLE_PROB * self.r.ir_interference) & inside & ~holes
            err = g.normal(0.0, IR_SPECKLE_M * 1000.0, (h, w))
            valid = out > 0
            shifted = np.clip(out.astype(float) + err, 1.0, 65535.0).astype(np.uint16)
            out = np.where(speckle & valid, shifted, out)
            out[holes] = 0
        return out
