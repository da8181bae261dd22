"""Perceiver on virtual-cell sessions (statistics over whole sessions), on constructed depth
scenes of named postures (tests/perception/scenes.py), on frames without a worker and on
malformed input."""

import dataclasses
import math

import numpy as np
import pytest

from agent.config import load_config
from agent.geometry import Camera
from agent.perception import Perceiver, PerceptionParams
from agent.records import DepthFrame, Posture

from .scenes import UPRIGHT, Scene, Worker, bent_over_the_box, right_arm_crossing_under_the_head

#: A hand point is the centroid of the arm's farthest pixels: the fingers' half of the hand.
HAND_TOL_M = 0.04

#: the frames' stride: the tracker still sees every 4th frame (0.27 s apart at 15 fps)
STRIDE = 4


@pytest.fixture(scope="module")
def cfg():
    # the evaluated setting (docs/perception.md, "What was evaluated and kept"), pinned here so the
    # tests do not follow whatever models/cell.yaml says about these two keys today
    base = load_config()
    return dataclasses.replace(
        base,
        workspace=dataclasses.replace(base.workspace, min_height_above_bench_m=0.015),
        perception=dataclasses.replace(base.perception, step_weight_mm_per_px=0),
    )


@pytest.fixture(scope="module")
def params(cfg):
    return PerceptionParams.from_config(cfg)


def _xy_err(a, b) -> float:
    return float(np.hypot(*(np.asarray(a)[:2] - np.asarray(b)[:2])))


def _with(params, **changes):
    return dataclasses.replace(params, **changes)


@pytest.fixture(scope="module")
def session(cfg):
    from agent.sim import VirtualCell, workcell7

    cell = VirtualCell(cfg, workcell7().workers()[0], n_cycles=1, seed=workcell7().session_seed(0))
    items = [cell.item(k) for k in range(0, len(cell), STRIDE)]
    return cell, items


def _run(p: Perceiver, items):
    return [p.process(it.frame) for it in items]


def test_head_torso_and_hands_on_the_virtual_cell(cfg, session):
    _, items = session
    postures = _run(Perceiver(cfg), items)
    truth = [it.truth for it in items]
    head = np.array(
        [np.linalg.norm(p.head_m - t.points_m[0]) for p, t in zip(postures, truth) if t.visible[0]]
    )
    assert np.all(np.isfinite(head)) and np.median(head) < 0.015
    angle = np.array([abs(p.torso_angle_rad - t.torso_angle_rad) for p, t in zip(postures, truth)])
    assert np.nanmedian(angle) < 0.05 and np.mean(np.isfinite(angle)) > 0.95
    # this worker's right hand rests next to the screwgun, which joins its blob (docs/perception.md,
    # "Known limits"): a looser bound for it
    for k, attr, bound in ((1, "left_hand_m", 0.05), (2, "right_hand_m", 0.15)):
        err = np.array(
            [
                np.linalg.norm(getattr(p, attr) - t.points_m[k])
                for p, t in zip(postures, truth)
                if t.visible[k]
            ]
        )
        assert np.mean(np.isfinite(err)) > 0.95  # found where visible
        assert np.nanmedian(err) < bound
    for p in postures:
        assert p.present and p.head_found
        assert p.left_found == bool(np.all(np.isfinite(p.left_hand_m)))
        assert p.right_found == bool(np.all(np.isfinite(p.right_hand_m)))
        assert p.confidence.shape == (3,) and np.all((p.confidence >= 0) & (p.confidence <= 1))
        if p.hands_merged:
            assert p.left_found and p.right_found


def test_left_and_right_do_not_swap(cfg, session):
    _, items = session
    n_swaps = n_scored = 0
    for p, it in zip(_run(Perceiver(cfg), items), items):
        t = it.truth
        if not (t.visible[1] and t.visible[2] and p.left_found and p.right_found):
            continue
        if np.linalg.norm(t.points_m[1] - t.points_m[2]) < 0.15:
            continue
        n_scored += 1
        straight = np.linalg.norm(p.left_hand_m - t.points_m[1]) + np.linalg.norm(
            p.right_hand_m - t.points_m[2]
        )
        crossed = np.linalg.norm(p.left_hand_m - t.points_m[2]) + np.linalg.norm(
            p.right_hand_m - t.points_m[1]
        )
        n_swaps += crossed < straight
    assert n_scored > 20 and n_swaps <= 0.05 * n_scored


def test_same_frames_same_postures_after_reset(cfg, session):
    _, items = session
    p = Perceiver(cfg)
    a = _run(p, items[:10])
    p.reset()
    b = _run(p, items[:10])
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.left_hand_m, y.left_hand_m)
        np.testing.assert_array_equal(x.head_m, y.head_m)


def _assert_absent(p: Posture):
    assert isinstance(p, Posture)
    assert not p.present and not p.head_found and not p.left_found and not p.right_found
    assert np.all(np.isnan(p.head_m)) and np.all(np.isnan(p.left_hand_m)) and math.isnan(p.torso_angle_rad)


def test_empty_cell_and_all_zero_frame_are_absent(cfg, session):
    cell, _ = session
    p = Perceiver(cfg)
    _assert_absent(p.process(DepthFrame(0, 0.0, cell.empty_frame(0))))
    _assert_absent(p.process(DepthFrame(1, 0.1, np.zeros((240, 320), np.uint16))))


@pytest.mark.parametrize("seed", range(4))
def test_pure_noise_never_raises_and_finds_no_worker(cfg, seed):
    rng = np.random.default_rng(seed)
    p = Perceiver(cfg)
    for k, depth in enumerate(
        [
            rng.integers(0, 65536, (240, 320)).astype(np.uint16),
            rng.integers(500, 3000, (240, 320)).astype(np.uint16),
            (rng.random((240, 320)) < 0.5).astype(np.uint16) * 1500,
        ]
    ):
        post = p.process(DepthFrame(k, 0.1 * k, depth))
        assert not post.present


def test_worker_leaving_the_view(cfg):
    worker = Worker()
    full = worker.scene().render(cfg)
    cam = Camera.from_config(cfg.camera)
    (_, v_head), _ = cam.project(worker.head_top_m)
    p = Perceiver(cfg)
    empty = Scene().render(cfg)
    # the worker walks out through the bottom of the image (away from the bench), row by row
    for k, keep_rows in enumerate(range(240, 0, -20)):
        depth = empty.copy()
        depth[:keep_rows] = full[:keep_rows]
        post = p.process(DepthFrame(k, 0.1 * k, depth))
        if keep_rows < v_head - 30:  # the whole head is out of view: arms alone are no worker
            _assert_absent(post)
        elif keep_rows >= 240:
            assert post.present and post.head_found
            assert np.linalg.norm(post.head_m - worker.head_top_m) < 0.015


def test_robot_arm_reaching_into_the_workspace_is_not_a_worker(cfg, session):
    cell, _ = session
    cam = Camera.from_config(cfg.camera)
    depth = cell.empty_frame(1).copy()
    # a robot forearm (10 cm wide, 1.35 m high) reaching from beyond the bench to y = 0.15
    pts_y = np.linspace(0.15, 0.75, 40)
    for y in pts_y:
        for x in np.linspace(0.10, 0.20, 8):
            (u, v), _ = cam.project(np.array([x, y, 1.35]))
            depth[int(v) - 1 : int(v) + 2, int(u) - 1 : int(u) + 2] = int(
                round((cam.position[2] - 1.35) * 1000)
            )
    post = Perceiver(cfg).process(DepthFrame(0, 0.0, depth))
    _assert_absent(post)


@pytest.mark.parametrize(
    "worker",
    [Worker(), Worker(x=0.1, left_hand=(-0.1, 0.25), right_hand=(0.35, 0.12))],
    ids=["resting", "off_centre"],
)
def test_frames_at_640x480(cfg, worker):
    wide = cfg.with_camera(cfg.camera.at_resolution(640, 480))
    post = Perceiver(wide).process(DepthFrame(0, 0.0, worker.scene().render(wide)))
    assert post.present and post.head_found
    assert np.linalg.norm(post.head_m - worker.head_top_m) < 0.02
    assert _xy_err(post.left_hand_m, worker.hand_m("left")) < HAND_TOL_M
    assert _xy_err(post.right_hand_m, worker.hand_m("right")) < HAND_TOL_M


@pytest.mark.parametrize(
    "frame, match",
    [
        (DepthFrame(0, 0.0, np.zeros((240, 320), np.float32)), "depth_mm: dtype must be uint16"),
        (DepthFrame(0, 0.0, np.full((240, 320), np.nan)), "depth_mm: dtype must be uint16"),
        (DepthFrame(0, 0.0, np.zeros((480, 640), np.uint16)), "does not match"),
        (DepthFrame(0, 0.0, np.zeros((240, 320, 1), np.uint16)), "must be 2-D"),
        (DepthFrame(0, 0.0, np.zeros(320, np.uint16)), "must be 2-D"),
        (DepthFrame(0, math.nan, np.zeros((240, 320), np.uint16)), "frame.t"),
        (np.zeros((240, 320), np.uint16), "must be an agent.records.DepthFrame"),
    ],
)
def test_malformed_frames_raise_before_any_kernel(cfg, monkeypatch, frame, match):
    import agent.perception.segment as seg

    def boom(*a, **k):
        raise AssertionError("a kernel ran before validation")

    monkeypatch.setattr(seg, "upper_body", boom)
    with pytest.raises(ValueError, match=match):
        Perceiver(cfg).process(frame)


def test_perceiver_takes_only_perception_params(cfg):
    with pytest.raises(ValueError, match="params: must be a PerceptionParams, got dict"):
        Perceiver(cfg, {"hand_strategy": "paper"})


def test_bent_over_is_judged_against_the_workers_own_upright_head_height():
    from agent.perception.head import UprightHeight, is_bent_over

    p = PerceptionParams()
    upright = np.full(p.head_ref_min_frames, 1.62)
    # no reference yet: never bent over, however low the head
    assert not is_bent_over(upright[:-1], 1.0, p)
    assert not is_bent_over(upright, 1.62 - p.bent_head_drop_m + 0.005, p)
    assert is_bent_over(upright, 1.62 - p.bent_head_drop_m - 0.005, p)
    # a taller worker's head at the same height is bent over; a shorter one's is upright
    assert is_bent_over(np.full(50, 1.80), 1.60, p)
    assert not is_bent_over(np.full(50, 1.62), 1.60, p)
    # the reference is a high percentile: a history with a minority of bent frames keeps it
    hist = np.concatenate([np.full(40, 1.62), np.full(20, 1.40)])
    assert is_bent_over(hist, 1.50, p)
    # the ring buffer keeps only the last head_ref_window_frames heights, and reset forgets them
    ring = UprightHeight(dataclasses.replace(p, head_ref_window_frames=40, head_ref_min_frames=30))
    for _ in range(100):
        ring.add(1.80)
    for _ in range(40):
        ring.add(1.62)
    assert not ring.is_bent_over(1.60)  # the 1.80 m heights are out of the window
    assert ring.is_bent_over(1.55)
    ring.reset()
    assert not ring.is_bent_over(1.0)


def _bending_over(fps: float = 15.0):
    """(t, figure) of a worker standing upright long enough to give his upright head height, then
    bending over the parts box in 10 frames, and staying there."""
    bent = bent_over_the_box()
    n_up = PerceptionParams().head_ref_min_frames + 2
    figures = [UPRIGHT] * n_up + [UPRIGHT.towards(bent, s) for s in np.linspace(0.1, 1.0, 10)] + [bent] * 3
    return [(k / fps, f) for k, f in enumerate(figures)], n_up


def test_bent_over_the_box_the_hand_is_found_at_the_end_of_the_arm(cfg):
    # bent over with the arms stretched out level with the shoulders: with |d depth| weights
    # alone the arms are one plateau and the hand point slides up the arm
    frames, n_up = _bending_over()
    rendered = {}
    step = Perceiver(cfg, keep_debug=True)
    flat = Perceiver(
        cfg,
        _with(PerceptionParams.from_config(cfg), bent_over_step=False, upright_step=False, hand_band=False),
    )
    for k, (t, fig) in enumerate(frames):
        depth = rendered.setdefault(id(fig), fig.scene().render(cfg))
        post, old = step.process(DepthFrame(k, t, depth)), flat.process(DepthFrame(k, t, depth))
        assert post.left_found and post.right_found
        if k < n_up:
            assert not step.debug.bent_over  # upright: the step is not used
        if fig.head_top[2] < UPRIGHT.head_top[2] - 0.1:
            assert step.debug.bent_over
        # on the hand (10 cm long) all the way; at the fingers' half once still
        tol = 0.05 if fig is frames[-1][1] else 0.06
        for side in ("left", "right"):
            assert np.linalg.norm(getattr(post, f"{side}_hand_m") - fig.hand_m(side)) < tol, (k, side)
    # bent over and still: the flat weights leave the left hand point up the arm
    assert np.linalg.norm(old.left_hand_m - fig.hand_m("left")) > 0.09


def test_shorter_arm_is_the_hand_much_nearer_the_head():
    from agent.perception.plausibility import shorter_arm
    from agent.perception.tree_kernels import LEFT, RIGHT

    assert shorter_arm(400.0, 600.0, 0.75) == LEFT
    assert shorter_arm(600.0, 400.0, 0.75) == RIGHT
    # arms about as long (one hand resting, the other at a claw): neither is dropped
    assert shorter_arm(460.0, 600.0, 0.75) == 0
    assert shorter_arm(600.0, 451.0, 0.75) == 0
    assert shorter_arm(0.0, 0.0, 0.75) == 0


def test_a_right_arm_crossing_under_the_head_gives_no_invented_hand(cfg):
    # the right forearm is reached from the head's edge and taken for the left arm: without the
    # rule the right arm's "farthest" pixels are its start, and its hand is invented there
    fig = right_arm_crossing_under_the_head()
    depth = fig.scene().render(cfg)
    p = Perceiver(cfg, keep_debug=True)
    post = p.process(DepthFrame(0, 0.0, depth))
    anyway = Perceiver(cfg, _with(PerceptionParams.from_config(cfg), short_arm_rule=False))
    old = anyway.process(DepthFrame(0, 0.0, depth))
    # the left hand, at the arm's end, is found and is not the one dropped
    assert post.left_found and np.linalg.norm(post.left_hand_m - fig.hand_m("left")) < 0.05
    assert p.debug.short_arm == 2
    assert not post.right_found and np.all(np.isnan(post.right_hand_m))
    assert old.right_found and np.linalg.norm(old.right_hand_m - fig.hand_m("right")) > 0.3
    # where the invented hand was: on the right shoulder
    assert np.linalg.norm(old.right_hand_m[:2] - np.array(fig.right.shoulder[:2])) < 0.1


def test_the_short_arm_rule_keeps_both_hands_of_an_upright_worker(cfg):
    # one hand resting near the body, the other reaching far forward: unequal, not invented
    worker = Worker(left_hand=(-0.30, 0.30), right_hand=(0.15, 0.05))
    p = Perceiver(cfg, keep_debug=True)
    post = p.process(DepthFrame(0, 0.0, worker.scene().render(cfg)))
    assert p.debug.short_arm == 0 and post.left_found and post.right_found


@pytest.mark.parametrize(
    "figure",
    [
        Worker(),
        Worker(left_hand=(-0.30, 0.30), right_hand=(0.15, 0.05)),
        Worker(turn_rad=0.3),
        bent_over_the_box(),
    ],
    ids=["resting", "left_forward", "turned", "bent_over"],
)
def test_paper_strategy_runs_and_finds_heads(cfg, params, figure):
    paper = Perceiver(cfg, _with(params, hand_strategy="paper", step_weight_mm_per_px=0))
    post = paper.process(DepthFrame(0, 0.0, figure.scene().render(cfg)))
    assert post.present and post.head_found
    assert np.linalg.norm(post.head_m - figure.head_top_m) < 0.03
