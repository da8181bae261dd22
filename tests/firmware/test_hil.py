"""Hardware-in-the-loop: the real firmware ELF in simavr, driven through the real host link.

Each test starts its own harness (its own pty), so they can run in parallel; the harness
paces the simulation to the wall clock, so times measured here are board times too.
"""

from __future__ import annotations

import json
import os
import random
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agent.board import BoardLink, VirtualBoard
from agent.board.frames import encode_frame
from agent.board.protocol import (
    ACCEL_LSB_PER_G,
    GYRO_LSB_PER_DPS,
    Ack,
    PROTO_VERSION,
    Action,
    Alarm,
    Claw,
    ClawCommand,
    Flag,
    ImuHealth,
    Msg,
    Reason,
    ResetCause,
    decode_payload,
)
from agent.config import BoardConfig

from .hil import RawClient

pytestmark = pytest.mark.hil

CONFIG_H = Path(__file__).resolve().parents[2] / "firmware" / "arduino" / "config.h"


def config_h(name: str) -> int:
    m = re.search(rf"^#define {name}\s+(\d+)", CONFIG_H.read_text(), re.M)
    assert m, name
    return int(m.group(1))


CLOSED_US = config_h("CLAW_CLOSED_PULSE_US")
OPEN_US = config_h("CLAW_OPEN_PULSE_US")
#: the harness measures a pulse as whole microseconds of simulated cycles (floored) and reports a
#: width only when it changed by 2 us or more, so a reported width is the claw's within 1 us (the
#: first closed pulse after a watchdog reset came out 999 once)
WIDTH_TOL_US = 1


def near(width_us: int, target_us: int) -> bool:
    return abs(width_us - target_us) <= WIDTH_TOL_US
HOLD_MS = config_h("CLAW_HOLD_MS")
TIMEOUT_MS = config_h("HEARTBEAT_TIMEOUT_MS")  # the guarantee: claws closed within this of the last heartbeat
LAPSE_MS = config_h("HEARTBEAT_LAPSE_MS")  # what the core acts on, the guarantee minus the worst latency
SERVO_PERIOD_MS = config_h("SERVO_PERIOD_US") / 1000
FAILSAFE_TOOL = Path(__file__).resolve().parents[2] / "tools" / "failsafe_timing.py"
RIGHT_PIN, LEFT_PIN = config_h("RIGHT_CLAW_PIN"), config_h("LEFT_CLAW_PIN")
CFG = BoardConfig()


def run_for(link: BoardLink, seconds: float, collect: list | None = None) -> None:
    """The agent's frame loop, at ~500 Hz, for a while."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        batch = link.poll()
        if collect is not None and len(batch):
            collect.append(batch)
        time.sleep(0.002)


def poll_until(link: BoardLink, pred, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > end:
            raise TimeoutError(f"condition not met in {timeout_s} s; link state {link.state}, events {list(link.events)[-5:]}")
        link.poll()
        time.sleep(0.002)


def widths(h, pin: int) -> list[int]:
    return [e.width_us for e in h.servo_events(pin)]


def connect(h, **kw) -> BoardLink:
    link = BoardLink(h.pty, CFG, **kw)
    link.wait_ready(5.0)
    return link


def test_handshake_banner_and_versions(start_harness):
    h = start_harness()
    link = connect(h)
    assert link.armed and link.healthy
    kinds = [k for _, k, _ in link.events]
    assert "no_banner" not in kinds, "the link must have synchronised on the banner"
    assert link.hello.proto_version == PROTO_VERSION
    assert link.hello.fw_version == (config_h("FW_VERSION_MAJOR"), config_h("FW_VERSION_MINOR"), config_h("FW_VERSION_PATCH"))
    assert link.hello.reset_cause == ResetCause.POWER_ON
    assert link.hello.heartbeat_timeout_ms == config_h("HEARTBEAT_TIMEOUT_MS")
    # Boots closed: the first pulses on both pins are the closed width.
    h.wait_for(lambda l: l.startswith(f"SERVO {LEFT_PIN} "), 2.0)
    assert near(widths(h, RIGHT_PIN)[0], CLOSED_US) and near(widths(h, LEFT_PIN)[0], CLOSED_US)


def test_other_protocol_version_gets_no_session(start_harness):
    h = start_harness()
    raw = RawClient(h.pty)
    try:
        raw.until(lambda f: f.type == Msg.HELLO, 2.0)  # the banner
        raw.send(Msg.HOST_HELLO, bytes((PROTO_VERSION + 1,)))
        reply = decode_payload(Msg.HELLO, raw.until(lambda f: f.type == Msg.HELLO, 1.0)[-1].payload)
        assert reply.proto_version == PROTO_VERSION and not reply.flags & Flag.SESSION
        raw.send(Msg.HEARTBEAT)
        err = raw.until(lambda f: f.type == Msg.ERROR, 1.0)[-1]
        assert decode_payload(Msg.ERROR, err.payload).reason == Reason.NO_SESSION
    finally:
        raw.close()


def test_imu_stream_rate_and_values(start_harness):
    h = start_harness()
    served = (1200, -2400, 8192, 655, -1310, 131)
    h.command("imu " + " ".join(map(str, served)))
    link = connect(h)
    batches: list = []
    run_for(link, 0.3)  # let samples of the old values drain
    from agent.records import ImuBatch

    # 2 s of board time: on a loaded machine the simulation runs slower than the wall clock.
    end = time.monotonic() + 10.0
    while sum(len(x) for x in batches) < 200 and time.monotonic() < end:
        run_for(link, 0.1, batches)
    b = ImuBatch.concat(batches)
    assert len(b) >= 190
    span_s = b.board_t[-1] - b.board_t[0]
    rate_hz = (len(b) - 1) / span_s
    assert abs(rate_hz - 100.0) <= 2.0, rate_hz
    assert np.all(np.diff(b.counter) == 1), "no sample lost or repeated"
    # No host-side rate here: it measures how fast the machine runs the simulation, not the link.
    assert np.all(np.diff(b.host_t) >= 0)
    # Values: what the harness served, +0/+1 LSB dither, in SI units.
    accel_lsb = np.asarray(b.accel_mps2, np.float64) / 9.80665 * ACCEL_LSB_PER_G[link.hello.accel_fs_sel]
    gyro_lsb = np.degrees(np.asarray(b.gyro_rps, np.float64)) * GYRO_LSB_PER_DPS[link.hello.gyro_fs_sel]
    raw = np.rint(np.hstack([accel_lsb, gyro_lsb]))
    d = raw - np.asarray(served)
    assert np.all((d == 0) | (d == 1)), np.unique(d)
    assert link.imu_status == "ok"
    np.testing.assert_allclose(np.median(b.accel_mps2[:, 2]), 9.80665 * 8192 / 8192, atol=0.01)


def test_open_right_reaches_open_width_then_closes_after_hold(start_harness):
    h = start_harness("--report-rx")
    link = connect(h)
    run_for(link, 0.1)
    t_send = time.monotonic()
    cmd_id = link.request_open("right")
    assert cmd_id is not None
    poll_until(link, lambda: link.command(cmd_id).result != "pending", 0.5)
    assert link.command(cmd_id).result == "acked"
    assert link.claw_state("right") == "open"

    def closed_again_on_pin() -> bool:
        ev = h.servo_events(RIGHT_PIN)
        i = next((i for i, e in enumerate(ev) if near(e.width_us, OPEN_US)), None)
        return i is not None and any(near(e.width_us, CLOSED_US) for e in ev[i + 1 :])

    # The hold is board time: on a loaded machine it takes longer on the wall clock.
    poll_until(link, closed_again_on_pin, HOLD_MS / 1000.0 + 5.0)
    poll_until(link, lambda: link.claw_state("right") == "closed", 2.0)
    ev = h.servo_events(RIGHT_PIN)
    opened = [e for e in ev if near(e.width_us, OPEN_US)]
    assert opened, [e.width_us for e in ev]
    # Rising edge of the first open pulse; request_open() writes at once.
    reach_s = h.delay_s(t_send, opened[0].sim_us - OPEN_US)
    assert reach_s <= 0.030, f"open width reached {reach_s * 1000:.1f} ms after the command"
    closed_again = [e for e in ev if near(e.width_us, CLOSED_US) and e.sim_us > opened[0].sim_us]
    assert closed_again
    # Rising edges; each change shows at the next 20 ms period start, hence the period of slack.
    hold_ms = ((closed_again[0].sim_us - CLOSED_US) - (opened[0].sim_us - OPEN_US)) / 1000.0
    assert HOLD_MS - 21 <= hold_ms <= HOLD_MS + 41, hold_ms
    assert all(near(w, CLOSED_US) for w in widths(h, LEFT_PIN)), "the left claw never moved"


def test_heartbeat_stop_closes_both_and_latches_until_rearmed(start_harness):
    h = start_harness("--report-rx")
    link = connect(h, auto_arm=False)
    link.arm()
    link.wait_ready(2.0)
    ids = [link.request_open("right"), link.request_open("left")]
    poll_until(link, lambda: all(link.command(i).result == "acked" for i in ids), 0.5)
    last_hb = link._t_last_hb  # taken just before the write
    time.sleep(0.6)  # the host hangs: no poll, no heartbeat
    for pin in (RIGHT_PIN, LEFT_PIN):
        ev = h.servo_events(pin)
        i_open = max(i for i, e in enumerate(ev) if near(e.width_us, OPEN_US))
        closed = [e for e in ev[i_open + 1 :] if near(e.width_us, CLOSED_US)]
        assert closed, f"pin {pin} still open"
        # To the falling edge: only then can a servo tell a closed pulse from an open one.
        delay_ms = 1000 * h.delay_s(last_hb, closed[0].sim_us)
        assert delay_ms <= TIMEOUT_MS, f"pin {pin} closed {delay_ms:.1f} ms after the last heartbeat"
    link.disarm()  # keep the host from re-arming by itself
    poll_until(link, lambda: link.healthy and link.status.alarms & Alarm.LINK_LOST, 1.0)
    run_for(link, 0.3)
    assert link.status.alarms & Alarm.LINK_LOST, "the alarm stays latched with heartbeats back"
    assert not link.armed and link.request_open("right") is None
    link.arm()
    poll_until(link, lambda: link.armed, 1.0)
    run_for(link, 0.15)
    assert link.status.alarms == 0


@pytest.mark.parametrize("seed", [0, 1])
def test_heartbeat_failsafe_meets_the_documented_figure_at_every_phase(build, seed):
    # tools/failsafe_timing.py is what the robustness benchmark reports: run it as it is run,
    # on this session's build, with the heartbeat's phase in the servo frame stratified.
    repo = FAILSAFE_TOOL.parents[1]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(repo), os.environ.get("PYTHONPATH")]))}
    r = subprocess.run(
        [sys.executable, str(FAILSAFE_TOOL), "--trials", "10", "--seed", str(seed), "--build", str(build.dir), "--json"],
        capture_output=True, text=True, timeout=120, env=env,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    trials = out["trials"]
    assert out["documented_ms"] == TIMEOUT_MS and len(trials) == 10
    for t in trials:
        assert t["delay_ms"] <= TIMEOUT_MS, t
        # Closed by the lapse, not by anything earlier (the hold time is 1.5 s).
        assert t["board_ms"] >= LAPSE_MS, t
        assert t["pickup_ms"] >= 0 and t["delay_ms"] == pytest.approx(t["pickup_ms"] + t["board_ms"])
        assert 0 <= t["phase_ms"] < SERVO_PERIOD_MS
    # The servo frame's quantisation shows across the phases: the trials did not all land alike.
    board = [t["board_ms"] for t in trials]
    assert max(board) - min(board) >= SERVO_PERIOD_MS / 4, board
    assert out["max_ms"] == max(t["delay_ms"] for t in trials)


def test_open_while_disarmed_is_nacked_and_nothing_moves(start_harness):
    h = start_harness()
    raw = RawClient(h.pty)
    try:
        raw.until(lambda f: f.type == Msg.HELLO, 2.0)
        raw.handshake()
        raw.send(Msg.HEARTBEAT)
        status = raw.until(lambda f: f.type == Msg.STATUS and decode_payload(f.type, f.payload).flags & Flag.HEARTBEAT, 1.0)
        board_ms = decode_payload(Msg.STATUS, status[-1].payload).board_ms
        raw.send(Msg.CLAW, ClawCommand(Claw.RIGHT, Action.OPEN, 77, board_ms + 5000).pack())
        nack = raw.until(lambda f: f.type in (Msg.ACK, Msg.NACK), 1.0)[-1]
        assert nack.type == Msg.NACK
        a = decode_payload(Msg.NACK, nack.payload)
        assert (a.ref_type, a.cmd_id, a.reason) == (Msg.CLAW, 77, Reason.NOT_ARMED)
        raw.receive(0.1)
    finally:
        raw.close()
    assert all(near(w, CLOSED_US) for w in widths(h, RIGHT_PIN))


def test_garbage_corrupt_and_replayed_frames_move_nothing(start_harness):
    h = start_harness()
    raw = RawClient(h.pty)
    rng = random.Random(6)
    try:
        raw.until(lambda f: f.type == Msg.HELLO, 2.0)
        raw.handshake()
        raw.send(Msg.HEARTBEAT)
        raw.send(Msg.ARM)
        ack = raw.until(lambda f: f.type in (Msg.ACK, Msg.NACK), 1.0)[-1]
        assert ack.type == Msg.ACK
        before = raw.status()
        board_ms = before.board_ms
        # An OPEN that is valid when sent, kept to be replayed; then closed again.
        valid = raw.frame(Msg.CLAW, ClawCommand(Claw.LEFT, Action.OPEN, 1, board_ms + 60000).pack())
        raw.send_bytes(valid)
        raw.send(Msg.CLAW, ClawCommand(Claw.LEFT, Action.CLOSE, 2, 0).pack())
        raw.receive(0.05)
        n_events_left = len(h.servo_events(LEFT_PIN))
        # 10,000 random bytes, with heartbeats in between so the session stays up.
        for _ in range(20):
            raw.send_bytes(bytes(rng.randrange(256) for _ in range(500)))
            raw.send(Msg.HEARTBEAT)
            raw.receive(0.02)
        # Corrupted OPENs (one bit flipped anywhere) and the replayed valid one.
        for k in range(30):
            f = bytearray(raw.frame(Msg.CLAW, ClawCommand(Claw.RIGHT, Action.OPEN, 100 + k, board_ms + 60000).pack()))
            bit = rng.randrange(8 * (len(f) - 1)) + 8  # any bit after START
            f[bit // 8] ^= 1 << (bit % 8)
            raw.send_bytes(bytes(f))
            raw.send_bytes(valid)
            if k % 5 == 0:
                raw.send(Msg.HEARTBEAT)
            raw.receive(0.01)
        raw.send(Msg.HEARTBEAT)
        after = raw.status()
        assert after.flags & Flag.ARMED, "the heartbeats kept the session armed through the flood"
        raw.receive(0.1)
    finally:
        raw.close()
    assert all(near(w, CLOSED_US) for w in widths(h, RIGHT_PIN))
    assert all(near(e.width_us, CLOSED_US) for e in h.servo_events(LEFT_PIN)[n_events_left:])
    # Peak SRAM under the flood: static data plus the deepest stack, within the 50 % budget.
    h.close()
    static_b, stack_b = h.sram()
    assert static_b + stack_b <= 1024, (static_b, stack_b)
    assert after.n_bad_frames > before.n_bad_frames + 20
    assert after.n_dropped_bytes > before.n_dropped_bytes + 9000
    # Every replay refused (out of sequence), plus the sync marker of raw.status().
    assert after.n_rejected >= before.n_rejected + 31


def test_board_reset_mid_session_resyncs_and_rearms(start_harness):
    h = start_harness()
    link = connect(h)
    run_for(link, 0.2)
    h.command("reset")
    poll_until(link, lambda: link.n_board_resets == 1, 2.0)
    assert link.hello.reset_cause == ResetCause.EXTERNAL
    assert not link.armed
    link.wait_ready(3.0)
    cmd_id = link.request_open("left")
    assert cmd_id is not None
    poll_until(link, lambda: link.command(cmd_id).result != "pending", 0.5)
    assert link.command(cmd_id).result == "acked"


def test_mpu_removed_is_a_fault_and_comes_back(start_harness):
    h = start_harness()
    link = connect(h)
    poll_until(link, lambda: link.imu_status == "ok", 1.0)
    h.command("mpu 0")
    poll_until(link, lambda: link.imu_status == "fault", 1.0)
    assert link.status.imu_health == ImuHealth.ABSENT
    run_for(link, 0.05)
    got: list = []
    run_for(link, 0.3, got)
    assert sum(len(b) for b in got) == 0, "an absent sensor is not streamed as data"
    h.command("mpu 1")
    poll_until(link, lambda: link.imu_status == "ok", 2.5)  # re-probed every IMU_RETRY_MS


def test_stuck_mpu_is_a_fault(start_harness):
    h = start_harness()
    h.command("dither 0")
    link = connect(h)
    poll_until(link, lambda: link.healthy and link.status.imu_health == ImuHealth.STUCK, 2.0)
    assert link.imu_status == "fault"


def test_hung_loop_is_reset_by_the_watchdog_and_the_banner_says_so(start_harness):
    h = start_harness()
    link = connect(h)
    cmd_id = link.request_open("right")
    poll_until(link, lambda: link.command(cmd_id).result == "acked", 0.5)
    n = len(h.lines)
    h.command("hang")
    h.wait_for(lambda l: l.startswith("RESET watchdog"), 2.0, start=n)
    poll_until(link, lambda: link.n_board_resets == 1, 2.0)
    assert link.hello.reset_cause == ResetCause.WATCHDOG
    assert link.hello.alarms & Alarm.WATCHDOG
    link.wait_ready(3.0)  # re-arming clears the latched alarm
    run_for(link, 0.15)
    assert link.status.alarms == 0
    assert near(widths(h, RIGHT_PIN)[-1], CLOSED_US)


def _script(rng: random.Random, deadline_ms: int) -> list[bytes]:
    """A session's worth of byte sequences, each one step; built once, sent to both boards."""
    c = RawClient.__new__(RawClient)  # only for its frame numbering
    c.seq = 200
    steps: list[list[bytes]] = []
    hb = lambda: c.frame(Msg.HEARTBEAT)  # noqa: E731
    claw = lambda claw, action, cmd, dl: c.frame(Msg.CLAW, ClawCommand(claw, action, cmd, dl).pack())  # noqa: E731
    steps.append([c.frame(Msg.HOST_HELLO, bytes((PROTO_VERSION,)), seq=c.seq)])
    steps.append([hb(), c.frame(Msg.STATUS_REQ)])
    steps.append([hb(), claw(Claw.RIGHT, Action.OPEN, 1, deadline_ms)])  # NACK: not armed
    steps.append([hb(), c.frame(Msg.ARM)])
    beat = hb()
    opened = claw(Claw.RIGHT, Action.OPEN, 2, deadline_ms)
    steps.append([beat, opened])
    steps.append([hb(), claw(Claw.LEFT, Action.OPEN, 3, 0)])  # expired
    steps.append([hb(), claw(5, Action.OPEN, 4, deadline_ms), claw(Claw.LEFT, 7, 5, deadline_ms)])
    steps.append([hb(), c.frame(Msg.CLAW, bytes(9)), c.frame(0x55, b"\x01\x02")])
    steps.append([hb(), opened])  # replay
    bad = bytearray(claw(Claw.LEFT, Action.OPEN, 6, deadline_ms))
    bad[-1] ^= 0x40
    steps.append([hb(), bytes(bad), bytes(rng.randrange(256) for _ in range(300)), hb(), c.frame(Msg.STATUS_REQ)])
    steps.append([hb(), claw(Claw.RIGHT, Action.CLOSE, 7, 0), c.frame(Msg.DISARM)])
    steps.append([c.frame(Msg.HOST_HELLO, bytes((PROTO_VERSION + 1,)), seq=c.seq)])
    steps.append([hb()])  # no session
    steps.append([c.frame(Msg.HOST_HELLO, bytes((PROTO_VERSION,)), seq=c.seq), hb(), c.frame(Msg.ARM), c.frame(Msg.DISARM)])
    return [b"".join(s) for s in steps]


def _replies(raw: RawClient, data: bytes, marker_seq: int) -> list[tuple[int, bytes]]:
    """Send one step and a marker; the replies up to the marker's ERROR, board clock masked."""
    marker = encode_frame(marker_seq, 0x7F)
    raw.send_bytes(data + marker)
    frames = raw.until(lambda f: f.type == Msg.ERROR and f.payload[1:] == bytes((0x7F, marker_seq)), 3.0)
    out = []
    for f in frames:
        p = bytearray(f.payload)
        if f.type == Msg.HELLO:
            p[14:18] = b"\0\0\0\0"
        if f.type == Msg.STATUS:
            p[0:4] = b"\0\0\0\0"
        out.append((f.type, bytes(p)))
    return out


def test_virtual_board_replies_like_the_firmware(start_harness):
    h = start_harness("--no-mpu")  # no IMU traffic: every byte on the wire is a reply
    sim = RawClient(h.pty)
    vb = VirtualBoard(imu_present=False)
    virt = RawClient(vb.serial())
    try:
        # Both boot, report the missing sensor (three failed reads), and go quiet.
        sim.until(lambda f: f.type == Msg.STATUS and f.payload[8] == ImuHealth.ABSENT, 2.0)
        vb.feed_imu(np.zeros((3, 3)), np.zeros((3, 3)))
        boot = [f.type for f in virt.receive(0.0)]
        assert boot == [Msg.HELLO, Msg.STATUS]
        script = _script(random.Random(9), deadline_ms=600_000)
        n_compared = 0
        for i, step in enumerate(script):
            want = _replies(sim, step, 100 + i)
            got = _replies(virt, step, 100 + i)
            assert got == want, f"step {i}: firmware {want}\nvirtual  {got}"
            n_compared += len(want)
            if i == 4:  # the accepted OPEN: let a PWM period show it on the pin
                opened_seq = step[6 + 2]  # after the 6-byte HEARTBEAT frame: START, LEN, SEQ
                assert want[-2] == (Msg.ACK, Ack(Msg.CLAW, opened_seq, 2, Reason.OK).pack())
                assert vb.claw_state("right") == "open"
                time.sleep(0.06)
        assert n_compared >= 30
        assert all(near(w, CLOSED_US) or near(w, OPEN_US) for w in widths(h, RIGHT_PIN))
        assert any(near(w, OPEN_US) for w in widths(h, RIGHT_PIN))
    finally:
        sim.close()
