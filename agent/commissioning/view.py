"""Does the camera see where a worker's head will be? The statures a camera mounting serves.

Perception starts from the head top and the shoulders under it (docs/perception.md): a camera
whose image stops short of the bench's worker-side edge, or whose lens is nearer a tall worker's
head than its minimum range, cannot serve that worker whatever the calibration. The head zone of
a worker of stature ``s`` is taken at the height ``s`` (the head top of someone standing upright)
over the bench's worker-side edge, as wide as the shoulders either side of the bench's middle
and reaching over the bench as a working head does; every point of it must be in the image and
beyond the camera's minimum range.
"""

from __future__ import annotations

import numpy as np

from agent.config import CameraConfig
from agent.geometry import Camera

#: The statures a cell is commissioned for: the virtual population's range (1st percentile of
#: women to beyond the 99th of men, ANSUR II; agent/sim/population.py).
STATURES_M = (1.50, 2.00)
STATURE_STEP_M = 0.01
#: The head zone: this far either side of the bench's middle (a wide worker's shoulders) ...
HEAD_ZONE_HALF_WIDTH_M = 0.25
#: ... from the bench's worker-side edge to this far over the bench (a head leaning over it).
HEAD_ZONE_OVER_BENCH_M = 0.15


def head_zone_m(stature_m: float, bench_x_range_m, bench_worker_edge_y_m: float) -> np.ndarray:
    """(6, 3) cell points that must be in view for a worker of ``stature_m``."""
    mid = 0.5 * (float(bench_x_range_m[0]) + float(bench_x_range_m[1]))
    xs = (mid - HEAD_ZONE_HALF_WIDTH_M, mid, mid + HEAD_ZONE_HALF_WIDTH_M)
    ys = (bench_worker_edge_y_m, bench_worker_edge_y_m + HEAD_ZONE_OVER_BENCH_M)
    return np.array([[x, y, stature_m] for y in ys for x in xs], float)


def in_view(camera: CameraConfig, points_m: np.ndarray) -> np.ndarray:
    """(n,) bool: each point projects inside the image, in front of the lens, beyond min range."""
    cam = Camera.from_config(camera)
    uv, depth = cam.project(np.asarray(points_m, float))
    u, v = uv[..., 0], uv[..., 1]
    inside = (u >= 0.0) & (u <= camera.width - 1) & (v >= 0.0) & (v <= camera.height - 1)
    return inside & (depth >= camera.min_range_m) & (depth <= camera.max_range_m)


def tallest_worker_in_view(
    camera: CameraConfig, bench_x_range_m, bench_worker_edge_y_m: float
) -> float | None:
    """The tallest stature in :data:`STATURES_M` whose head zone the camera sees, every shorter one
    included; None when even the shortest is out of view."""
    lo, hi = STATURES_M
    best = None
    for s in np.arange(lo, hi + 0.5 * STATURE_STEP_M, STATURE_STEP_M):
        if not in_view(camera, head_zone_m(float(s), bench_x_range_m, bench_worker_edge_y_m)).all():
            break
        best = round(float(s), 2)
    return best
