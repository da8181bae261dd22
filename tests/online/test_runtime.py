"""The frame loop under faults: what must happen, and above all what must not (no claw opens)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from agent.board.link import BoardLink
from agent.board.virtual_board import VirtualBoard
from agent.online.demo import SimClock
from agent.online.loop import run
from agent.online.runtime import CellAgent, EventLog
from agent.records import DepthFrame, ImuBatch, SourceItem
from agent.spotting.segmental import MOTION

ROOT = Path(__file__).resolve().parents[2]


def _agent(cfg, model, board=True, **kw):
    clock = SimClock()
    vb = VirtualBoard(clock=clock) if board else None
    link = BoardLink(vb.serial(), cfg.board, clock=clock) if board else None
    return CellAgent(cfg, model, link, **kw), clock, vb, link


def _feed(agent, clock, items, board=None):
    reports = []
    for it in items:
        clock.t = it.frame.t
        if board is not None and len(it.imu):
            board.feed_imu(it.imu.accel_mps2, it.imu.gyro_rps)
        reports.append(agent.process(it))
    return reports


def test_the_agent_opens_claws_only_with_the_hand_under_them(cfg, model, items):
    agent, clock, vb, link = _agent(cfg, model, imu_from_source=False)
    _feed(agent, clock, items, vb)
    truth_at = {it.frame.t: it.truth for it in items}
    for o in agent.claw_opens:
        tr = truth_at[o["t"]]
        assert tr.hand_at_right_claw if o["claw"] == "right" else tr.hand_at_left_claw, o
    assert agent.counters["frames"] == len(items)


def test_no_board_no_open(cfg, model, items):
    agent, clock, _, _ = _agent(cfg, model, board=False)
    _feed(agent, clock, items)
    assert agent.claw_opens == []


def test_disarmed_board_never_opens(cfg, model, items):
    clock = SimClock()
    vb = VirtualBoard(clock=clock)
    link = BoardLink(vb.serial(), cfg.board, clock=clock, auto_arm=False)
    agent = CellAgent(cfg, model, link)
    _feed(agent, clock, items, vb)
    assert agent.claw_opens == []
    assert vb.claw_state("right") == "closed" and vb.claw_state("left") == "closed"


def test_unplugged_board_recognition_goes_on_and_nothing_is_sent_late(cfg, model, items):
    agent, clock, vb, link = _agent(cfg, model)
    half = len(items) // 2
    _feed(agent, clock, items[:40], vb)
    vb.unplug()
    _feed(agent, clock, items[40:half], vb)
    assert not link.healthy
    opens_while_unplugged = [o for o in agent.claw_opens if items[40].frame.t <= o["t"] < items[half].frame.t]
    assert opens_while_unplugged == []
    assert agent.counters["frames"] == half
    vb.plug()
    before = len(agent.claw_opens)
    _feed(agent, clock, items[half : half + 5], vb)
    # nothing decided while unplugged is delivered on reconnection
    assert all(o["t"] >= items[half].frame.t for o in agent.claw_opens[before:])
    _feed(agent, clock, items[half + 5 :], vb)
    assert link.n_reconnects >= 1 or link.healthy


def test_frames_out_of_order_or_duplicated_are_dropped_and_counted(cfg, model, items):
    agent, clock, vb, _ = _agent(cfg, model)
    seq = items[:10] + [items[5], items[9], items[3]] + items[10:20]
    reports = _feed(agent, clock, seq, vb)
    assert agent.counters["frames_out_of_order"] == 3
    assert agent.counters["frames"] == 20
    assert [r.dropped for r in reports[10:13]] == ["out of order or duplicated"] * 3


def test_corrupt_frames_are_rejected_without_stopping(cfg, model, items):
    agent, clock, vb, _ = _agent(cfg, model)
    bad = [
        SourceItem(DepthFrame(1000 + i, items[-1].frame.t + 0.1 * (i + 1), d))
        for i, d in enumerate(
            [
                np.zeros((5, 5), np.uint16),
                np.zeros((240, 320), np.float32),
                np.zeros((240, 320, 3), np.uint16),
            ]
        )
    ]
    _feed(agent, clock, items[:30] + bad, vb)
    assert agent.counters["frames_corrupt"] == 3
    assert agent.counters["frames"] == 30


def test_imu_dead_means_depth_only_and_flagged(cfg, model, items):
    agent, clock, vb, _ = _agent(cfg, model)
    dead = [SourceItem(it.frame, ImuBatch.empty(), it.truth) for it in items]
    _feed(agent, clock, dead, vb)
    agent.finish(items[-1].frame.t)
    assert agent.gestures, "recognition must go on without the IMU"
    assert all(g["fused"].startswith("depth-only") and g["label"] == g["depth_label"] for g in agent.gestures)


class _FlakySource:
    """Raises twice, stalls once, then delivers again."""

    def __init__(self, items):
        self.items = items

    def __iter__(self):
        for k, it in enumerate(self.items):
            if k == 20:
                raise OSError("camera unplugged")
            yield it


def test_source_failure_closes_claws_and_the_loop_recovers(cfg, model, items):
    class Source:
        def __init__(self):
            self.calls = 0

        def __iter__(self):
            return self

        def __next__(self):
            self.calls += 1
            k = self.calls - 1
            if k in (20, 21):
                raise OSError("camera unplugged")
            if k == 30:
                time.sleep(0.6)
            if k >= 60:
                raise StopIteration
            return items[k]

    agent, clock, vb, link = _agent(cfg, model)
    log = []
    agent.log = type("L", (), {"write": lambda self, e: log.append(e), "close": lambda self: None})()
    res = run(agent, Source())
    assert res.n_frames == 58  # two frames lost to the errors, the rest processed
    assert res.degraded_episodes == 2  # the failure and the stall
    reasons = [e["reason"] for e in log if e["kind"] == "claws_closed"]
    assert "frame source failed" in reasons and "frame source stalled" in reasons and reasons[-1] == "stopped"


def test_event_log_is_jsonl_and_flushed(cfg, model, items, tmp_path):
    path = tmp_path / "events.jsonl"
    agent, clock, vb, _ = _agent(cfg, model, log=EventLog(path))
    _feed(agent, clock, items[:200], vb)
    # flushed as it happens: readable while the agent still runs
    lines = path.read_text().splitlines()
    assert lines and all(isinstance(json.loads(line), dict) for line in lines)


def test_sigterm_closes_claws_flushes_the_log_and_exits_0(tmp_path):
    log = tmp_path / "ev.jsonl"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen(
        [sys.executable, "-m", "agent", "--forever", "--quiet", "--log", str(log)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not (log.exists() and log.stat().st_size > 0):
            time.sleep(0.2)
        assert log.exists(), "the demo never logged an event"
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    events = [json.loads(line) for line in log.read_text().splitlines()]
    assert events[-1] == {"kind": "claws_closed", "reason": "stopped"}


def test_tampered_model_refuses_to_start(tmp_path):
    import shutil

    from agent import models_dir

    bad = tmp_path / "model"
    shutil.copytree(models_dir() / "default", bad)
    with open(bad / "arrays.npz", "r+b") as f:
        f.seek(200)
        f.write(b"\x00\x01\x02")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run(
        [sys.executable, "-m", "agent", "--model", str(bad), "--fast", "--quiet"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1
    assert "model error" in r.stderr and "checksum" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_bad_config_names_the_key(tmp_path):
    import yaml

    from agent import default_config_path

    data = yaml.safe_load(default_config_path().read_text())
    data["interlock"]["interlock_radius_m"] = -1
    p = tmp_path / "cell.yaml"
    p.write_text(yaml.safe_dump(data))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run(
        [sys.executable, "-m", "agent", "--config", str(p), "--fast", "--quiet"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1
    assert "interlock.interlock_radius_m: must be > 0" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_the_spotter_sees_the_guns_states_and_goes_on_without_them(cfg, model, items):
    """The bundled model observes the gun in its spotter: the agent hands it the detector's
    decided states as they come; with the IMU dead it still commits (after its wait), depth only."""
    agent, clock, vb, _ = _agent(cfg, model)
    sp = agent.spotter
    assert sp.screw_index >= 0 and sp.gun_wait > 0, "the bundled model must carry the gun model"
    _feed(agent, clock, items, vb)
    horizon = int(np.ceil((agent.motion.lag_s + 1.0) * agent.fps)) + 2
    assert sp.gun_final >= len(items) - 1 - horizon  # states seen up to the detector's lag
    assert sp.gun_decided[:, 1].sum() > 0  # decided "still" frames reached the decoder
    dead, clock2, vb2, _ = _agent(cfg, model)
    _feed(dead, clock2, [SourceItem(it.frame, ImuBatch.empty(), it.truth) for it in items], vb2)
    assert dead.spotter.gun_final == -1 and not dead.spotter.gun_decided.any()
    assert dead._pending or dead.gestures, "segments are committed without the gun's states"


def test_the_spotter_sees_the_hands_speed_dated_to_the_windows_middle(cfg, model, items):
    """The bundled model observes the hands' speed in its spotter: the agent computes it from
    the postures it perceives and hands every frame's state over."""
    agent, clock, vb, _ = _agent(cfg, model)
    sp = agent.spotter
    assert sp.motion is not None and agent.hand_motion is not None, (
        "the bundled model must carry the motion model"
    )
    states = []
    real_step = sp.step

    def step(symbol, t, log_prior6=None, gun_state=None, motion_state=None):
        states.append(motion_state)
        return real_step(symbol, t, log_prior6, gun_state=gun_state, motion_state=motion_state)

    sp.step = step
    _feed(agent, clock, items, vb)
    known = [s for s in states if s is not None and s >= 0]
    assert len(known) >= 0.9 * len(states) and len(set(known)) >= 3  # the hands rest and move
    # the last frames' states have not come yet (the window is centred on them); the earlier ones are in
    r = sp.ring
    e = sp.last_frame
    motion = sp.obs.value[MOTION]
    assert not motion[[(e - j) % r for j in range(sp.motion.delay_frames)]].any()
    assert motion[(e - sp.motion.delay_frames) % r].any() or states[-1] in (None, -1)


def test_late_fusion_keeps_the_label_the_decoder_weighed_the_gun_for(cfg, model, monkeypatch):
    from agent.fusion.motion import GunMotion, SegmentVerdict
    from agent.online.runtime import FrameReport
    from agent.spotting.interface import GestureEvent

    agent, _, _, _ = _agent(cfg, model)
    # the gun ran through the whole span, yet the span alone looks like a join to the HMMs
    monkeypatch.setattr(
        agent.motion, "segment_verdict", lambda a, b: SegmentVerdict(GunMotion.MOVING, 0.9, b - a, 0.0, 0.0)
    )
    classes = [int(c) for c in model.classifier.classes_]
    ll = np.full(len(classes), -30.0)
    ll[classes.index(3)], ll[classes.index(4)] = -1.0, -10.0
    alone = agent.fusion.apply(
        ll[agent.gesture_cols], agent.motion.segment_verdict(1.0, 5.0), ll[agent.gesture_cols] * 60
    )
    assert alone.label == 3 and not alone.depth_only  # what relabelling the span alone gives
    events = [
        GestureEvent(4, 1.0 + 10 * k, 5.0 + 10 * k, -10.0, -9.0, ll, 60, gun_decoded=k == 0) for k in (0, 1)
    ]
    agent._pending.extend(events)
    agent._fuse_ready(FrameReport(30.0, 0, None, 0, np.zeros(6)), 30.0, final=True)
    decoded, relabelled = agent.gestures
    assert (decoded["label"], decoded["spotted_label"], decoded["depth_label"]) == (4, 4, 3)
    assert decoded["fused"].endswith(":decoder")
    assert relabelled["label"] == 3 and relabelled["fused"].endswith(":sustained_motion")


def test_a_claws_feature_model_measures_the_hands_from_this_cells_claws(cfg, model, items):
    import dataclasses

    from agent.config import config_from_dict

    features = {**model.extras["features"], "name": "claws+velocity"}
    claws_model = dataclasses.replace(model, extras={**model.extras, "features": features})
    d = cfg.to_dict()
    shift = np.array([0.03, -0.02, 0.01])
    for side in ("left_claw_m", "right_claw_m"):
        d["robot"][side] = (np.array(d["robot"][side]) + shift).tolist()
    moved = config_from_dict(d)
    here, _, _, _ = _agent(cfg, claws_model, board=False)
    postures = [here.perceiver.process(it.frame) for it in items[:60]]
    rows = {}
    for name, c in (("here", cfg), ("moved", moved)):
        agent, _, _, _ = _agent(c, claws_model, board=False)
        rows[name] = [agent.features.push(p) for p in postures][-1]
    # the same postures: each hand's offset from claws moved by `shift` is `shift` less
    np.testing.assert_allclose(rows["moved"][3:9], rows["here"][3:9] - np.tile(shift, 2), atol=1e-12)
    np.testing.assert_array_equal(rows["moved"][[0, 1, 2, 9]], rows["here"][[0, 1, 2, 9]])
    np.testing.assert_allclose(
        rows["here"][3:6], postures[-1].left_hand_m - cfg.robot.left_claw_m, atol=1e-12
    )
