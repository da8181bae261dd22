"""The perception stage: DepthFrame -> Posture (paper IV-A), stateful for the hands' tracks.

One frame goes through the stages of docs/perception.md, each a function on arrays in its own
module: upper body (:mod:`segment`) -> head top (:mod:`head`) -> shoulders and torso angle
(:mod:`torso`) -> geodesics from the head top and the arm each came down (:mod:`arms`) -> hand
search region and hand candidates (:mod:`hands`) -> plausibility checks (:mod:`plausibility`)
-> the hands' tracks (:mod:`tracker`). Every tunable is a field of :class:`PerceptionParams`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agent.config import CellConfig
from agent.geometry import Camera
from agent.perception.arms import arm_sides, geodesics_from_head, reached_area_m2
from agent.perception.geodesic import GeodesicField
from agent.perception.hands import (
    Hand,
    hand_at_arm_end,
    hand_candidates,
    hand_near,
    hand_search_region,
    touching,
)
from agent.perception.head import UprightHeight, head_top
from agent.perception.params import PerceptionParams
from agent.perception.plausibility import (
    BODY_CHECKS,
    HEAD_CHECKS,
    SURFACE_CHECKS,
    first_failure,
    implausible_hands,
)
from agent.perception.scene import BodyPixels, CellFrame
from agent.perception.segment import UpperBody, UpperBodySegmenter, box_keep_out_mm, check_depth_image
from agent.perception.torso import shoulder_line
from agent.perception.tracker import HandTracker
from agent.perception.tree_kernels import LEFT, RIGHT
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
    body_scale: float = 1.0  # the body's lengths were scaled by this (his stature / the reference)
    short_arm: int = 0  # the arm (1 left, 2 right) whose hand a hand check dropped, 0 none
    reason: str = ""  # why nobody is there: the failed check


class _NoWorker(Exception):
    """Nobody (recognisable) in the cell; the message is the reason."""


class Perceiver:
    """Finds head, torso angle and hands in the frames of one camera.

    Parameters
    ----------
    cfg : CellConfig
        Its camera must have the frames' resolution (``cfg.with_camera(cfg.camera.at_resolution(w, h))``).
    params : PerceptionParams, optional
        The tunables; default ``PerceptionParams.from_config(cfg)``.
    keep_debug : bool, keep the intermediate results of the last frame in ``self.debug``.
    """

    def __init__(self, cfg: CellConfig, params: PerceptionParams | None = None, *, keep_debug: bool = False):
        if params is None:
            params = PerceptionParams.from_config(cfg)
        elif not isinstance(params, PerceptionParams):
            raise ValueError(f"params: must be a PerceptionParams, got {type(params).__name__}")
        self.cfg = cfg
        self.params = p = params
        self.camera = Camera.from_config(cfg.camera)
        self.cell = CellFrame.from_config(cfg, self.camera, p)
        keep_out = box_keep_out_mm(
            cfg.box.centre_m, cfg.box.size_m, p.box_wall_margin_m, p.box_floor_margin_m
        )
        self.segmenter = UpperBodySegmenter(
            self.camera, self.cell.box_mm, p.jump_limit_mm, p.support_min_neighbours, keep_out
        )
        self.shape = self.segmenter.shape
        self.upright = UprightHeight(p)
        self._scaled: dict[int, PerceptionParams] = {}
        self._scale = 1.0
        self.tracker = HandTracker(p)
        self.keep_debug = keep_debug
        self.debug = PerceptionDebug()
        self.reset()

    def reset(self) -> None:
        """Forget the hands' tracks and the head heights (a new worker, a new session)."""
        self._prev_t = -math.inf
        self.upright.reset()
        self.tracker.forget()

    def process(self, frame: DepthFrame) -> Posture:
        """One frame -> Posture. Raises ValueError for a malformed frame, never for its content."""
        if not isinstance(frame, DepthFrame):
            raise ValueError(f"frame: must be an agent.records.DepthFrame, got {type(frame).__name__}")
        check_depth_image(frame.depth_mm, self.shape)
        t = float(frame.t)
        if not math.isfinite(t):
            raise ValueError(f"frame.t: must be finite, got {frame.t!r}")
        if t - self._prev_t > self.params.track_max_gap_s or t < self._prev_t:
            self.reset()
        self._prev_t = t
        dbg = PerceptionDebug() if self.keep_debug else None
        try:
            posture = self._process(frame.depth_mm, t, dbg)
        except _NoWorker as e:
            if dbg is not None:
                dbg.reason = str(e)
            self.tracker.forget()
            posture = _absent(t)
        if dbg is not None:
            self.debug = dbg
        return posture

    def _body_params(self, scale: float) -> PerceptionParams:
        """The parameters with the body's lengths scaled; scales 0.005 apart share them."""
        key = round(scale * 200.0)
        self._scale = key / 200.0
        got = self._scaled.get(key)
        if got is None:
            got = self._scaled[key] = self.params.scaled(key / 200.0)
        return got

    def _check(self, checks, subject) -> None:
        reason = first_failure(checks, subject, self.params, self.cell)
        if reason is not None:
            raise _NoWorker(reason)

    def _process(self, depth: np.ndarray, t: float, dbg: PerceptionDebug | None) -> Posture:
        p, cell = self.params, self.cell
        w = cell.shape[1]

        # 1. upper body: the pixels above the bench, in the workspace (paper IV-A 1)
        body = self.segmenter(depth)
        if dbg is not None:
            dbg.body = body
        px = BodyPixels.of(depth, body, cell)
        self._check(BODY_CHECKS, px)

        # 2. head top: the largest blob among the highest pixels (paper IV-A 1)
        head = head_top(body, px, cell, p)
        if isinstance(head, str):
            raise _NoWorker(head)
        self._check(HEAD_CHECKS, head)
        if dbg is not None:
            dbg.head_px = head.px(w)
        head_m = head.point_m
        # the body's lengths follow his stature (his upright head-top height)
        upright_m = self.upright.reference_m()
        p = self._body_params(p.body_scale_of(head_m[2] if upright_m is None else upright_m))
        if dbg is not None:
            dbg.body_scale = self._scale

        # 3. shoulders and torso angle (paper IV-A 1)
        torso = shoulder_line(px, head_m, p)

        # 4. geodesics from the head top (paper IV-A 2-3); bent over, path length counts too
        step = cell.step_mm_per_px if p.upright_step else p.step_weight_mm_per_px
        if p.bent_over_step:
            # as UprightHeight.is_bent_over, on the reference already taken (unscaled drop)
            bent = upright_m is not None and bool(head_m[2] < upright_m - self.params.bent_head_drop_m)
            if bent:
                step = cell.step_mm_per_px
            if dbg is not None:
                dbg.bent_over = bent
        self.upright.add(head_m[2])
        fld = geodesics_from_head(depth, body, px, head, step, cell, p)
        self._check(SURFACE_CHECKS, reached_area_m2(depth, fld, cell))
        if p.climb_sides and step != p.step_weight_mm_per_px:
            # path length counted: the arms' sides by the climb, the paper's weights (free jumps)
            climb = geodesics_from_head(depth, body, px, head, p.step_weight_mm_per_px, cell, p, True)
            side = arm_sides(climb, body, head_m, torso, p)
        else:
            side = arm_sides(fld, body, head_m, torso, p)
        if dbg is not None:
            dbg.geodesic = fld
            dbg.side = side.reshape(cell.shape)

        # 5. hands: blobs among the geodesically farthest pixels where a hand may be (paper IV-A 3)
        allowed = hand_search_region(depth, body, px, head_m, torso, cell, p)
        order = fld.order if allowed is None else fld.order[allowed[fld.order] != 0]
        hands, merged, far = hand_candidates(fld, side, depth, body, order, cell, p)
        if p.hand_band:
            hands = {s: hand_at_arm_end(hd, fld, side, body, order, p, w) for s, hd in hands.items()}

        # 6. plausibility: a hand that is no arm's end is invented
        dropped = implausible_hands(hands, fld, p)
        if dropped:
            hands = {s: hd for s, hd in hands.items() if s != dropped}
            merged = False
        if dbg is not None:
            dbg.far_px = far
            dbg.short_arm = dropped
            dbg.hand_region = None if allowed is None else allowed.reshape(cell.shape)

        # 7. tracks: a hand jumping off its track is searched again near it; left/right kept
        if p.velocity_gate:

            def search_near(s: int, pred_m: np.ndarray) -> Hand | None:
                hd = hand_near(pred_m, s, side, depth, body, order, cell, p)
                if hd is not None and p.hand_band:
                    hd = hand_at_arm_end(hd, fld, side, body, order, p, w)
                return hd

            hands, regated = self.tracker.gate(hands, t, search_near)
            if regated and LEFT in hands and RIGHT in hands:
                merged = touching(hands[LEFT].blob, hands[RIGHT].blob, w)
        hands = self.tracker.update(hands, t)

        left, right = hands.get(LEFT), hands.get(RIGHT)
        if dbg is not None:
            for name, hd in (("left", left), ("right", right)):
                if hd is not None:
                    dbg.hand_px[name] = hd.px
                    dbg.hand_blob[name] = hd.blob
        return Posture(
            t=t,
            present=True,
            head_m=head_m,
            left_hand_m=left.point_m.copy() if left is not None else np.array(_NAN3),
            right_hand_m=right.point_m.copy() if right is not None else np.array(_NAN3),
            torso_angle_rad=torso.angle_rad,
            head_found=True,
            left_found=left is not None,
            right_found=right is not None,
            hands_merged=bool(merged and left is not None and right is not None),
            confidence=np.array(
                [
                    head.confidence(p),
                    0.0 if left is None else left.confidence(p),
                    0.0 if right is None else right.confidence(p),
                ]
            ),
            shoulders_m=torso.shoulders_m,
        )


def _absent(t: float) -> Posture:
    """Nobody there: everything NaN."""
    return Posture(
        t=t,
        present=False,
        head_m=np.array(_NAN3),
        left_hand_m=np.array(_NAN3),
        right_hand_m=np.array(_NAN3),
        torso_angle_rad=math.nan,
    )
