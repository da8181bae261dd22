"""The realism additions change the depth only where they should, are seeded, and are off by default."""

import dataclasses
import hashlib

import numpy as np
import pytest

from agent.errors import InputError
from agent.sim import VirtualCell
from agent.sim.body import PART_IDS
from agent.sim.realism import HOSE_RADIUS_M, Realism, RealismError
from agent.sim.scene import FOREARM_RADIUS_M, UPPER_ARM_RADIUS_M
from agent.sim.sensor_realism import FLICKER_REF_M, FLICKER_SIGMA_M, MULTIPATH_M

ARM_IDS = [PART_IDS[f"{s}_{p}"] for s in ("left", "right") for p in ("upper_arm", "forearm")]


def _digest(cell, frames):
    h = hashlib.sha256()
    for k in frames:
        it = cell.item(k)
        h.update(it.frame.depth_mm.tobytes())
        h.update(it.truth.points_m.tobytes())
    return h.hexdigest()


def _cell(cfg, worker, realism=None, seed=11, n_cycles=1):
    return VirtualCell(cfg, worker, n_cycles=n_cycles, seed=seed, realism=realism)


def _mid(cell, label, n=0):
    seg = [s for s in cell.segments if s.label == label][n]
    return 0.5 * (seg.t_start + seg.t_end)


def _dist_to_segment(pts, a, b):
    ab = b - a
    s = np.clip((pts - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(pts - (a + s[:, None] * ab), axis=1)


def test_default_off_gives_the_plain_cells_bytes(cfg, workers):
    plain = _cell(cfg, workers[0], seed=5)
    off = _cell(cfg, workers[0], Realism(), seed=5)
    frames = [0, 37, 120, plain.n_frames - 1]
    assert off.realism is None and "realism" not in off.meta
    assert _digest(off, frames) == _digest(plain, frames)
    rough = _cell(cfg, workers[0], Realism.rough(), seed=5)
    assert rough.meta["realism"] == Realism.rough().to_dict()
    assert _digest(rough, frames[:2]) != _digest(plain, frames[:2])


def test_rough_cell_is_seeded(cfg, workers):
    a = _cell(cfg, workers[1], Realism.rough(), seed=3)
    b = _cell(cfg, workers[1], Realism.rough(), seed=3)
    c = _cell(cfg, workers[1], Realism.rough(), seed=4)
    frames = [10, 200]
    assert _digest(a, frames) == _digest(b, frames)
    assert _digest(a, frames) != _digest(c, frames)


def test_levels_are_parsed_and_bad_ones_refused_in_one_line():
    assert Realism.parse("rough") == Realism.rough()
    assert Realism.parse("off") == Realism()
    assert Realism.parse("hose, flicker=0.5") == Realism(hose=1.0, flicker=0.5)
    assert Realism.parse("hose").label() == "hose=1"
    for text, words in (
        ("gloves=1", "'gloves' is no addition"),
        ("hose=3", "realism.hose"),
        ("hose=x", "number"),
    ):
        with pytest.raises(RealismError, match=words) as exc:
            Realism.parse(text)
        assert isinstance(exc.value, InputError) and "\n" not in str(exc.value)


def test_sleeves_widen_the_arm_and_nothing_else(cfg, workers):
    plain = _cell(cfg, workers[2])
    worn = _cell(cfg, workers[2], Realism.only("sleeves"))
    cam = plain.camera
    ease = worn.realism.clothing.sleeve_ease_m
    widened = 0
    for label in (1, 3, 4):
        t = _mid(plain, label)
        d0, id0, sk = plain.render_clean(t)
        d1, id1, _ = worn.render_clean(t)
        arm0, arm1 = np.isin(id0, ARM_IDS), np.isin(id1, ARM_IDS)
        widened += arm1.sum() - arm0.sum()
        changed = (d1 != d0) | (id1 != id0)
        # what changed is sleeve, within the loose sleeve's radius of the arm's bones
        assert np.isin(id1[changed], ARM_IDS + [PART_IDS["torso"], PART_IDS["shoulders"]]).all()
        vv, uu = np.nonzero(changed & arm1)
        pts = cam.back_project(uu, vv, d1[vv, uu])
        near = np.full(len(pts), np.inf)
        for i in range(2):
            for a, b in ((sk.shoulders[i], sk.elbows[i]), (sk.elbows[i], sk.wrists[i])):
                near = np.minimum(near, _dist_to_segment(pts, a, b))
        folds = worn.realism.clothing.fold_m.max()
        assert near.max() <= UPPER_ARM_RADIUS_M + ease + folds + 1e-3
        assert near.max() > FOREARM_RADIUS_M + 0.5 * ease  # it did stand off the bare arm
        # the sleeve only ever comes nearer the camera than the bare arm
        assert (d1 <= d0 + 1e-12).all()
    assert widened > 0.15 * arm0.sum()


def test_the_hose_is_a_thin_tube_from_the_gun_to_its_balancer(cfg, workers):
    plain = _cell(cfg, workers[2])
    hosed = _cell(cfg, workers[2], Realism.only("hose"))
    cam = plain.camera
    for t in (0.5, _mid(plain, 4)):
        d0, id0, _ = plain.render_clean(t)
        d1, id1, _ = hosed.render_clean(t)
        changed = (d1 != d0) | (id1 != id0)
        assert changed.any()
        assert (id1[changed] == PART_IDS["hose"]).all()
        vv, uu = np.nonzero(changed)
        pts = cam.back_project(uu, vv, d1[vv, uu])
        # every hose pixel is on the tube's surface seen from above: within its radius of the
        # polyline's rows in the scene
        rows = [r for r in hosed.dynamic_prims(t, hosed.render_clean(t)[2]).rows if r[1] == PART_IDS["hose"]]
        near = np.min([_dist_to_segment(pts, r[2], r[3]) for r in rows], axis=0)
        assert near.max() <= HOSE_RADIUS_M + 1e-6
        assert {r[4] for r in rows} == {HOSE_RADIUS_M}
        # it ends at the balancer
        np.testing.assert_allclose(rows[-1][3], hosed.realism.hose_anchor)


def test_a_draped_part_lies_between_the_hand_and_the_camera(cfg, workers):
    plain = _cell(cfg, workers[2])
    draped = _cell(cfg, workers[2], Realism.only("occlusion", 2.0))  # every grasp draped
    seg = next(s for s in plain.segments if s.label == 1)
    t = seg.t_end - 0.1  # the part taken from the right claw is in the right hand
    d0, id0, sk = plain.render_clean(t)
    d1, id1, _ = draped.render_clean(t)
    hand = PART_IDS["right_hand"]
    hidden = (id0 == hand) & (id1 == PART_IDS["part"])
    assert hidden.sum() >= 5
    assert (d1[hidden] < d0[hidden]).all()  # the part is nearer the camera than the hand it hides
    assert (id1 == hand).sum() < (id0 == hand).sum()


def test_flicker_is_zero_mean_over_time_and_multipath_stays_at_the_bench_edge(cfg, workers):
    cell = _cell(cfg, workers[2], Realism(flicker=1.0, multipath=1.0))
    sensor, cam = cell.realism.sensor, cell.camera
    flat = np.full((cam.height, cam.width), FLICKER_REF_M)
    no_mp = dataclasses.replace(cell.realism.sensor.r, multipath=0.0)
    sensor.r, keep = no_mp, sensor.r
    offsets = np.stack([sensor.before_noise(flat, k, cam) - flat for k in range(400)])
    sensor.r = keep
    sd = offsets.std(axis=0)
    assert 0.3 * FLICKER_SIGMA_M < np.median(sd) < 1.2 * FLICKER_SIGMA_M
    # mean over 400 frames: within 4 standard errors of zero everywhere
    assert (np.abs(offsets.mean(axis=0)) < 4 * sd / np.sqrt(400)).all()
    # multipath on the empty cell: a few cm next to the bench's front edge, nothing far from it
    depth, _, _ = cell.render_clean(0.0, with_worker=False)
    sensor.r = dataclasses.replace(keep, flicker=0.0)
    bias = sensor.before_noise(depth, 0, cam) - depth
    sensor.r = keep
    ok = np.isfinite(depth)
    vv, uu = np.nonzero(ok)
    pts = cam.back_project(uu, vv, depth[ok])
    y0, top = cfg.bench.y_range_m[0], cfg.bench.top_height_m
    d = np.hypot(pts[:, 1] - y0, pts[:, 2] - top)
    b = bias[ok]
    assert (b >= 0).all() and b.max() > 0.5 * MULTIPATH_M
    assert b[d > 0.4].max() < 0.002 * MULTIPATH_M


def test_ir_bursts_make_holes_only_in_their_region_and_time(cfg, workers):
    plain = _cell(cfg, workers[2], n_cycles=2)
    ir = _cell(cfg, workers[2], Realism.only("ir_interference"), n_cycles=2)
    bursts = ir.realism.sensor.bursts
    assert bursts
    k0, k1, cu, cv, ru, rv = bursts[0]
    before = max(k0 - 1, 0)
    if not any(b[0] <= before < b[1] for b in bursts):
        assert np.array_equal(ir.item(before).frame.depth_mm, plain.item(before).frame.depth_mm)
    a, b = ir.item(k0).frame.depth_mm, plain.item(k0).frame.depth_mm
    v, u = np.mgrid[0 : a.shape[0], 0 : a.shape[1]]
    inside = ((u - cu) / ru) ** 2 + ((v - cv) / rv) ** 2 <= 1.0
    if len([x for x in bursts if x[0] <= k0 < x[1]]) == 1:
        assert np.array_equal(a[~inside], b[~inside])
    holes = (a == 0) & (b > 0)
    assert holes[inside].mean() > 0.1


def _y_extent(row):
    """(min y, max y) of a capsule's or ellipsoid's row in the cell frame."""
    if row[0] == 0:  # capsule: two ends and a radius
        ys = [row[2][1], row[3][1]]
        return min(ys) - row[4], max(ys) + row[4]
    r = row[4].max()
    return row[2][1] - r, row[2][1] + r


def test_the_passer_by_stays_behind_the_worker_and_never_hides_them(cfg, workers):
    plain = _cell(cfg, workers[2], n_cycles=3)
    passing = _cell(cfg, workers[2], Realism.only("passer_by", 2.0), n_cycles=3)
    passes = passing.realism.passes
    assert passes
    body = range(PART_IDS["head"], PART_IDS["right_hand"] + 1)
    for ps in passes[:2]:
        for t in np.linspace(ps.t0, ps.t1, 7)[1:-1]:
            d0, id0, sk = plain.render_clean(t)
            d1, id1, _ = passing.render_clean(t)
            rows = passing.dynamic_prims(t, sk).rows
            passer = [_y_extent(r) for r in rows if r[1] == PART_IDS["passer_by"]]
            worker = [_y_extent(r) for r in rows if r[1] in body]
            assert passer and max(hi for _, hi in passer) < min(lo for lo, _ in worker)
            # the worker is seen as without the passer: nothing of them is hidden
            for part in body:
                assert (id1 == part).sum() == (id0 == part).sum()


def test_variation_keeps_the_gestures_and_their_truth(cfg, workers):
    plain = _cell(cfg, workers[3], n_cycles=3)
    varied = _cell(cfg, workers[3], Realism.only("variation", 2.0), n_cycles=3)
    assert [s.label for s in varied.segments] == [s.label for s in plain.segments]
    d0 = np.array([s.t_end - s.t_start for s in plain.segments])
    d1 = np.array([s.t_end - s.t_start for s in varied.segments])
    assert np.std(np.log(d1 / d0)) > 0.05  # repetitions sped up and slowed down differently
    script = varied.script
    claw = np.array(cfg.robot.right_claw_m)
    for s in varied.segments:
        t = np.arange(s.t_start, s.t_end, 0.02)
        if s.label == 1:  # the take happens inside the truth's span, under the claw
            assert np.linalg.norm(script.hand["right"](t) - claw, axis=1).min() < 0.05
        if s.label == 4:  # the gun is picked up and put down inside the span
            assert any(s.t_start <= a < b <= s.t_end for a, b in script.gun.held)
