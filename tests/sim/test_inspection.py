"""The scripted inspection of the assembly (label 6): only when enabled, where and how it is done."""

import numpy as np
import pytest

from agent.sim import VirtualCell
from agent.sim.script import INSPECTION, SessionScript


def _script(cfg, worker, share, seed=5, n_cycles=4):
    return SessionScript(cfg, worker, n_cycles, np.random.default_rng([seed, 1]), inspection_share=share)


def test_off_by_default(cfg, workers):
    default = SessionScript(cfg, workers[0], 4, np.random.default_rng([5, 1]))
    assert all(s.label != INSPECTION for s in default.segments)
    cell = VirtualCell(cfg, workers[0], n_cycles=1, seed=3)
    assert "inspection_share" not in cell.meta
    assert all(s.label != INSPECTION for s in cell.segments)


def test_off_draws_nothing(cfg, workers):
    # 0 must not touch the generator: every later draw (the session's timing) is as before; a
    # share that never fires in practice still draws, and shifts the session
    rng_off, rng_tiny = np.random.default_rng([5, 1]), np.random.default_rng([5, 1])
    off = SessionScript(cfg, workers[1], 3, rng_off, inspection_share=0.0)
    tiny = SessionScript(cfg, workers[1], 3, rng_tiny, inspection_share=1e-300)
    assert all(s.label != INSPECTION for s in tiny.segments)
    assert rng_off.bit_generator.state != rng_tiny.bit_generator.state
    assert off.duration != tiny.duration


def test_every_cycle_inspected_at_share_one(cfg, workers):
    s = _script(cfg, workers[2], 1.0)
    segs = s.segments
    for cycle in range(4):
        cyc = [x for x in segs if x.cycle == cycle]
        labels = [x.label for x in cyc]
        assert labels.count(INSPECTION) == 1
        i = labels.index(INSPECTION)
        # after a join (the assembly on the bench) or just before boxing, never first
        assert labels[i - 1] == 3 or labels[i + 1] == 5
        rest = [x for x in labels if x != INSPECTION]
        assert rest[-1] == 5 and sorted(rest) == sorted([1, 2, 2, 3, 3, 4, 4, 5])
        insp = cyc[i]
        assert 1.5 <= insp.t_end - insp.t_start <= 5.0 and not insp.gun_moved


def test_hose_lifted_to_the_eyes(cfg, workers):
    w = workers[3]
    s = _script(cfg, w, 1.0, seed=9)
    work_z = s.work[2]
    for seg in (x for x in s.segments if x.label == INSPECTION):
        mid = 0.5 * (seg.t_start + seg.t_end)
        pose = s.pose_at(mid)
        # both hands well above the work point, together in front of the worker
        assert pose.left_hand[2] > work_z + 0.15 and pose.right_hand[2] > work_z + 0.15
        assert np.linalg.norm(pose.left_hand - pose.right_hand) < 0.3
        assert s.label_at(mid) == (INSPECTION, s.segments.index(seg))


def test_share_some_cycles(cfg, workers):
    s = _script(cfg, workers[4], 0.5, seed=2, n_cycles=12)
    n = sum(x.label == INSPECTION for x in s.segments)
    assert 0 < n < 12


def test_bad_share(cfg, workers):
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match="inspection_share must be within 0..1"):
            _script(cfg, workers[0], bad)
