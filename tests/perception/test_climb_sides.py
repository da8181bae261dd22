"""The arms' sides by the climb (``climb_sides``): with path length in the geodesics' weights,
the arm with the shorter way to where the hands touch runs on over the other hand; the sides
then come from the paper's |delta depth| geodesics (jumps at their depth step alone)."""

import dataclasses

import numpy as np
import pytest

from agent.config import load_config
from agent.perception import Perceiver, PerceptionParams
from agent.perception.arms import geodesics_from_head
from agent.perception.head import head_top
from agent.perception.scene import BodyPixels

from .scenes import UPRIGHT, Arm, Figure, Worker, settled_posture

ON = dict(upright_step=True, hand_band=True)


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def _touching_hands() -> Figure:
    """Upright; the right elbow far out, a long way round to the right hand at the work point;
    the left arm straight in to a hand 6 cm lower whose finger tips touch the right hand (it
    steadies the part while the right hand works on it)."""
    right = Arm((0.19, -0.25, 1.30), (0.52, -0.02, 1.13), (0.16, 0.20, 1.10), (0.06, 0.26, 1.10))
    left = Arm((-0.19, -0.25, 1.30), (-0.24, -0.05, 1.12), (-0.12, 0.17, 1.04), (-0.02, 0.24, 1.04))
    return Figure(UPRIGHT.head_top, left, right)


def test_the_arm_with_the_shorter_way_does_not_take_the_other_hand(cfg):
    fig = _touching_hands()
    depth = fig.scene().render(cfg)
    err, posts = {}, {}
    for name, kw in (("on", ON), ("climb", {**ON, "climb_sides": True})):
        post = posts[name] = settled_posture(cfg, depth, **kw)
        err[name] = {
            s: float(np.linalg.norm(getattr(post, f"{s}_hand_m") - fig.hand_m(s))) for s in ("left", "right")
        }
    # the stepped sides: the left arm's geodesics run on into the right hand, its hand lands there
    assert err["on"]["left"] > 0.10
    assert np.linalg.norm(posts["on"].left_hand_m - fig.hand_m("right")) < 0.05
    # by the climb the right hand is the right arm's: each hand at its own arm's end
    assert err["climb"]["left"] < 0.035 and err["climb"]["right"] < 0.035


def test_without_path_length_the_switch_changes_nothing(cfg):
    # the paper's weights (upright, no upright step): the sides are the geodesics' own already
    fig = _touching_hands()
    depth = fig.scene().render(cfg)
    a = settled_posture(cfg, depth)
    b = settled_posture(cfg, depth, climb_sides=True)
    for f in ("head_m", "left_hand_m", "right_hand_m"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def test_free_jumps_cost_their_depth_step_alone(cfg):
    # upper arms hidden under the shoulders: each forearm is reached only across a depth jump
    w = Worker(upper_arms=False)
    depth = w.scene().render(cfg)
    per = Perceiver(cfg, dataclasses.replace(PerceptionParams.from_config(cfg), **ON, climb_sides=True))
    p = per.params
    body = per.segmenter(depth)
    px = BodyPixels.of(depth, body, per.cell)
    head = head_top(body, px, per.cell, p)
    pen = geodesics_from_head(depth, body, px, head, 0, per.cell, p)
    free = geodesics_from_head(depth, body, px, head, 0, per.cell, p, free_jumps=True)
    hands = [per.camera.project(w.hand_m(s)[None])[0][0] for s in ("left", "right")]
    for u, v in hands:
        d_pen, d_free = (
            int(pen.dist[int(round(v)), int(round(u))]),
            int(free.dist[int(round(v)), int(round(u))]),
        )
        assert d_free >= 0 and d_pen - d_free == p.jump_penalty_mm
    post = settled_posture(cfg, depth, **ON, climb_sides=True)
    for s in ("left", "right"):
        assert np.linalg.norm(getattr(post, f"{s}_hand_m") - w.hand_m(s)) < 0.05, s
