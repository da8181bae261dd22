"""The perception stage: DepthFrame -> Posture (paper IV-A), stateful for left/right tracking.

Steps (each a small function on arrays, kernels behind validating wrappers):
upper body (:mod:`segment`) -> head-top blob (:mod:`blobs`) -> shoulder band and torso angle
-> geodesic field from the head (:mod:`geodesic`; with an in-plane step when the worker is bent
over, judged against his own upright head height over the last frames) -> arm side of every geodesic
(:mod:`tree_kernels`) -> hand blobs among the farthest pixels -> left/right, kept stable over
time. Conventions (torso-angle sign, left/right, which point) are in docs/perception.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agent.config import CellConfig
from agent.geometry import Camera
from agent.perception import defaults as D
from agent.perception.blobs import label_pixels, top_threshold_values
from agent.perception.geodesic import GeodesicField, geodesic_field
from agent.perception.thickness import body_hand_core
from agent.perception.segment import (
    UpperBody,
    UpperBodySegmenter,
    box_keep_out_mm,
    check_depth_image,
    workspace_box_mm,
)
from agent.perception.tree_kernels import LEFT, RIGHT, propagate_sides
from agent.records import DepthFrame, Posture

_NAN3 = (math.nan, math.nan, math.nan)


@dataclass
class PerceptionDebug:
    """Intermediate results of the last frame (for figures and evaluation, not for the agent)."""

    body: UpperBody | None = None
    head_px: tuple[int, int] | None = None
    geodesic: GeodesicField | None = None
    side: np.ndarray | None = None  # (H, W) int8, 0 undecided, 1 left, 2 right (reached pixels)
    far_px: np.ndarray | None = None  # (n,) flat indices of the hand candidates
    hand_px: dict = field(default_factory=dict)  # "left"/"right" -> (u, v) of the hand point
    hand_blob: dict = field(default_factory=dict)  # "left"/"right" -> (n,) flat indices used
    hand_region: np.ndarray | None = None  # (H, W) uint8, where hands were searched (None = everywhere)
    bent_over: bool = False  # the geodesics had the bent-over step weight
    short_arm: int = 0  # the arm (1 left, 2 right) whose hand was dropped by shorter_arm, 0 none
    reason: str = ""


@dataclass(frozen=True)
class _Hand:
    point_m: np.ndarray  # (3,)
    px: tuple[float, float]
    area_m2: float
    side: int
    purity: float  # share of the blob's decided pixels on its side
    blob: np.ndarray  # (n,) flat indices of the pixels the point was taken from


class Perceiver:
    """Finds head, torso angle and hands in the frames of one camera.

    Parameters
    ----------
    cfg : CellConfig
        Its camera must have the frames' resolution (``cfg.with_camera(cfg.camera.at_resolution(w, h))``).
    hand_strategy : {"per_side", "paper"}, optional (default :data:`defaults.HAND_STRATEGY`)
    hand_tip_fraction : float in (0, 1], optional (default :data:`defaults.HAND_TIP_FRACTION`)
    step_weight_mm_per_px : int, optional, overrides ``cfg.perception.step_weight_mm_per_px``.
    max_jump_mm, jump_penalty_mm : int, optional, penalised jumps (defaults in :mod:`defaults`;
        ``max_jump_mm <= jump_limit_mm`` cuts every jump, as in the paper).
    hand_core_radius_m : float >= 0, optional (default :data:`defaults.HAND_CORE_RADIUS_M`),
        hands are searched only among the upper-body pixels an opening by a disc of this
        radius keeps; 0 disables the opening.
    hand_core_edge_mm : float >= 0, optional (default :data:`defaults.HAND_CORE_EDGE_MM`), for that
        opening the lower side of a depth step larger than this is an edge of the body; 0: none.
    hand_max_behind_head_m : float, optional (default :data:`defaults.HAND_MAX_BEHIND_HEAD_M`),
        hands are searched only up to this far behind the head top along the torso's forward
        axis; ``math.inf`` disables the limit.
    bent_step_weight_mm_per_px : int >= 0, optional (default :data:`defaults.BENT_STEP_WEIGHT_MM_PER_PX`),
        the step weight of the geodesics in frames where the worker is bent over (head top more
        than :data:`defaults.BENT_HEAD_DROP_M` below his upright height, see :func:`is_bent_over`);
        0 disables (every frame gets ``step_weight_mm_per_px``).
    hand_min_geodesic_share : float in [0, 1), optional (default :data:`defaults.HAND_MIN_GEODESIC_SHARE`),
        a hand geodesically nearer the head than this share of the other hand's distance is
        reported not found (see :func:`shorter_arm`); 0 disables.
    hand_gate_m : float >= 0, optional (default :data:`defaults.HAND_GATE_M`), a hand farther
        than this from its constant-velocity prediction is searched again near the prediction
        (see :meth:`_gate`); 0 disables the gate.
    keep_debug : bool, keep the intermediate results of the last frame in ``self.debug``.
    """

    def __init__(
        self,
        cfg: CellConfig,
        *,
        hand_strategy: str | None = None,
        hand_tip_fraction: float | None = None,
        step_weight_mm_per_px: int | None = None,
        max_jump_mm: int | None = None,
        jump_penalty_mm: int | None = None,
        hand_core_radius_m: float | None = None,
        hand_core_edge_mm: float | None = None,
        hand_max_behind_head_m: float | None = None,
        hand_gate_m: float | None = None,
        bent_step_weight_mm_per_px: int | None = None,
        hand_min_geodesic_share: float | None = None,
        keep_debug: bool = False,
    ):
        self.cfg = cfg
        self.camera = Camera.from_config(cfg.camera)
        p = cfg.perception
        ws = cfg.workspace
        self.jump_limit_mm = int(p.jump_limit_mm)
        self.step_weight_mm_per_px = int(p.step_weight_mm_per_px if step_weight_mm_per_px is None else step_weight_mm_per_px)
        if self.step_weight_mm_per_px < 0:
            raise ValueError(f"step_weight_mm_per_px: must be >= 0, got {self.step_weight_mm_per_px}")
        self.max_jump_mm = int(D.MAX_JUMP_MM if max_jump_mm is None else max_jump_mm)
        self.jump_penalty_mm = int(D.JUMP_PENALTY_MM if jump_penalty_mm is None else jump_penalty_mm)
        self.hand_strategy = D.HAND_STRATEGY if hand_strategy is None else hand_strategy
        if self.hand_strategy not in ("per_side", "paper"):
            raise ValueError(f"hand_strategy: must be 'per_side' or 'paper', got {self.hand_strategy!r}")
        self.hand_tip_fraction = float(D.HAND_TIP_FRACTION if hand_tip_fraction is None else hand_tip_fraction)
        if not 0.0 < self.hand_tip_fraction <= 1.0:
            raise ValueError(f"hand_tip_fraction: must be within (0, 1], got {self.hand_tip_fraction}")
        self.hand_core_radius_m = float(D.HAND_CORE_RADIUS_M if hand_core_radius_m is None else hand_core_radius_m)
        if not (math.isfinite(self.hand_core_radius_m) and self.hand_core_radius_m >= 0.0):
            raise ValueError(f"hand_core_radius_m: must be finite and >= 0, got {self.hand_core_radius_m}")
        self.hand_core_edge_mm = float(D.HAND_CORE_EDGE_MM if hand_core_edge_mm is None else hand_core_edge_mm)
        if not (math.isfinite(self.hand_core_edge_mm) and self.hand_core_edge_mm >= 0.0):
            raise ValueError(f"hand_core_edge_mm: must be finite and >= 0, got {self.hand_core_edge_mm}")
        self.hand_max_behind_head_m = float(
            D.HAND_MAX_BEHIND_HEAD_M if hand_max_behind_head_m is None else hand_max_behind_head_m
        )
        if math.isnan(self.hand_max_behind_head_m):
            raise ValueError("hand_max_behind_head_m: must not be NaN")
        self.hand_gate_m = float(D.HAND_GATE_M if hand_gate_m is None else hand_gate_m)
        if not (math.isfinite(self.hand_gate_m) and self.hand_gate_m >= 0.0):
            raise ValueError(f"hand_gate_m: must be finite and >= 0, got {self.hand_gate_m}")
        self.hand_min_geodesic_share = float(
            D.HAND_MIN_GEODESIC_SHARE if hand_min_geodesic_share is None else hand_min_geodesic_share
        )
        if not 0.0 <= self.hand_min_geodesic_share < 1.0:
            raise ValueError(f"hand_min_geodesic_share: must be within [0, 1), got {self.hand_min_geodesic_share}")
        self.bent_step_weight_mm_per_px = int(
            D.BENT_STEP_WEIGHT_MM_PER_PX if bent_step_weight_mm_per_px is None else bent_step_weight_mm_per_px
        )
        if self.bent_step_weight_mm_per_px < 0:
            raise ValueError(f"bent_step_weight_mm_per_px: must be >= 0, got {self.bent_step_weight_mm_per_px}")
        self.bench_top_mm = cfg.bench.top_height_m * 1000.0
        # only pixels lower than this can be the low side of a step edge of the hand core
        self._core_edge_low_mm = self.bench_top_mm + D.HAND_CORE_EDGE_LOW_M * 1000.0
        # the worker's reach ends a little beyond the claws' take points: farther is the robot
        # (its arm carries the claws into the workspace and would extend the hand's geodesic)
        y_hi = min(ws.y_range_m[1], max(cfg.robot.right_claw_m[1], cfg.robot.left_claw_m[1]) + D.REACH_BEYOND_CLAWS_M)
        self._box = workspace_box_mm(
            cfg.bench.top_height_m, ws.min_height_above_bench_m, ws.max_height_m, ws.x_range_m, (ws.y_range_m[0], y_hi)
        )
        self._h_lo = int(math.floor(self._box[4]))
        self._h_hi = int(math.ceil(self._box[5]))
        self._head_max_y_mm = (cfg.bench.y_range_m[0] + D.HEAD_MAX_OVER_BENCH_M) * 1000.0
        keep_out = box_keep_out_mm(cfg.box.centre_m, cfg.box.size_m, D.BOX_WALL_MARGIN_M, D.BOX_FLOOR_MARGIN_M)
        self.segmenter = UpperBodySegmenter(
            self.camera, self._box, self.jump_limit_mm, D.SUPPORT_MIN_NEIGHBOURS, keep_out
        )
        self.shape = self.segmenter.shape
        # pixel footprint (m^2 per pixel per m^2 of depth) for areas
        self._area_per_mm2 = 1e-6 / (self.camera.fx * self.camera.fy)
        self.keep_debug = keep_debug
        self.debug = PerceptionDebug()
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the left/right tracks and the head heights (a new worker, a new session)."""
        self._prev_t = -math.inf
        # the head-top heights (m) of the last frames with a worker, a ring buffer
        self._head_z = np.full(D.HEAD_REF_WINDOW_FRAMES, math.nan)
        self._n_head_z = 0
        self._head_i = 0
        self._prev = {LEFT: None, RIGHT: None}
        # per arm: (point (3,), velocity (3,), t) of the last reported hand, and how many frames
        # in a row the gate has kept it against the frame's own choice
        self._motion = {LEFT: None, RIGHT: None}
        self._n_gated = {LEFT: 0, RIGHT: 0}

    # ------------------------------------------------------------------ main
    def process(self, frame: DepthFrame) -> Posture:
        """One frame -> Posture. Raises ValueError for a malformed frame, never for its content."""
        if not isinstance(frame, DepthFrame):
            raise ValueError(f"frame: must be an agent.records.DepthFrame, got {type(frame).__name__}")
        check_depth_image(frame.depth_mm, self.shape)
        t = float(frame.t)
        if not math.isfinite(t):
            raise ValueError(f"frame.t: must be finite, got {frame.t!r}")
        if t - self._prev_t > D.TRACK_MAX_GAP_S or t < self._prev_t:
            self.reset()
        self._prev_t = t
        dbg = PerceptionDebug() if self.keep_debug else None
        posture = self._process(frame.depth_mm, t, dbg)
        if dbg is not None:
            self.debug = dbg
        return posture

    def _absent(self, t: float, dbg, reason: str) -> Posture:
        """Nobody (recognisable) in the cell: everything NaN, tracks forgotten."""
        if dbg is not None:
            dbg.reason = reason
        self._prev = {LEFT: None, RIGHT: None}
        self._motion = {LEFT: None, RIGHT: None}
        self._n_gated = {LEFT: 0, RIGHT: 0}
        return Posture(
            t=t,
            present=False,
            head_m=np.array(_NAN3),
            left_hand_m=np.array(_NAN3),
            right_hand_m=np.array(_NAN3),
            torso_angle_rad=math.nan,
        )

    def _process(self, depth: np.ndarray, t: float, dbg) -> Posture:
        h, w = self.shape
        body = self.segmenter(depth)
        if dbg is not None:
            dbg.body = body
        if body.n_pixels == 0:
            return self._absent(t, dbg, "no upper-body pixels")
        idx = body.index
        d_b = depth.ravel()[idx].astype(np.float64)
        area_px = d_b * d_b * self._area_per_mm2  # (n,) m^2 per pixel
        if area_px.sum() < D.BODY_MIN_AREA_M2:
            return self._absent(t, dbg, "upper body too small")
        x_b = body.x_mm.ravel()[idx]
        y_b = body.y_mm.ravel()[idx]
        z_b = body.h_mm.ravel()[idx]

        # ---- head top: largest blob among the highest pixels (paper IV-A 1)
        # candidates: the worker's side of the cell only (the robot's claws and arms reach into the
        # workspace and may stand higher than a bent-over worker's head)
        on_worker_side = y_b <= self._head_max_y_mm
        if not on_worker_side.any():
            return self._absent(t, dbg, "no upper-body pixels on the worker's side")
        # the same histogram threshold as on an image of these candidates, from their heights alone
        thr, _ = top_threshold_values(z_b[on_worker_side], self._h_lo, self._h_hi, self.cfg.perception.head_top_fraction)
        is_top = on_worker_side & (z_b >= thr)
        top_idx = idx[is_top]
        top_lab, n_top = label_pixels(top_idx, (h, w))
        head_area = np.bincount(top_lab, weights=area_px[is_top], minlength=n_top + 1)
        k = int(np.argmax(head_area))
        if head_area[k] < D.HEAD_MIN_AREA_M2:
            return self._absent(t, dbg, "no head-sized blob among the highest pixels")
        if head_area[k] > D.HEAD_MAX_AREA_M2:
            return self._absent(t, dbg, "the highest blob is too wide to be a head (a flat object)")
        in_head = top_lab == k
        hpix = top_idx[in_head]
        hu, hv = hpix % w, hpix // w
        cu, cv = hu.mean(), hv.mean()
        src = int(hpix[np.argmin((hu - cu) ** 2 + (hv - cv) ** 2)])
        head_m = np.array(
            [body.x_mm.flat[src], body.y_mm.flat[src], body.h_mm.flat[src]], np.float64
        ) / 1000.0
        if head_m[2] * 1000.0 < self.bench_top_mm + D.HEAD_MIN_ABOVE_BENCH_M * 1000.0:
            return self._absent(t, dbg, "highest blob too low to be a head")
        if dbg is not None:
            dbg.head_px = (src % w, src // w)

        # ---- shoulders and torso angle (paper IV-A 1)
        shoulder_mm = head_m[2] * 1000.0 - self.cfg.perception.head_to_shoulder_drop_m * 1000.0
        torso, shoulders, axis, origin = self._shoulders(x_b, y_b, z_b, area_px, head_m, shoulder_mm)

        # ---- geodesics from the head top (paper IV-A 2-3), with the in-plane step when bent over
        step = self.step_weight_mm_per_px
        if self.bent_step_weight_mm_per_px > 0:
            bent = is_bent_over(self._head_z[: self._n_head_z], head_m[2])
            if bent:
                step = self.bent_step_weight_mm_per_px
            if dbg is not None:
                dbg.bent_over = bent
        self._head_z[self._head_i] = head_m[2]
        self._head_i = (self._head_i + 1) % self._head_z.size
        self._n_head_z = min(self._n_head_z + 1, self._head_z.size)
        # penalised jumps only near the torso, where the body's own depth edges are (a forearm
        # seen below a hanging upper arm); farther out a jump is to a tool, a part or the box
        jump_ok = np.zeros(h * w, np.uint8)
        r2 = (D.JUMP_ZONE_RADIUS_M * 1000.0) ** 2
        jump_ok[idx[(x_b - head_m[0] * 1000.0) ** 2 + (y_b - head_m[1] * 1000.0) ** 2 <= r2]] = 1
        fld = geodesic_field(
            depth,
            body.mask,
            (src % w, src // w),
            self.jump_limit_mm,
            step,
            self.max_jump_mm,
            self.jump_penalty_mm,
            jump_ok.reshape(h, w),
        )
        reached_area = float((depth.ravel()[fld.order].astype(np.float64) ** 2).sum() * self._area_per_mm2)
        if reached_area < D.WORKER_MIN_AREA_M2:
            # a head-like top on something too small to carry it: a robot arm, a box on a shelf
            return self._absent(t, dbg, "highest blob is not on a body-sized surface")
        side = np.zeros(h * w, np.int8)
        propagate_sides(
            fld.order,
            fld.parent.ravel(),
            body.x_mm.ravel(),
            body.y_mm.ravel(),
            body.h_mm.ravel(),
            shoulder_mm - D.SIDE_BELOW_SHOULDER_M * 1000.0,
            (D.SIDE_RADIUS_M * 1000.0) ** 2,
            origin[0],
            origin[1],
            axis[0],
            axis[1],
            D.SIDE_DEAD_ZONE_M * 1000.0,
            side,
        )
        if dbg is not None:
            dbg.geodesic = fld
            dbg.side = side.reshape(h, w)

        # ---- hands: blobs among the geodesically farthest pixels that may be a hand
        allowed = self._hand_search_region(depth, body, head_m, axis, x_b, y_b)
        # the reached pixels of the search region, in settling order (for _hands and _gate)
        order = fld.order if allowed is None else fld.order[allowed[fld.order] != 0]
        hands, merged, far = self._hands(fld, side, depth, body, order)
        short = self._short_arm(hands, fld)
        if short:
            hands = {s: hd for s, hd in hands.items() if s != short}
            merged = False
        if dbg is not None:
            dbg.far_px = far
            dbg.short_arm = short
            dbg.hand_region = None if allowed is None else allowed.reshape(h, w)
        if self.hand_gate_m > 0.0:
            hands, regated = self._gate(hands, t, side, depth, body, order)
            if regated and LEFT in hands and RIGHT in hands:
                merged = _touching(hands[LEFT].blob, hands[RIGHT].blob, w)
        hands = self._track(hands)
        self._remember_motion(hands, t)
        left, right = hands.get(LEFT), hands.get(RIGHT)
        if dbg is not None:
            for name, hd in (("left", left), ("right", right)):
                if hd is not None:
                    dbg.hand_px[name] = hd.px
                    dbg.hand_blob[name] = hd.blob
        conf_head = float(min(1.0, head_area[k] / (2 * D.HEAD_MIN_AREA_M2)))
        return Posture(
            t=t,
            present=True,
            head_m=head_m,
            left_hand_m=left.point_m.copy() if left is not None else np.array(_NAN3),
            right_hand_m=right.point_m.copy() if right is not None else np.array(_NAN3),
            torso_angle_rad=torso,
            head_found=True,
            left_found=left is not None,
            right_found=right is not None,
            hands_merged=bool(merged and left is not None and right is not None),
            confidence=np.array(
                [
                    conf_head,
                    0.0 if left is None else min(1.0, left.area_m2 / D.HAND_FULL_AREA_M2) * left.purity,
                    0.0 if right is None else min(1.0, right.area_m2 / D.HAND_FULL_AREA_M2) * right.purity,
                ]
            ),
            shoulders_m=shoulders,
        )

    # ------------------------------------------------------------------ parts
    def _shoulders(self, x_b, y_b, z_b, area_px, head_m, shoulder_mm):
        """Torso angle, (2, 3) shoulders, unit axis left->right and origin (mm) of the torso frame.

        The shoulder band is the upper-body slice at the anatomical drop below the head top,
        within a radius of the head; its principal horizontal axis is the shoulder line.
        """
        half = D.SHOULDER_BAND_HALF_M * 1000.0
        r2 = (D.SHOULDER_RADIUS_M * 1000.0) ** 2
        hx, hy = head_m[0] * 1000.0, head_m[1] * 1000.0
        sel = (np.abs(z_b - shoulder_mm) <= half) & ((x_b - hx) ** 2 + (y_b - hy) ** 2 <= r2)
        fallback = (math.nan, np.full((2, 3), math.nan), (1.0, 0.0), (hx, hy))
        if area_px[sel].sum() < D.SHOULDER_MIN_AREA_M2:
            return fallback
        wts = area_px[sel]
        wsum = wts.sum()
        xs = x_b[sel].astype(np.float64)
        ys = y_b[sel].astype(np.float64)
        mx, my = float(wts @ xs) / wsum, float(wts @ ys) / wsum
        dx, dy = xs - mx, ys - my
        cxx, cyy, cxy = float(wts @ (dx * dx)) / wsum, float(wts @ (dy * dy)) / wsum, float(wts @ (dx * dy)) / wsum
        # principal axis of the 2x2 covariance in closed form
        lam = 0.5 * (cxx + cyy) + math.sqrt(0.25 * (cxx - cyy) ** 2 + cxy * cxy)
        angle = 0.5 * math.atan2(2.0 * cxy, cxx - cyy)  # in (-pi/2, pi/2]: facing the robot's half-plane
        ax, ay = math.cos(angle), math.sin(angle)
        half_len = math.sqrt(3.0 * max(lam, 0.0))  # a uniform strip of length L has var L^2/12
        zs = float(wts @ z_b[sel]) / wsum
        shoulders = np.array(
            [[mx - ax * half_len, my - ay * half_len, zs], [mx + ax * half_len, my + ay * half_len, zs]]
        ) / 1000.0
        return angle, shoulders, (ax, ay), (mx, my)

    def _hand_search_region(self, depth, body: UpperBody, head_m, axis, x_b, y_b):
        """(H * W,) uint8, 1 where a hand may be (None = everywhere); see docs/perception.md.

        Two limits: (1) the opening by a disc of ``hand_core_radius_m``: what a hand holds or
        touches (parts, the assembly, the gun) is thinner than a hand and joins it without a
        depth jump; unopened, its far end is the farthest pixel of the arm. (2) Not farther than
        ``hand_max_behind_head_m`` behind the head top: the back of a leaning torso slopes down
        away from the head and its low end would otherwise pass for a hand.
        """
        h, w = self.shape
        allowed = None
        if self.hand_core_radius_m > 0.0:
            allowed = body_hand_core(
                depth,
                body.mask,
                1.0 / self.camera.fx,
                self.hand_core_radius_m * 1000.0,
                body.h_mm,
                self.hand_core_edge_mm,
                self._core_edge_low_mm,
            ).ravel()
        if math.isfinite(self.hand_max_behind_head_m):
            # forward = the left->right shoulder axis turned +90 degrees (the worker faces +y)
            fx_, fy_ = -axis[1], axis[0]
            idx = body.index
            fwd = (x_b - head_m[0] * 1000.0) * fx_ + (y_b - head_m[1] * 1000.0) * fy_
            behind = idx[fwd < -self.hand_max_behind_head_m * 1000.0]
            if allowed is None:
                allowed = np.zeros(h * w, np.uint8)
                allowed[idx] = 1
            allowed[behind] = 0
        return allowed

    def _hands(self, fld: GeodesicField, side, depth, body: UpperBody, order):
        """Hand blobs among the geodesically farthest pixels -> ({side: _Hand}, merged, candidates).

        ``order``: the reached pixels that may be hand pixels (the search region), in settling
        order; the farthest share is taken of them.
        """
        h, w = self.shape
        n = order.shape[0]
        frac = self.cfg.perception.hand_far_fraction
        if self.hand_strategy == "per_side":
            s_ord = side[order]
            k = max(1, int(math.ceil(0.5 * frac * n)))
            cands = [order[s_ord == s][-k:] for s in (LEFT, RIGHT)]
            far = np.concatenate(cands)
            far_cls = np.concatenate([np.full(c.size, s, np.uint8) for c, s in zip(cands, (LEFT, RIGHT))])
        else:
            k = max(1, int(math.ceil(frac * n)))
            far = order[-k:]
            far_cls = np.ones(far.size, np.uint8)
        if far.size == 0:
            return {}, False, far
        far_lab, n_blobs = label_pixels(far, (h, w), far_cls)
        d_far = depth.ravel()[far].astype(np.float64)
        a_far = d_far * d_far * self._area_per_mm2
        area = np.bincount(far_lab, weights=a_far, minlength=n_blobs + 1)
        blob_cls = np.zeros(n_blobs + 1, np.uint8)
        blob_cls[far_lab] = far_cls
        s_far = side[far]
        n_l = np.bincount(far_lab, weights=(s_far == LEFT), minlength=n_blobs + 1)
        n_r = np.bincount(far_lab, weights=(s_far == RIGHT), minlength=n_blobs + 1)
        dist_far = fld.dist.ravel()[far]

        def make(lab: int, s: int, own_side_only: bool = False) -> _Hand:
            sel = far_lab == lab
            if own_side_only:
                sel &= s_far == s
            px = far[sel]
            if self.hand_tip_fraction < 1.0:
                m = max(1, int(math.ceil(self.hand_tip_fraction * px.size)))
                px = px[np.argsort(dist_far[sel], kind="stable")[-m:]]
            pts = np.stack([body.x_mm.ravel()[px], body.y_mm.ravel()[px], body.h_mm.ravel()[px]], 1)
            decided = n_l[lab] + n_r[lab]
            purity = (n_l[lab] if s == LEFT else n_r[lab]) / decided if decided else 0.5
            return _Hand(
                pts.mean(0) / 1000.0,
                (float((px % w).mean()), float((px // w).mean())),
                float(area[lab]),
                s,
                float(purity),
                px,
            )

        hands: dict[int, _Hand] = {}
        by_area = np.argsort(area)[::-1]
        big = by_area[(by_area != 0) & (area[by_area] >= D.HAND_MIN_AREA_M2)].tolist()
        if self.hand_strategy == "per_side":
            chosen = {}
            for s in (LEFT, RIGHT):
                mine = [lab for lab in big if blob_cls[lab] == s]
                if mine:
                    chosen[s] = mine[0]
                    hands[s] = make(mine[0], s)
            merged = len(chosen) == 2 and _touching(far[far_lab == chosen[LEFT]], far[far_lab == chosen[RIGHT]], w)
            return hands, merged, far
        # paper: the two largest blobs, sides by the arms their geodesics came down
        two = big[:2]
        merged = False
        if len(two) == 1:
            lab = two[0]
            if min(n_l[lab], n_r[lab]) >= D.MERGED_SIDE_SHARE * max(1.0, n_l[lab] + n_r[lab]):
                merged = True
                hands[LEFT] = make(lab, LEFT, own_side_only=True)
                hands[RIGHT] = make(lab, RIGHT, own_side_only=True)
            else:
                s = LEFT if n_l[lab] >= n_r[lab] else RIGHT
                hands[s] = make(lab, s)
        elif len(two) == 2:
            a, b = two
            # the assignment that puts more pixels on their own side
            if n_l[a] + n_r[b] >= n_r[a] + n_l[b]:
                hands[LEFT], hands[RIGHT] = make(a, LEFT), make(b, RIGHT)
            else:
                hands[LEFT], hands[RIGHT] = make(b, LEFT), make(a, RIGHT)
        return hands, merged, far

    def _short_arm(self, hands: dict, fld: GeodesicField) -> int:
        """The arm whose hand is no arm's end (see :func:`shorter_arm`), 0 if none or disabled."""
        if self.hand_min_geodesic_share <= 0.0 or LEFT not in hands or RIGHT not in hands:
            return 0
        dist = fld.dist.ravel()
        g_left = float(dist[hands[LEFT].blob].mean())
        g_right = float(dist[hands[RIGHT].blob].mean())
        return shorter_arm(g_left, g_right, self.hand_min_geodesic_share)

    def _gate(self, hands: dict, t: float, side, depth, body: UpperBody, order):
        """Reject a hand that jumps away from where its arm's hand was heading.

        Per arm, the hand is predicted at constant velocity from the last reported one; when the
        frame's choice lies more than ``hand_gate_m`` (horizontally) from the prediction, the hand
        is searched again among the same candidates (this arm's reached pixels in the search
        region, the same farthest share) within ``hand_gate_m`` of the prediction. The override
        lasts at most ``HAND_GATE_MAX_FRAMES`` frames in a row; then the frame's choice is
        taken (a real fast move, or a track that went wrong). Only pixels seen in this frame
        make a hand: nothing is carried over or invented. Returns (hands, replaced any).
        """
        h, w = self.shape
        out = dict(hands)
        replaced = False
        n = order.shape[0]
        for s in (LEFT, RIGHT):
            mo = self._motion[s]
            if mo is None:
                continue
            point, vel, t0 = mo
            pred = point + vel * (t - t0)
            cur = hands.get(s)
            if cur is not None and math.hypot(*(cur.point_m[:2] - pred[:2])) <= self.hand_gate_m:
                self._n_gated[s] = 0
                continue
            if self._n_gated[s] >= D.HAND_GATE_MAX_FRAMES:
                self._n_gated[s] = 0
                continue
            mine = order[side[order] == s]
            xm = body.x_mm.ravel()[mine] - pred[0] * 1000.0
            ym = body.y_mm.ravel()[mine] - pred[1] * 1000.0
            near = mine[xm * xm + ym * ym <= (self.hand_gate_m * 1000.0) ** 2]
            k = max(1, int(math.ceil(0.5 * self.cfg.perception.hand_far_fraction * n)))
            near = near[-k:]  # settling order: the farthest last
            if near.size == 0:
                continue
            lab, n_blobs = label_pixels(near, (h, w))
            d_near = depth.ravel()[near].astype(np.float64)
            area = np.bincount(lab, weights=d_near * d_near * self._area_per_mm2, minlength=n_blobs + 1)
            area[0] = 0.0
            best = int(np.argmax(area))
            if area[best] < D.HAND_MIN_AREA_M2:
                continue
            px = near[lab == best]
            pts = np.stack([body.x_mm.ravel()[px], body.y_mm.ravel()[px], body.h_mm.ravel()[px]], 1)
            out[s] = _Hand(
                pts.mean(0) / 1000.0,
                (float((px % w).mean()), float((px // w).mean())),
                float(area[best]),
                s,
                1.0,  # every pixel is on this arm
                px,
            )
            self._n_gated[s] += 1
            replaced = True
        return out, replaced

    def _remember_motion(self, hands: dict, t: float) -> None:
        """Update each arm's last hand and its (smoothed) velocity; a hand not found ends its track."""
        for s in (LEFT, RIGHT):
            hd = hands.get(s)
            mo = self._motion[s]
            if hd is None:
                self._motion[s] = None
                self._n_gated[s] = 0
                continue
            if mo is None or t <= mo[2]:
                self._motion[s] = (hd.point_m, np.zeros(3), t)
                continue
            vel = (hd.point_m - mo[0]) / (t - mo[2])
            self._motion[s] = (hd.point_m, D.HAND_VELOCITY_SMOOTHING * mo[1] + (1.0 - D.HAND_VELOCITY_SMOOTHING) * vel, t)

    def _track(self, hands: dict) -> dict:
        """Keep left/right stable: swap when the previous frame's tracks say so by a clear margin."""
        pl, pr = self._prev[LEFT], self._prev[RIGHT]
        if LEFT in hands and RIGHT in hands and pl is not None and pr is not None:
            l, r = hands[LEFT].point_m, hands[RIGHT].point_m
            straight = np.linalg.norm(l - pl) + np.linalg.norm(r - pr)
            swapped = np.linalg.norm(l - pr) + np.linalg.norm(r - pl)
            if swapped + D.SWAP_MARGIN_M < straight:
                hands = {LEFT: _relabel(hands[RIGHT], LEFT), RIGHT: _relabel(hands[LEFT], RIGHT)}
        self._prev = {s: (hands[s].point_m if s in hands else None) for s in (LEFT, RIGHT)}
        return hands


def _relabel(hd: _Hand, s: int) -> _Hand:
    return _Hand(hd.point_m, hd.px, hd.area_m2, s, hd.purity, hd.blob)


def _touching(a_px: np.ndarray, b_px: np.ndarray, w: int) -> bool:
    """True if a pixel of ``a_px`` is an 8-neighbour of a pixel of ``b_px`` (flat indices)."""
    ua, va = a_px % w, a_px // w
    ub, vb = b_px % w, b_px // w
    # candidates: b pixels within the a blob's bounding box grown by one
    near = (ub >= ua.min() - 1) & (ub <= ua.max() + 1) & (vb >= va.min() - 1) & (vb <= va.max() + 1)
    if not near.any():
        return False
    ub, vb = ub[near], vb[near]
    du = np.abs(ua[:, None] - ub[None, :])
    dv = np.abs(va[:, None] - vb[None, :])
    return bool(np.any((du <= 1) & (dv <= 1)))


def shorter_arm(g_left: float, g_right: float, share: float) -> int:
    """``LEFT`` or ``RIGHT`` if that hand's geodesic distance from the head is less than ``share``
    times the other's, else 0.

    Both arms are about as long, and a hand is at an arm's end, so both hands are about as far
    from the head top along the body. Bent over the parts box (G5) the right arm crosses under the
    head: its forearm is reached straight from the head's edge and is taken for the left arm, and
    the right arm's "farthest" pixels are its start on the shoulder, geodesically much nearer than
    the left hand. Such a hand is invented, so it is reported not found (docs/perception.md).
    """
    if g_left < share * g_right:
        return LEFT
    if g_right < share * g_left:
        return RIGHT
    return 0


def is_bent_over(head_z_m: np.ndarray, z_m: float) -> bool:
    """True if a head top at height ``z_m`` (m) is that of a worker bent over.

    ``head_z_m``: (n,) the worker's head-top heights (m) over the last frames, any order. His
    upright height is their :data:`defaults.HEAD_REF_PERCENTILE` percentile (as the features
    measure the stature); bent over = more than :data:`defaults.BENT_HEAD_DROP_M` below it. With
    fewer than :data:`defaults.HEAD_REF_MIN_FRAMES` heights there is no reference: False.
    """
    n = head_z_m.shape[0]
    if n < D.HEAD_REF_MIN_FRAMES:
        return False
    # the nearest-rank order statistic: np.percentile costs ~40 us per call, this ~3 us
    k = int(round(D.HEAD_REF_PERCENTILE / 100.0 * (n - 1)))
    return bool(z_m < float(np.partition(head_z_m, k)[k]) - D.BENT_HEAD_DROP_M)
