"""HandTracker on hands built by hand: the velocity gate and stable left/right."""

import dataclasses

import numpy as np
import pytest

from agent.perception import PerceptionParams
from agent.perception.hands import Hand
from agent.perception.tracker import HandTracker
from agent.perception.tree_kernels import LEFT, RIGHT

P = PerceptionParams()
#: The tracker allowed to swap the arms' labels (the rule before arm_labels_decide)
TRACK_SWAPS = dataclasses.replace(P, arm_labels_decide=False)


def _hand(x, y, side, tag=0):
    return Hand(np.array([x, y, 1.0]), (0.0, 0.0), 0.005, side, 1.0, np.array([tag]))


def test_a_hand_jumping_off_its_track_is_searched_again_near_the_prediction():
    tr = HandTracker(P)
    asked = []

    def near(s, pred):
        asked.append((s, pred.copy()))
        return _hand(pred[0], pred[1], s, tag=7)

    # the left hand moves at 0.5 m/s along +x; 0.1 s apart
    for k in range(3):
        hands, replaced = tr.gate({LEFT: _hand(0.05 * k, 0.0, LEFT)}, 0.1 * k, near)
        assert not replaced
        tr.update(hands, 0.1 * k)
    assert asked == []
    # the smoothed velocity (half the last one, half the last step's) is 0, 0.25, 0.375 m/s
    # after the three frames: the prediction for t = 0.3 is 0.1 + 0.375 * 0.1
    hands, replaced = tr.gate({LEFT: _hand(0.14, 0.02, LEFT)}, 0.3, near)
    assert not replaced and asked == []
    # a jump of 0.3 m sideways: replaced by what the frame has near the prediction
    hands, replaced = tr.gate({LEFT: _hand(0.15, 0.3, LEFT)}, 0.3, near)
    assert replaced and hands[LEFT].blob[0] == 7
    assert asked[0][0] == LEFT and asked[0][1][0] == pytest.approx(0.1375) and asked[0][1][1] == 0.0


def test_the_gate_gives_way_after_its_frame_limit_and_nothing_is_invented():
    p = dataclasses.replace(P, hand_gate_max_frames=2)
    tr = HandTracker(p)
    tr.update({RIGHT: _hand(0.0, 0.0, RIGHT)}, 0.0)
    kept = []
    for k in range(1, 4):
        hands, replaced = tr.gate(
            {RIGHT: _hand(0.5, 0.0, RIGHT)}, 0.1 * k, lambda s, pred: _hand(pred[0], pred[1], s, 9)
        )
        kept.append(replaced)
        tr.update(hands, 0.1 * k)
    assert kept == [True, True, False]  # two frames held, then the frame's own choice
    # nothing near the prediction: the frame's choice stays (the gate invents no hand)
    tr = HandTracker(P)
    tr.update({RIGHT: _hand(0.0, 0.0, RIGHT)}, 0.0)
    hands, replaced = tr.gate({}, 0.1, lambda s, pred: None)
    assert hands == {} and not replaced


def test_the_arms_labels_decide_left_and_right():
    # the frame's arms call the hands the other way round from the previous frame (hands that
    # crossed, or a previous frame that had them wrong): the labels stand, the track follows
    tr = HandTracker(P)
    tr.update({LEFT: _hand(-0.2, 0.0, LEFT), RIGHT: _hand(0.2, 0.0, RIGHT)}, 0.0)
    out = tr.update({LEFT: _hand(0.2, 0.0, LEFT), RIGHT: _hand(-0.2, 0.0, RIGHT)}, 0.1)
    assert out[LEFT].point_m[0] > 0 > out[RIGHT].point_m[0]
    # and a wrong previous frame is not carried on: the next frame's labels stand too
    out = tr.update({LEFT: _hand(-0.2, 0.0, LEFT), RIGHT: _hand(0.2, 0.0, RIGHT)}, 0.2)
    assert out[LEFT].point_m[0] < 0 < out[RIGHT].point_m[0]


def test_left_and_right_swap_back_only_by_a_clear_margin():
    tr = HandTracker(TRACK_SWAPS)
    tr.update({LEFT: _hand(-0.2, 0.0, LEFT), RIGHT: _hand(0.2, 0.0, RIGHT)}, 0.0)
    # the frame calls the hands the other way round: the previous frame wins
    out = tr.update({LEFT: _hand(0.2, 0.0, LEFT), RIGHT: _hand(-0.2, 0.0, RIGHT)}, 0.1)
    assert out[LEFT].point_m[0] < 0 < out[RIGHT].point_m[0]
    assert out[LEFT].side == LEFT and out[RIGHT].side == RIGHT
    # hands close together: swapping would gain less than the margin, the frame's labels stay
    tr = HandTracker(TRACK_SWAPS)
    tr.update({LEFT: _hand(-0.01, 0.0, LEFT), RIGHT: _hand(0.01, 0.0, RIGHT)}, 0.0)
    out = tr.update({LEFT: _hand(0.01, 0.0, LEFT), RIGHT: _hand(-0.01, 0.0, RIGHT)}, 0.1)
    assert out[LEFT].point_m[0] > 0
    # forget: no previous frame, nothing to compare with
    tr.forget()
    out = tr.update({LEFT: _hand(0.2, 0.0, LEFT), RIGHT: _hand(-0.2, 0.0, RIGHT)}, 0.2)
    assert out[LEFT].point_m[0] > 0
