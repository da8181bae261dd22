"""The perceiver on bodies and cameras unlike workcell-7's: the body's lengths follow the worker's
upright head height, camera quantities come from the camera model, and the hand-core opening
keeps a hand the image border cuts (constructed scenes, tests/perception/scenes.py)."""

import dataclasses

import numpy as np
import pytest

from agent.config import load_config
from agent.geometry import Camera
from agent.perception import Perceiver, PerceptionParams
from agent.perception.scene import in_plane_step_mm_per_px, pixel_footprint_mm
from agent.records import DepthFrame
from agent.sim.cells import moved_camera
from agent.sim.scenarios import camera_at_height

from .scenes import Capsule, Scene, Worker

HAND_TOL_M = 0.04
FPS = 15.0


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def _hands_after_upright(cfg, worker: Worker, params=None, n=None):
    """The last posture of ``n`` frames of ``worker`` standing still (enough for his upright
    height), and the perceiver."""
    return _hands_after_upright_in(cfg, worker.scene(), params, n)


def _hands_after_upright_in(cfg, scene, params=None, n=None):
    """As :func:`_hands_after_upright`, for a scene built around a worker."""
    p = Perceiver(cfg, params, keep_debug=True)
    depth = scene.render(cfg)
    n = n or (p.params.head_ref_min_frames + 2)
    for k in range(n):
        post = p.process(DepthFrame(k, k / FPS, depth))
    return post, p


def _hand_err(post, worker, side):
    return float(np.linalg.norm(getattr(post, f"{side}_hand_m") - worker.hand_m(side)))


def test_the_body_scale_follows_the_upright_head_height(cfg):
    p = PerceptionParams.from_config(cfg)
    assert p.body_scale_of(p.reference_head_height_m) == 1.0
    assert p.body_scale_of(1.2 * p.reference_head_height_m) == pytest.approx(1.2)
    assert p.body_scale_of(5.0) == p.body_scale_max and p.body_scale_of(0.5) == p.body_scale_min
    assert dataclasses.replace(p, body_scale=False).body_scale_of(2.0) == 1.0
    s = p.scaled(1.2)
    assert s.head_to_shoulder_drop_m == pytest.approx(1.2 * p.head_to_shoulder_drop_m)
    assert s.max_jump_mm == round(1.2 * p.max_jump_mm)
    # the step from a resting hand up to its wrist grows with the forearm's thickness
    assert s.hand_core_edge_mm == pytest.approx(1.2 * p.hand_core_edge_mm)
    assert s.hand_core_radius_m == p.hand_core_radius_m  # set by the parts, not the body
    with pytest.raises(ValueError, match=r"perception.body_scale_max: must be within \[1, inf\]"):
        dataclasses.replace(p, body_scale_max=0.9)


@pytest.mark.parametrize("scale", [0.88, 1.2])
def test_a_short_and_a_tall_worker_have_their_hands_found(cfg, scale):
    # head tops 1.43 m and 1.94 m (statures about 1.50 and 2.00 m), the body's lengths and
    # widths in proportion, hands on the bench
    worker = Worker(height_m=1.62 * scale, scale=scale)
    post, p = _hands_after_upright(cfg, worker)
    # his upright head-top height over the reference: the lengths grow or shrink with him
    assert p.debug.body_scale == pytest.approx(post.head_m[2] / p.params.reference_head_height_m, abs=0.01)
    assert abs(p.debug.body_scale - 1.0) > 0.08 and (p.debug.body_scale - 1.0) * (scale - 1.0) > 0
    assert post.left_found and post.right_found
    for side in ("left", "right"):
        assert _hand_err(post, worker, side) < HAND_TOL_M, side
    # the shoulder band at his own drop below the head top finds his shoulders, level, either
    # side of his head
    assert np.all(np.isfinite(post.shoulders_m))
    assert abs(post.shoulders_m[:, 0].sum()) < 0.02 and np.ptp(post.shoulders_m[:, 1]) < 0.02
    assert post.shoulders_m[1, 0] - post.shoulders_m[0, 0] > 2 * 0.17 * scale


def test_a_close_camera_finds_the_hands_and_weighs_steps_by_its_footprint(cfg):
    close = camera_at_height(cfg, 2.3)
    cam, far_cam = Camera.from_config(close.camera), Camera.from_config(cfg.camera)
    p = PerceptionParams.from_config(cfg)
    # a pixel's footprint is proportional to the distance: the step follows the camera
    assert pixel_footprint_mm(cam, 1.0) / pixel_footprint_mm(far_cam, 1.0) == pytest.approx(1.3 / 1.8)
    assert in_plane_step_mm_per_px(cam, 0.92, p) < in_plane_step_mm_per_px(far_cam, 0.92, p)
    c640 = cfg.camera.at_resolution(640, 480)
    assert in_plane_step_mm_per_px(Camera.from_config(c640), 0.92, p) == pytest.approx(
        in_plane_step_mm_per_px(far_cam, 0.92, p) / 2, abs=1
    )
    worker = Worker()
    post, _ = _hands_after_upright(close, worker)
    assert post.left_found and post.right_found
    for side in ("left", "right"):
        assert _hand_err(post, worker, side) < HAND_TOL_M, side


def _border_x_m(cfg, y_m: float, z_m: float) -> float:
    """The cell x (m) where the image's right or left border (whichever is nearer +x) crosses
    the line (y_m, z_m)."""
    cam = Camera.from_config(cfg.camera)
    xs = np.linspace(0.0, 1.5, 3001)
    uv, _ = cam.project(np.stack([xs, np.full_like(xs, y_m), np.full_like(xs, z_m)], 1))
    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= cam.width - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= cam.height - 1)
    return float(xs[np.flatnonzero(inside)[-1]])


def test_a_hand_cut_by_the_image_border_keeps_its_core(cfg):
    # the camera 0.3 m to the worker's left: his right hand, reaching out, lies half beyond the
    # image's right border (the head and shoulders are in view)
    shifted = moved_camera(cfg, (-0.3, 0.0, 0.0))
    hand_y = 0.16
    edge = _border_x_m(shifted, hand_y, 0.96)
    worker = Worker(x=0.3, right_hand=(edge, hand_y), left_hand=(0.08, hand_y))
    cam = Camera.from_config(shifted.camera)
    uv, _ = cam.project(worker.hand_m("right")[None])
    assert abs(cam.width - 1 - uv[0, 0]) < 2  # the hand's centre is on the border
    post, p = _hands_after_upright(shifted, worker)
    assert post.right_found
    # the hand point is the centroid of its visible half: beside the centre, on the hand
    err = _hand_err(post, worker, "right")
    assert err < HAND_TOL_M
    assert np.any(p.debug.hand_blob["right"] % cam.width >= cam.width - 2)  # the blob reaches the border
    # with the border an edge of the body the cut hand loses its core: the forearm is taken
    off = dataclasses.replace(PerceptionParams.from_config(shifted), hand_core_border_inside=False)
    post_off, _ = _hands_after_upright(shifted, worker, off)
    assert not post_off.right_found or _hand_err(post_off, worker, "right") > 0.1


def test_a_tall_workers_hand_under_his_forearm_keeps_its_core(cfg):
    # a 1.94 m head top (scale 1.2): each forearm comes down over the back of its resting hand,
    # its underside a step above the hand's top that is larger than the reference worker's
    # step edge and smaller than his own
    scale = 1.2
    worker = Worker(height_m=1.62 * scale, scale=scale)
    top = worker.bench_top_m
    forearms = [
        Capsule((hx + sx * 0.03, hy - 0.12, top + 0.135), (hx, hy - 0.04, top + 0.105), 0.045 * scale)
        for sx, (hx, hy) in ((-1.0, worker.left_hand), (1.0, worker.right_hand))
    ]
    scene = Scene(worker.parts() + forearms)
    post, p = _hands_after_upright_in(cfg, scene)
    for side in ("left", "right"):
        assert _hand_err(post, worker, side) < HAND_TOL_M, side
    # with the reference worker's step edge, his hands lose their core and the forearms are taken
    fixed = dataclasses.replace(p.params, hand_core_edge_mm=p.params.hand_core_edge_mm / p.debug.body_scale)
    post, _ = _hands_after_upright_in(cfg, scene, fixed)
    for side in ("left", "right"):
        assert _hand_err(post, worker, side) > 2 * HAND_TOL_M, side
