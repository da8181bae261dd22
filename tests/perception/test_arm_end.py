"""The hand at the end of its arm: with path length in the geodesics' weights, a forearm level
with its hand is no plateau, and the hand point is the centroid of the arm's last hand length
(``hands.hand_at_arm_end``), not of the far blob at the finger tips."""

import dataclasses

import numpy as np
import pytest

from agent.config import load_config
from agent.perception import PerceptionParams
from agent.perception.geodesic import GeodesicField
from agent.perception.hands import Hand, hand_at_arm_end
from agent.perception.segment import UpperBody
from agent.perception.tree_kernels import LEFT, RIGHT

from .scenes import UPRIGHT, Arm, Figure, settled_posture


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def _straight_arm(n: int = 60, mm_per_px: float = 5.0):
    """One row of pixels along x, 5 mm apart, geodesic distance = x (mm); below it a second row,
    the other arm, with the same distances."""
    h, w = 2, n
    x = np.tile(np.arange(w) * mm_per_px, (h, 1)).astype(np.int32)
    y = np.zeros((h, w), np.int32)
    y[1] = 20
    z = np.full((h, w), 1000, np.int32)
    body = UpperBody(np.ones((h, w), np.uint8), x, y, z, h * w, np.arange(h * w, dtype=np.int32))
    dist = x.copy()
    fld = GeodesicField(
        dist, np.full((h, w), -1, np.int32), np.argsort(dist.ravel(), kind="stable").astype(np.int32)
    )
    side = np.full(h * w, LEFT, np.int8)
    side[w:] = RIGHT
    return body, fld, side, w


def test_the_hand_point_is_the_centroid_of_the_arms_last_band():
    body, fld, side, w = _straight_arm()
    p = PerceptionParams()
    tip = np.arange(w - 5, w, dtype=np.int64)  # the far blob: the last 25 mm
    hand = Hand(np.zeros(3), (0.0, 0.0), 0.002, LEFT, 0.9, tip)
    moved = hand_at_arm_end(hand, fld, side, body, fld.order, p, w)
    band_mm = p.hand_band_m * 1000.0
    x_tip = (w - 1) * 5.0
    # the pixels from the tip back one band, on this arm only (the other row has the same
    # distances, on the other arm)
    assert moved.point_m[0] * 1000.0 == pytest.approx(x_tip - band_mm / 2.0, abs=5.0)
    assert moved.point_m[1] == 0.0
    # what was found is kept: the blob, its area, its purity and side
    assert moved.blob is tip and moved.area_m2 == hand.area_m2 and moved.purity == 0.9 and moved.side == LEFT
    # the radius keeps far pixels of the same arm out: a band longer than the radius stops at it
    wide = dataclasses.replace(p, hand_band_m=0.25, hand_band_radius_m=0.05)
    cut = hand_at_arm_end(hand, fld, side, body, fld.order, wide, w)
    blob_x = np.mean(body.x_mm.ravel()[tip])
    assert cut.point_m[0] * 1000.0 == pytest.approx(
        np.mean([x for x in np.arange(w) * 5.0 if abs(x - blob_x) <= 50.0]), abs=0.5
    )


def test_the_band_is_a_body_length():
    p = PerceptionParams()
    s = p.scaled(1.2)
    assert s.hand_band_m == pytest.approx(1.2 * p.hand_band_m)
    assert s.hand_band_radius_m == pytest.approx(1.2 * p.hand_band_radius_m)


def _level_forearms() -> Figure:
    """Upright, both elbows out to the side and each forearm coming back in, level, to a hand
    raised forward at the elbows' height: from the elbow to the finger tips one plateau."""
    right = Arm((0.19, -0.25, 1.30), (0.42, -0.12, 1.10), (0.28, 0.08, 1.10), (0.24, 0.17, 1.10))
    left = Arm((-0.19, -0.25, 1.30), (-0.42, -0.12, 1.10), (-0.28, 0.08, 1.10), (-0.24, 0.17, 1.10))
    return Figure(UPRIGHT.head_top, left, right)


def test_a_forearm_level_with_its_hand_has_the_hand_at_its_end(cfg):
    fig = _level_forearms()
    depth = fig.scene().render(cfg)
    post = settled_posture(cfg, depth, upright_step=True, hand_band=True)
    flat = settled_posture(cfg, depth, upright_step=False, hand_band=False)
    for side in ("left", "right"):
        truth = fig.hand_m(side)
        assert np.linalg.norm(getattr(post, f"{side}_hand_m") - truth) < 0.035, side
        # |delta depth| alone: the farthest share is the whole plateau, its centroid up the forearm
        assert np.linalg.norm(getattr(flat, f"{side}_hand_m") - truth) > 0.045, side
