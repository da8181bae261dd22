"""Camera pose from the empty cell on randomised virtual cells, and the refusals."""

import dataclasses

import numpy as np
import pytest

from agent.commissioning import CommissioningError, calibrate_pose
from agent.errors import InputError

from .conftest import empty_frames


def _errors(fit, cell, true_cfg):
    c, t = fit.camera, cell.camera_config
    return {
        "position": np.abs(np.array(c.position_m) - np.array(t.position_m)),
        "angles": np.abs([c.tilt_deg - t.tilt_deg, c.roll_deg - t.roll_deg, c.yaw_deg - t.yaw_deg]),
        "bench": abs(fit.bench_top_m - true_cfg.bench.top_height_m),
    }


@pytest.mark.parametrize("i, resolution", [(0, None), (1, (640, 480)), (3, None)])
def test_full_pose_of_random_cells(random_cells, cfg, i, resolution):
    true = random_cells[i]
    cell, frames = empty_frames(true, resolution)
    fit = calibrate_pose(frames, cell.camera_config, cfg)
    e = _errors(fit, cell, true)
    assert e["position"].max() < 0.005, e
    assert e["angles"].max() < 0.2, e
    assert e["bench"] < 0.005, e
    # the recording's own camera model is kept: its resolution and intrinsics
    assert (fit.camera.width, fit.camera.fx) == (cell.camera_config.width, cell.camera_config.fx)


def test_a_high_camera_fits_the_bench_not_the_robot_arms(cfg):
    true = cfg.with_camera(dataclasses.replace(cfg.camera, position_m=(0.0, 0.2, 3.1)))
    cell, frames = empty_frames(true)
    fit = calibrate_pose(frames, cell.camera_config, cfg)
    assert abs(fit.camera.tilt_deg) < 0.2 and abs(fit.camera.position_m[2] - 3.1) < 0.005


def test_yaw_is_not_taken_from_the_prior(cfg):
    true = cfg.with_camera(dataclasses.replace(cfg.camera, yaw_deg=14.0, roll_deg=-6.0))
    cell, frames = empty_frames(true, seed=4)
    fit = calibrate_pose(frames, cell.camera_config, cfg)  # prior: yaw 0, roll 0
    assert abs(fit.camera.yaw_deg - 14.0) < 0.2 and abs(fit.camera.roll_deg + 6.0) < 0.2


def _one_line(exc):
    msg = str(exc.value)
    assert "\n" not in msg and msg
    assert isinstance(exc.value, InputError)
    return msg


def test_refusals_say_what_is_missing(cfg):
    cam = cfg.camera
    with pytest.raises(CommissioningError) as exc:
        calibrate_pose([np.zeros((240, 320), np.uint16)], cam, cfg)
    assert "valid depth pixels" in _one_line(exc)
    floor_only = np.full((240, 320), 2800, np.uint16)
    with pytest.raises(CommissioningError) as exc:
        calibrate_pose([floor_only], cam, cfg)
    assert "one horizontal plane" in _one_line(exc)
    with pytest.raises(CommissioningError) as exc:
        calibrate_pose([np.zeros((480, 640), np.uint16)], cam, cfg)
    assert "does not match the recording's camera" in _one_line(exc)
    with pytest.raises(CommissioningError) as exc:
        calibrate_pose([np.zeros((240, 320), np.float32)], cam, cfg)
    assert "frames[0]" in _one_line(exc)


def test_two_planes_at_similar_depth_are_refused(cfg):
    d = np.full((240, 320), 2800, np.uint16)
    d[:, 160:] = 2650  # a step of 15 cm: not a bench above a floor
    with pytest.raises(CommissioningError) as exc:
        calibrate_pose([d], cfg.camera, cfg)
    assert "similar depth" in _one_line(exc)


def test_a_bench_without_edges_in_view_is_refused(cfg):
    # a bench top filling the whole image and a floor nowhere next to it
    d = np.full((240, 320), 1880, np.uint16)
    d[:40] = 2800  # floor beyond the robot-side edge only
    with pytest.raises(CommissioningError) as exc:
        calibrate_pose([d], cfg.camera, cfg)
    assert "edge" in _one_line(exc)
