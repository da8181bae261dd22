"""Fixtures located in the empty cell, taught points, and the calibrated config."""

import dataclasses

import numpy as np
import pytest

from agent.commissioning import (
    CalibrationResult,
    CommissioningError,
    TeachError,
    calibrate_cell,
    calibrate_pose,
    calibrated_config,
    locate_fixtures,
    teach_point,
)
from agent.config import config_from_dict

from .conftest import empty_frames


@pytest.fixture(scope="module")
def fitted(random_cells, cfg):
    out = []
    for i, res in ((0, None), (2, (640, 480))):
        true = random_cells[i]
        cell, frames = empty_frames(true, res)
        out.append((true, cell, calibrate_pose(frames, cell.camera_config, cfg)))
    return out


def test_located_fixtures_are_within_a_centimetre(fitted, cfg):
    located = 0
    for true, _, fit in fitted:
        fx = locate_fixtures(fit, cfg)
        truth = {
            "box": true.box.centre_m,
            "right_claw": true.robot.right_claw_m,
            "left_claw": true.robot.left_claw_m,
        }
        for name, p in fx.points.items():
            assert np.linalg.norm(np.array(p) - truth[name]) < 0.01, (name, p, truth[name])
            located += 1
        assert "gun_rest" in fx.to_teach and "gun_rest" not in fx.points
        assert set(fx.points) | set(fx.to_teach) == {"box", "right_claw", "left_claw", "gun_rest"}
    assert located >= 5  # of 6: each fixture is found in most cells


def test_a_claw_far_from_the_prior_is_left_for_teach(fitted, cfg):
    fit = fitted[0][2]
    r = cfg.robot
    prior = dataclasses.replace(
        cfg, robot=dataclasses.replace(r, right_claw_m=(0.7, -0.5, r.right_claw_m[2]))
    )
    fx = locate_fixtures(fit, prior)
    assert "right_claw" in fx.to_teach and "right_claw" not in fx.points


def test_teach_point_median_and_spread():
    rng = np.random.default_rng(1)
    place = np.array([0.3, 0.45, 1.1])
    samples = place + rng.normal(0, 0.004, (30, 3))
    samples[::7] = np.nan  # frames where the hand was not perceived
    point, spread = teach_point(samples)
    assert np.linalg.norm(point - place) < 0.004 and 0.003 < spread < 0.015
    samples[:10] += 0.2  # a third of the time somewhere else: the median stays, the spread refuses
    with pytest.raises(TeachError, match="hold it still"):
        teach_point(samples)
    point, _ = teach_point(samples, max_spread_m=0.5)
    assert np.linalg.norm(point - place) < 0.01
    with pytest.raises(TeachError, match="perceived in 5 of 30"):
        teach_point(np.vstack([np.full((25, 3), np.nan), np.tile(place, (5, 1))]))
    with pytest.raises(TeachError, match=r"\(n, 3\)"):
        teach_point(np.zeros((10, 2)))


def test_calibrated_config_is_a_new_valid_config(fitted, cfg):
    true, cell, pose = fitted[1]  # 640x480 while the prior's camera is 320x240
    # tipped 8.7 deg towards the robot 2.37 m up, its image stops short of the bench's worker-side
    # edge: calibrate_cell refuses it (tests/commissioning/test_view.py); the config is built anyway
    with pytest.raises(CommissioningError, match="does not see a 1.50 m worker's head"):
        calibrate_cell([cell.empty_frame(i) for i in range(5)], cell.camera_config, cfg)
    res = CalibrationResult(pose, locate_fixtures(pose, cfg), locate_fixtures(pose, cfg).to_teach)
    taught = {
        name: np.array(
            getattr(true.robot, f"{name}_m")
            if "claw" in name
            else (true.box.centre_m if name == "box" else true.gun_rest_m)
        )
        + [0.0, 0.0, 0.02]
        for name in res.to_teach
    }
    with pytest.raises(CommissioningError, match="gun_rest: not located in the empty cell and not taught"):
        calibrated_config(cfg, res.pose, res.fixtures)
    before = cfg.to_dict()
    d = calibrated_config(cfg, res.pose, res.fixtures, taught)
    assert cfg.to_dict() == before  # the prior is not touched
    new = config_from_dict(d)
    assert (new.camera.width, new.camera.height) == (640, 480)
    assert abs(new.camera.position_m[2] - true.camera.position_m[2]) < 0.005
    assert abs(new.camera.yaw_deg - true.camera.yaw_deg) < 0.2
    assert new.gun_rest_m[2] == new.bench.top_height_m  # a taught gun rest lies on the bench
    assert np.linalg.norm(np.array(new.gun_rest_m[:2]) - true.gun_rest_m[:2]) < 1e-3
    lines = res.report_lines()
    assert any(line.startswith("camera height") for line in lines)
    assert any("gun_rest: not located" in line and "teach gun_rest" in line for line in lines)
    kept = calibrated_config(
        cfg, res.pose, res.fixtures, keep_prior=("gun_rest", "box", "right_claw", "left_claw")
    )
    assert kept["gun_rest_m"] == list(cfg.gun_rest_m)
    with pytest.raises(CommissioningError, match="unknown fixture 'claw'"):
        calibrated_config(cfg, res.pose, res.fixtures, {"claw": [0, 0, 1]})
