"""Hands (paper IV-A 3): where they may be, and blobs among the geodesically farthest pixels."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.perception.blobs import label_pixels
from agent.perception.geodesic import GeodesicField
from agent.perception.params import PerceptionParams
from agent.perception.scene import BodyPixels, CellFrame
from agent.perception.segment import UpperBody
from agent.perception.thickness import body_hand_core
from agent.perception.torso import Torso
from agent.perception.tree_kernels import LEFT, RIGHT

ARMS = (LEFT, RIGHT)


@dataclass(frozen=True)
class Hand:
    point_m: np.ndarray  # (3,)
    px: tuple[float, float]  # mean (u, v) of its pixels
    area_m2: float
    side: int  # LEFT or RIGHT
    purity: float  # share of the blob's decided pixels on its side
    blob: np.ndarray  # (n,) flat indices of the pixels the point was taken from

    def relabel(self, side: int) -> Hand:
        return Hand(self.point_m, self.px, self.area_m2, side, self.purity, self.blob)

    def confidence(self, p: PerceptionParams) -> float:
        return min(1.0, self.area_m2 / p.hand_full_area_m2) * self.purity


def _hand(body: UpperBody, px: np.ndarray, area_m2: float, side: int, purity: float, w: int) -> Hand:
    pts = np.stack([body.x_mm.ravel()[px], body.y_mm.ravel()[px], body.h_mm.ravel()[px]], 1)
    return Hand(
        pts.mean(0) / 1000.0, (float((px % w).mean()), float((px // w).mean())), area_m2, side, purity, px
    )


def hand_search_region(
    depth: np.ndarray,
    body: UpperBody,
    px: BodyPixels,
    head_m: np.ndarray,
    torso: Torso,
    cell: CellFrame,
    p: PerceptionParams,
) -> np.ndarray | None:
    """(H * W,) uint8, 1 where a hand may be; None = the whole body.

    Two limits: (1) ``hand_core``, an opening by a disc of ``hand_core_radius_m``: what a hand
    holds or touches (parts, the assembly, the gun) is thinner than a hand and joins it without
    a depth jump; unopened, its far end is the farthest pixel of the arm. (2)
    ``behind_head_limit``: the back of a leaning torso slopes down away from the head and its
    low end would otherwise pass for a hand.
    """
    h, w = cell.shape
    allowed = None
    if p.hand_core:
        edge_mm = p.hand_core_edge_mm if p.hand_core_step_edges else 0.0
        radius_mm = p.hand_core_radius_m * 1000.0
        allowed = body_hand_core(
            depth,
            body.mask,
            cell.inv_focal_px,
            radius_mm,
            body.h_mm,
            edge_mm,
            cell.core_edge_low_mm,
            border_inside=p.hand_core_border_inside,
        ).ravel()
    if p.behind_head_limit:
        fx_, fy_ = torso.forward
        fwd = (px.x_mm - head_m[0] * 1000.0) * fx_ + (px.y_mm - head_m[1] * 1000.0) * fy_
        behind = px.index[fwd < -p.hand_max_behind_head_m * 1000.0]
        if allowed is None:
            allowed = np.zeros(h * w, np.uint8)
            allowed[px.index] = 1
        allowed[behind] = 0
    return allowed


def hand_candidates(
    fld: GeodesicField,
    side: np.ndarray,
    depth: np.ndarray,
    body: UpperBody,
    order: np.ndarray,
    cell: CellFrame,
    p: PerceptionParams,
) -> tuple[dict[int, Hand], bool, np.ndarray]:
    """Hand blobs among the farthest pixels -> ({side: Hand}, hands merged, candidate pixels).

    ``order``: the reached pixels of the search region in settling order (nearest first); the
    farthest ``hand_far_fraction`` of them are the candidates: per arm ("per_side") or of the
    whole body ("paper": the two largest blobs, sides by the arms their geodesics came down).
    """
    h, w = cell.shape
    n = order.shape[0]
    frac = p.hand_far_fraction
    if p.hand_strategy == "per_side":
        s_ord = side[order]
        k = max(1, int(math.ceil(0.5 * frac * n)))
        cands = [order[s_ord == s][-k:] for s in ARMS]
        far = np.concatenate(cands)
        far_cls = np.concatenate([np.full(c.size, s, np.uint8) for c, s in zip(cands, ARMS)])
    else:
        k = max(1, int(math.ceil(frac * n)))
        far = order[-k:]
        far_cls = np.ones(far.size, np.uint8)
    if far.size == 0:
        return {}, False, far
    far_lab, n_blobs = label_pixels(far, (h, w), far_cls)
    d_far = depth.ravel()[far].astype(np.float64)
    area = np.bincount(far_lab, weights=d_far * d_far * cell.area_per_mm2, minlength=n_blobs + 1)
    blob_cls = np.zeros(n_blobs + 1, np.uint8)
    blob_cls[far_lab] = far_cls
    s_far = side[far]
    n_l = np.bincount(far_lab, weights=(s_far == LEFT), minlength=n_blobs + 1)
    n_r = np.bincount(far_lab, weights=(s_far == RIGHT), minlength=n_blobs + 1)
    dist_far = fld.dist.ravel()[far]

    def make(lab: int, s: int, own_side_only: bool = False) -> Hand:
        sel = far_lab == lab
        if own_side_only:
            sel &= s_far == s
        pix = far[sel]
        if p.hand_tip_fraction < 1.0:
            m = max(1, int(math.ceil(p.hand_tip_fraction * pix.size)))
            pix = pix[np.argsort(dist_far[sel], kind="stable")[-m:]]
        decided = n_l[lab] + n_r[lab]
        purity = (n_l[lab] if s == LEFT else n_r[lab]) / decided if decided else 0.5
        return _hand(body, pix, float(area[lab]), s, float(purity), w)

    hands: dict[int, Hand] = {}
    by_area = np.argsort(area)[::-1]
    big = by_area[(by_area != 0) & (area[by_area] >= p.hand_min_area_m2)].tolist()
    if p.hand_strategy == "per_side":
        chosen = {}
        for s in ARMS:
            mine = [lab for lab in big if blob_cls[lab] == s]
            if mine:
                chosen[s] = mine[0]
                hands[s] = make(mine[0], s)
        merged = len(chosen) == 2 and touching(far[far_lab == chosen[LEFT]], far[far_lab == chosen[RIGHT]], w)
        return hands, merged, far
    two = big[:2]
    merged = False
    if len(two) == 1:
        lab = two[0]
        if min(n_l[lab], n_r[lab]) >= p.merged_side_share * max(1.0, n_l[lab] + n_r[lab]):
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


def hand_near(
    pred_m: np.ndarray,
    s: int,
    side: np.ndarray,
    depth: np.ndarray,
    body: UpperBody,
    order: np.ndarray,
    cell: CellFrame,
    p: PerceptionParams,
) -> Hand | None:
    """The largest blob among arm ``s``'s far candidates within ``hand_gate_m`` of ``pred_m``.

    The same candidates as :func:`hand_candidates` (this arm's reached pixels in the search
    region, the same farthest share), nearer the prediction: only pixels seen in this frame make
    a hand, nothing is carried over.
    """
    h, w = cell.shape
    n = order.shape[0]
    mine = order[side[order] == s]
    xm = body.x_mm.ravel()[mine] - pred_m[0] * 1000.0
    ym = body.y_mm.ravel()[mine] - pred_m[1] * 1000.0
    near = mine[xm * xm + ym * ym <= (p.hand_gate_m * 1000.0) ** 2]
    k = max(1, int(math.ceil(0.5 * p.hand_far_fraction * n)))
    near = near[-k:]  # settling order: the farthest last
    if near.size == 0:
        return None
    lab, n_blobs = label_pixels(near, (h, w))
    d_near = depth.ravel()[near].astype(np.float64)
    area = np.bincount(lab, weights=d_near * d_near * cell.area_per_mm2, minlength=n_blobs + 1)
    area[0] = 0.0
    best = int(np.argmax(area))
    if area[best] < p.hand_min_area_m2:
        return None
    return _hand(body, near[lab == best], float(area[best]), s, 1.0, w)  # every pixel is on this arm


def hand_at_arm_end(
    hand: Hand,
    fld: GeodesicField,
    side: np.ndarray,
    body: UpperBody,
    order: np.ndarray,
    p: PerceptionParams,
    w: int,
) -> Hand:
    """``hand`` with its point moved to the centroid of the last hand length of its arm.

    The pixels of ``order`` (the search region's reached pixels) on the hand's arm that are
    within ``hand_band_m`` along the body of the blob's farthest pixel and within
    ``hand_band_radius_m`` of the blob's centre (the radius keeps a second far end of the
    same arm, e.g. the other hand when the hands touch, out). The blob, its area and purity
    are kept: they say what was found, the band only where its centre is.
    """
    dist = fld.dist.ravel()
    tip = int(dist[hand.blob].max())
    mine = order[(side[order] == hand.side) & (dist[order] >= tip - p.hand_band_m * 1000.0)]
    x, y = body.x_mm.ravel(), body.y_mm.ravel()
    dx = x[mine] - x[hand.blob].mean()
    dy = y[mine] - y[hand.blob].mean()
    band = mine[dx * dx + dy * dy <= (p.hand_band_radius_m * 1000.0) ** 2]
    if band.size == 0:  # the blob's own pixels are off the arm (a merged blob's other side)
        return hand
    moved = _hand(body, band, hand.area_m2, hand.side, hand.purity, w)
    return Hand(moved.point_m, moved.px, hand.area_m2, hand.side, hand.purity, hand.blob)


def touching(a_px: np.ndarray, b_px: np.ndarray, w: int) -> bool:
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
