"""Geodesics from the head top along the body (paper IV-A 2-3) and the arm each one came down."""

from __future__ import annotations

import numpy as np

from agent.perception.geodesic import GeodesicField, geodesic_field
from agent.perception.head import HeadTop
from agent.perception.params import PerceptionParams
from agent.perception.scene import BodyPixels, CellFrame
from agent.perception.segment import UpperBody
from agent.perception.torso import Torso
from agent.perception.tree_kernels import propagate_sides


def geodesics_from_head(
    depth: np.ndarray,
    body: UpperBody,
    px: BodyPixels,
    head: HeadTop,
    step_mm_per_px: int,
    cell: CellFrame,
    p: PerceptionParams,
    free_jumps: bool = False,
) -> GeodesicField:
    """Dijkstra from the head pixel over the body's 8-neighbour graph, ``|delta depth| + step``.

    Penalised jumps are allowed only near the torso, where the body's own depth edges are (a
    forearm seen below a hanging upper arm); farther out a jump is to a tool, a part or the box.
    ``free_jumps``: those jumps cost their depth step alone, without the penalty.
    """
    h, w = cell.shape
    jump_ok = np.zeros(h * w, np.uint8)
    r2 = (p.jump_zone_radius_m * 1000.0) ** 2
    hx, hy = head.point_m[0] * 1000.0, head.point_m[1] * 1000.0
    jump_ok[px.index[(px.x_mm - hx) ** 2 + (px.y_mm - hy) ** 2 <= r2]] = 1
    max_jump, penalty = p.geodesic_jumps_mm
    if free_jumps:
        penalty = 0
    return geodesic_field(
        depth,
        body.mask,
        head.px(w),
        p.jump_limit_mm,
        step_mm_per_px,
        max_jump,
        penalty,
        jump_ok.reshape(h, w),
    )


def reached_area_m2(depth: np.ndarray, fld: GeodesicField, cell: CellFrame) -> float:
    """The surface the geodesics reach (m^2): a head sits on shoulders, a robot arm does not."""
    return float((depth.ravel()[fld.order].astype(np.float64) ** 2).sum() * cell.area_per_mm2)


def arm_sides(
    fld: GeodesicField, body: UpperBody, head_m: np.ndarray, torso: Torso, p: PerceptionParams
) -> np.ndarray:
    """(H * W,) int8 per reached pixel: 1 left arm, 2 right arm, 0 not (yet) on an arm.

    A geodesic is given to an arm once it has gone below the shoulders (or far out from them)
    on one side of the torso's mid-plane; everything downstream of it keeps that side.
    """
    shoulder_mm = head_m[2] * 1000.0 - p.head_to_shoulder_drop_m * 1000.0
    side = np.zeros(body.mask.size, np.int8)
    propagate_sides(
        fld.order,
        fld.parent.ravel(),
        body.x_mm.ravel(),
        body.y_mm.ravel(),
        body.h_mm.ravel(),
        shoulder_mm - p.side_below_shoulder_m * 1000.0,
        (p.side_radius_m * 1000.0) ** 2,
        torso.origin_mm[0],
        torso.origin_mm[1],
        torso.axis[0],
        torso.axis[1],
        p.side_dead_zone_m * 1000.0,
        side,
    )
    return side
