"""Upper-body segmentation kernel against its numpy reference; depth-image validation."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.config import load_config
from agent.geometry import Camera, bench_plane_depth_mm
from agent.perception.segment import UpperBodySegmenter, check_depth_image, workspace_box_mm


def _segmenter(tilt_deg=0.0, yaw_deg=0.0, min_support=2, size=(64, 48)):
    cfg = load_config()
    cam_cfg = dataclasses.replace(cfg.camera.at_resolution(*size), tilt_deg=tilt_deg, yaw_deg=yaw_deg)
    cam = Camera.from_config(cam_cfg)
    ws = cfg.workspace
    box = workspace_box_mm(cfg.bench.top_height_m, 0.02, ws.max_height_m, ws.x_range_m, ws.y_range_m)
    return UpperBodySegmenter(cam, box, 60, min_support), cam, cfg


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-8, 8),
    st.floats(-30, 30),
    st.integers(0, 8),
    st.integers(0, 2**31 - 1),
    st.floats(0.0, 0.3),
)
def test_kernel_equals_reference(tilt, yaw, support, seed, hole_share):
    seg, cam, cfg = _segmenter(tilt, yaw, support)
    rng = np.random.default_rng(seed)
    bench = bench_plane_depth_mm(cam, cfg.bench.top_height_m)
    depth = bench - rng.choice([0, 5, 30, 300, 600], size=bench.shape) + rng.normal(0, 10, bench.shape)
    depth = np.clip(depth, 0, 65535).astype(np.uint16)
    depth[rng.random(depth.shape) < hole_share] = 0
    got, ref = seg(depth), seg.reference(depth)
    for name in ("mask", "x_mm", "y_mm", "h_mm", "index"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)
    assert got.n_pixels == ref.n_pixels == int(got.mask.sum())


def test_bench_and_floor_are_not_upper_body_and_a_box_above_is():
    seg, cam, cfg = _segmenter(min_support=2)
    depth = np.round(bench_plane_depth_mm(cam, cfg.bench.top_height_m)).astype(np.uint16)
    assert seg(depth).n_pixels == 0
    depth[20:30, 20:30] -= 400  # 0.4 m above the bench
    body = seg(depth)
    assert body.mask[20:30, 20:30].all() and body.n_pixels == 100
    assert np.all(np.abs(body.h_mm[20:30, 20:30] - 1320) <= 2)


def test_flying_pixels_and_speckle_are_dropped():
    seg, cam, cfg = _segmenter(min_support=2)
    depth = np.round(bench_plane_depth_mm(cam, cfg.bench.top_height_m)).astype(np.uint16)
    depth[10, 10] -= 500  # one isolated speckle
    depth[30:40, 30:40] -= 500  # an object ...
    # ... with an edge of in-between readings, scattered as flying pixels are: 100+ mm from both
    # sides and from each other
    depth[30:40, 40] -= np.array([150, 350] * 5, np.uint16)
    body = seg(depth)
    assert not body.mask[10, 10]
    assert body.mask[30:40, 30:40].all()
    assert not body.mask[31:39, 40].any()


@pytest.mark.parametrize(
    "depth, match",
    [
        (np.zeros((48, 64), np.float32), "dtype must be uint16"),
        (np.zeros((48, 64), np.int32), "dtype must be uint16"),
        (np.zeros((48, 64, 1), np.uint16), "must be 2-D"),
        (np.zeros((64, 48), np.uint16), "does not match"),
        ([[0]], "must be a numpy array"),
    ],
)
def test_check_depth_image(depth, match):
    with pytest.raises(ValueError, match=match):
        check_depth_image(depth, (48, 64))


def test_segmenter_validates_its_box():
    _, cam, _ = _segmenter()
    with pytest.raises(ValueError, match="box_mm"):
        UpperBodySegmenter(cam, [0, 1, 0, 1, 5, 1], 60, 2)
    with pytest.raises(ValueError, match="min_support"):
        UpperBodySegmenter(cam, [0, 1, 0, 1, 0, 1], 60, 9)
