"""Arm-side propagation along the shortest-path tree against a plain-Python walk."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.perception.geodesic import geodesic_field
from agent.perception.tree_kernels import LEFT, RIGHT, UNDECIDED, propagate_sides


def _reference(order, parent, x, y, h, level, r2, ox, oy, ax, ay, dead):
    side = {}
    for node in order:
        p = parent[node]
        s = side[p] if p >= 0 else UNDECIDED
        far = (x[node] - ox) ** 2 + (y[node] - oy) ** 2 > r2
        if s == UNDECIDED and (h[node] < level or far):
            lat = (x[node] - ox) * ax + (y[node] - oy) * ay
            s = LEFT if lat < -dead else RIGHT if lat > dead else UNDECIDED
        side[node] = s
    return side


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(-np.pi, np.pi), st.floats(0, 30), st.floats(0, 1e5))
def test_equals_reference_walk(seed, angle, dead, r2):
    rng = np.random.default_rng(seed)
    h_img, w_img = 14, 17
    depth = rng.integers(1000, 1100, (h_img, w_img)).astype(np.uint16)
    mask = rng.random((h_img, w_img)) > 0.15
    mask[7, 8] = True
    f = geodesic_field(depth, mask, (8, 7), 40, 3)
    v, u = np.mgrid[0:h_img, 0:w_img]
    x = (u * 10).astype(np.int32).ravel()
    y = (v * 10).astype(np.int32).ravel()
    hh = (2000 - depth.astype(np.int32)).ravel()
    ax, ay = np.cos(angle), np.sin(angle)
    side = np.zeros(h_img * w_img, np.int8)
    propagate_sides(f.order, f.parent.ravel(), x, y, hh, 950.0, r2, 80.0, 70.0, ax, ay, dead, side)
    ref = _reference(f.order, f.parent.ravel(), x, y, hh, 950.0, r2, 80.0, 70.0, ax, ay, dead)
    assert {int(k): int(side[k]) for k in f.order} == ref


def test_a_path_keeps_the_side_it_left_the_torso_by():
    # a U-shaped corridor: the path leaves the head on the right and comes back across the midline
    mask = np.zeros((5, 21), bool)
    mask[0, 10:21] = True
    mask[:, 20] = True
    mask[4, 0:21] = True
    depth = np.full(mask.shape, 1000, np.uint16)
    f = geodesic_field(depth, mask, (10, 0), 10, 1)
    x = np.tile((np.arange(21) - 10) * 10, 5).astype(np.int32)
    y = np.zeros(105, np.int32)
    h = np.full(105, 900, np.int32)
    side = np.zeros(105, np.int8)
    propagate_sides(f.order, f.parent.ravel(), x, y, h, 950.0, 1e12, 0.0, 0.0, 1.0, 0.0, 25.0, side)
    side = side.reshape(5, 21)
    assert side[0, 10] == UNDECIDED and side[0, 13] == RIGHT
    assert np.all(side[4, :] == RIGHT)  # even where x < 0: it came down the right arm
