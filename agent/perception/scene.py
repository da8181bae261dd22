"""Records shared by the perception stages: the cell's fixed geometry and the body's pixels."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.config import CellConfig
from agent.geometry import Camera
from agent.perception.params import PerceptionParams
from agent.perception.segment import UpperBody, workspace_box_mm


@dataclass(frozen=True)
class CellFrame:
    """What the stages need of the cell config, in the kernels' units (mm, pixels)."""

    shape: tuple[int, int]  # (H, W) of the frames
    inv_focal_px: float  # 1 / fx, mm per pixel per mm of depth
    area_per_mm2: float  # m^2 of a pixel's footprint per mm^2 of depth^2
    bench_top_mm: float
    box_mm: np.ndarray  # (6,) the workspace box, see segment.workspace_box_mm
    head_max_y_mm: float  # the head is searched at y <= this
    core_edge_low_mm: float  # only pixels lower than this can be the low side of a hand-core edge
    step_mm_per_px: int  # the geodesics' in-plane step, bent over and upright (bent_step_px_footprints)

    @classmethod
    def from_config(cls, cfg: CellConfig, camera: Camera, p: PerceptionParams) -> CellFrame:
        ws = cfg.workspace
        bench_top_mm = cfg.bench.top_height_m * 1000.0
        # the worker's reach ends a little beyond the claws' take points: farther is the robot
        claws_y = max(cfg.robot.right_claw_m[1], cfg.robot.left_claw_m[1])
        y_hi = min(ws.y_range_m[1], claws_y + p.reach_beyond_claws_m)
        box = workspace_box_mm(
            cfg.bench.top_height_m,
            ws.min_height_above_bench_m,
            ws.max_height_m,
            ws.x_range_m,
            (ws.y_range_m[0], y_hi),
        )
        return cls(
            shape=(camera.height, camera.width),
            inv_focal_px=1.0 / camera.fx,
            area_per_mm2=1e-6 / (camera.fx * camera.fy),
            bench_top_mm=bench_top_mm,
            box_mm=box,
            head_max_y_mm=(cfg.bench.y_range_m[0] + p.head_max_over_bench_m) * 1000.0,
            core_edge_low_mm=bench_top_mm + p.hand_core_edge_low_m * 1000.0,
            step_mm_per_px=in_plane_step_mm_per_px(camera, cfg.bench.top_height_m, p),
        )

    @property
    def height_range_mm(self) -> tuple[int, int]:
        """Integer bounds of the body's heights (the head-top histogram's range)."""
        return int(math.floor(self.box_mm[4])), int(math.ceil(self.box_mm[5]))


def pixel_footprint_mm(camera: Camera, height_m: float) -> float:
    """The footprint (mm) of a pixel at the optical axis where it meets the plane ``z = height_m``:
    the distance along the axis over the focal length (px)."""
    axis_z = float(camera.rotation[2, 2])  # the optical axis' vertical component (down: < 0)
    if axis_z >= -1e-6:
        raise ValueError(f"camera: its optical axis must point down, got a vertical component {axis_z:.3f}")
    dist_mm = (float(camera.position[2]) - height_m) / -axis_z * 1000.0
    if dist_mm <= 0:
        raise ValueError(f"camera: must be above {height_m:.2f} m, got {camera.position[2]:.2f} m")
    return dist_mm / math.sqrt(camera.fx * camera.fy)


def in_plane_step_mm_per_px(camera: Camera, bench_top_m: float, p: PerceptionParams) -> int:
    """The geodesics' in-plane step weight (mm per pixel step, >= 1): ``p.bent_step_px_footprints``
    pixel footprints at the arms' height over the bench."""
    fp = pixel_footprint_mm(camera, bench_top_m + p.bent_arm_above_bench_m)
    return max(1, int(round(p.bent_step_px_footprints * fp)))


@dataclass(frozen=True)
class BodyPixels:
    """The upper body's pixels as flat arrays, in raster order (one entry per pixel)."""

    index: np.ndarray  # (n,) flat indices
    x_mm: np.ndarray  # (n,) int32 cell coordinates
    y_mm: np.ndarray
    z_mm: np.ndarray
    area_m2: np.ndarray  # (n,) float64 footprint of each pixel

    @classmethod
    def of(cls, depth: np.ndarray, body: UpperBody, cell: CellFrame) -> BodyPixels:
        idx = body.index
        d = depth.ravel()[idx].astype(np.float64)
        return cls(
            idx,
            body.x_mm.ravel()[idx],
            body.y_mm.ravel()[idx],
            body.h_mm.ravel()[idx],
            d * d * cell.area_per_mm2,
        )

    @property
    def n(self) -> int:
        return int(self.index.shape[0])

    @property
    def total_area_m2(self) -> float:
        return float(self.area_m2.sum())
