"""Perception benchmark on the workcell-7 virtual cell: accuracy, ablations and speed.

Writes ``docs/benchmarks/perception.json`` and the "Perception" section of
``docs/benchmarks.md`` (between ``<!-- perception -->`` and ``<!-- /perception -->``), and with
``--figure`` the geodesic-field picture ``docs/figures/perception_geodesics.png``.

    python tools/bench_perception.py            # full run: 7 workers (make_workers(7, seed=7))
    python tools/bench_perception.py --quick    # a few seconds: 2 workers, a few frames
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from agent import GESTURES  # noqa: E402
from agent.config import CellConfig, load_config  # noqa: E402
from agent.records import DepthFrame  # noqa: E402

#: The cell's seed for the benchmark workers and sessions (the workcell-7 definition).
WORKERS_SEED = 7
SESSION_SEED = 1
#: Two truth hands closer than this (m) are "touching": left/right is not scored there.
SWAP_EVAL_MIN_SEPARATION_M = 0.15


@dataclasses.dataclass
class FrameSet:
    """Frames and truth of one or more sessions, in session order (tracking runs across them)."""

    depth: list  # (H, W) uint16 per frame
    t: np.ndarray  # (n,)
    session: np.ndarray  # (n,) int, index of the session (a Perceiver reset between sessions)
    label: np.ndarray  # (n,)
    points: np.ndarray  # (n, 3, 3) head_top, left_hand, right_hand
    visible: np.ndarray  # (n, 3) bool
    torso: np.ndarray  # (n,)

    def __len__(self) -> int:
        return len(self.depth)


def collect(cfg: CellConfig, worker_ids, n_cycles: int, stride: int, resolution=None, max_frames=None) -> FrameSet:
    """Render the sessions of ``worker_ids`` (every ``stride``-th frame)."""
    from agent.sim import VirtualCell, make_workers

    workers = make_workers(7, seed=WORKERS_SEED)
    depth, t, sess, lab, pts, vis, ang = [], [], [], [], [], [], []
    for s, wi in enumerate(worker_ids):
        cell = VirtualCell(cfg, workers[wi], n_cycles=n_cycles, seed=SESSION_SEED, resolution=resolution)
        ks = range(0, len(cell), stride)
        if max_frames is not None:
            ks = ks[:max_frames]
        for k in ks:
            it = cell.item(k)
            depth.append(it.frame.depth_mm)
            t.append(it.frame.t)
            sess.append(s)
            lab.append(it.truth.label)
            pts.append(it.truth.points_m)
            vis.append(it.truth.visible)
            ang.append(it.truth.torso_angle_rad)
    return FrameSet(depth, np.array(t), np.array(sess), np.array(lab), np.array(pts), np.array(vis, bool), np.array(ang))


def run_perceiver(cfg: CellConfig, frames: FrameSet, **kw):
    """(n, 3, 3) estimated points (NaN = not found), (n,) torso angles, (n,) merged flags."""
    from agent.perception import Perceiver

    p = Perceiver(cfg, **kw)
    est = np.full((len(frames), 3, 3), np.nan)
    ang = np.full(len(frames), np.nan)
    merged = np.zeros(len(frames), bool)
    last = None
    for k in range(len(frames)):
        if frames.session[k] != last:
            p.reset()
            last = frames.session[k]
        po = p.process(DepthFrame(k, float(frames.t[k]), frames.depth[k]))
        est[k] = np.stack([po.head_m, po.left_hand_m, po.right_hand_m])
        ang[k] = po.torso_angle_rad
        merged[k] = po.hands_merged
    return est, ang, merged


def _stats(err: np.ndarray) -> dict:
    err = err[np.isfinite(err)]
    if err.size == 0:
        return {"n": 0, "median_m": None, "p95_m": None}
    return {"n": int(err.size), "median_m": float(np.median(err)), "p95_m": float(np.percentile(err, 95))}


def score(frames: FrameSet, est: np.ndarray, ang: np.ndarray, sel=None) -> dict:
    """Accuracy figures over the frames ``sel`` (all by default); see docs/perception.md."""
    sel = np.ones(len(frames), bool) if sel is None else sel
    vis = frames.visible[sel]
    truth = frames.points[sel]
    e = est[sel]
    found = np.all(np.isfinite(e), axis=2)  # (n, 3)
    err = np.linalg.norm(e - truth, axis=2)  # NaN where not found
    head = err[:, 0][vis[:, 0] & found[:, 0]]
    hv = vis[:, 1:]
    hand = err[:, 1:][hv & found[:, 1:]]
    n_vis = int(hv.sum())
    n_miss = int((hv & ~found[:, 1:]).sum())
    # left/right swaps: both hands seen, found and apart, and the crossed assignment fits better
    both = hv.all(1) & found[:, 1:].all(1)
    apart = np.linalg.norm(truth[:, 1] - truth[:, 2], axis=1) >= SWAP_EVAL_MIN_SEPARATION_M
    scored = both & apart
    straight = np.linalg.norm(e[:, 1] - truth[:, 1], axis=1) + np.linalg.norm(e[:, 2] - truth[:, 2], axis=1)
    crossed = np.linalg.norm(e[:, 1] - truth[:, 2], axis=1) + np.linalg.norm(e[:, 2] - truth[:, 1], axis=1)
    n_swap = int((scored & (crossed < straight)).sum())
    a_err = np.abs(np.angle(np.exp(1j * (ang[sel] - frames.torso[sel]))))
    hs, hd = _stats(head), _stats(hand)
    return {
        "n_frames": int(sel.sum()),
        "head_err_median_m": hs["median_m"],
        "head_err_p95_m": hs["p95_m"],
        "head_miss_rate": float((vis[:, 0] & ~found[:, 0]).sum() / max(1, vis[:, 0].sum())),
        "hand_err_median_m": hd["median_m"],
        "hand_err_p95_m": hd["p95_m"],
        "hand_miss_rate": n_miss / max(1, n_vis),
        "lr_swap_rate": n_swap / max(1, int(sel.sum())),
        "n_lr_scored": int(scored.sum()),
        "torso_err_median_rad": float(np.nanmedian(a_err)) if np.isfinite(a_err).any() else None,
        "torso_miss_rate": float(np.mean(~np.isfinite(ang[sel]))),
    }


def score_by_gesture(frames: FrameSet, est, ang) -> dict:
    return {GESTURES[g]: score(frames, est, ang, frames.label == g) for g in range(len(GESTURES)) if np.any(frames.label == g)}
