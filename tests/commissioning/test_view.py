"""The camera must see where a worker's head will be: judged with rendered workers' true heads."""

import numpy as np
import pytest

from agent.commissioning import CommissioningError, calibrate_cell
from agent.commissioning.view import STATURES_M, head_zone_m, in_view, tallest_worker_in_view
from agent.perception import Perceiver
from agent.sim import VirtualCell
from agent.sim.cells import moved_camera
from agent.sim.workers import make_workers, scaled_to_stature

from .conftest import empty_frames


def _tilted_away(cfg):
    """A camera 2.34 m high, 2 cm further over the bench, tipped 9.5 deg towards the robot, 5 deg
    to the side and turned 12 deg: the image stops short of the bench's worker-side edge."""
    return moved_camera(
        cfg, shift_m=(0.0, 0.02, 2.34 - cfg.camera.position_m[2]), tilt_deg=9.5, roll_deg=5.0, yaw_deg=-12.0
    )


def _hands_found(scene, stature_m, n_frames=120):
    """Share of a rendered worker's visible hands that perception, given the scene's true
    geometry as its config, finds within 10 cm of the truth (every frame of the first seconds)."""
    worker = scaled_to_stature(make_workers(1, seed=4242)[0], stature_m)
    cell = VirtualCell(scene, worker, n_cycles=1, seed=4243)
    perceiver = Perceiver(scene)
    found, seen = 0, 0
    for k in range(n_frames):
        item = cell.item(k)
        posture = perceiver.process(item.frame)
        for j, est in ((1, posture.left_hand_m), (2, posture.right_hand_m)):
            if item.truth.visible[j]:
                seen += 1
                found += bool(np.linalg.norm(est - item.truth.points_m[j]) < 0.10)
    return found / max(1, seen)


def test_the_default_cell_serves_every_stature_and_perception_finds_the_hands(cfg):
    assert tallest_worker_in_view(cfg.camera, cfg.bench.x_range_m, cfg.bench.y_range_m[0]) == STATURES_M[1]
    assert _hands_found(cfg, 1.70) > 0.9


def test_a_camera_tipped_away_from_the_worker_is_refused_and_truly_misses_heads(cfg):
    scene = _tilted_away(cfg)
    assert tallest_worker_in_view(scene.camera, scene.bench.x_range_m, scene.bench.y_range_m[0]) is None
    # the scene's truth, not the check: with its true geometry perception still loses the hands
    assert _hands_found(scene, 1.70) < 0.6
    cell, frames = empty_frames(scene)
    with pytest.raises(CommissioningError, match="does not see a 1.50 m worker's head") as err:
        calibrate_cell(frames, cell.camera_config, cfg)
    assert "\n" not in str(err.value)


def test_a_low_camera_serves_only_the_workers_whose_heads_stay_beyond_its_minimum_range(cfg):
    low = moved_camera(cfg, shift_m=(0.0, 0.0, 2.40 - cfg.camera.position_m[2]))
    tallest = tallest_worker_in_view(low.camera, low.bench.x_range_m, low.bench.y_range_m[0])
    assert tallest is not None and STATURES_M[0] < tallest < STATURES_M[1]
    zone = head_zone_m(STATURES_M[1], low.bench.x_range_m, low.bench.y_range_m[0])
    assert not in_view(low.camera, zone).all()
    cell, frames = empty_frames(low)
    res = calibrate_cell(frames, cell.camera_config, cfg)
    assert res.tallest_worker_m == pytest.approx(tallest, abs=0.02)
    line = next(x for x in res.report_lines() if "tall in view" in x)
    assert "a taller worker's head leaves the image" in line


def test_the_head_zone_is_where_the_bench_edge_is(cfg):
    zone = head_zone_m(1.80, (-0.8, 0.8), 0.0)
    assert zone.shape == (6, 3)
    assert np.allclose(zone[:, 2], 1.80)
    assert zone[:, 1].min() == 0.0 and zone[:, 1].max() > 0.0
    assert np.isclose(zone[:, 0].mean(), 0.0)
