"""Prometheus metrics, scraped over HTTP."""

import contextlib
import logging
import socket
import subprocess
import time
import urllib.request

import pytest

from agent.plant.metrics import Metrics, parse_address
from agent.plant.testing import free_port
from tests.plant.conftest import ROOT, agent_cmd, agent_env


def _scrape(port: int) -> dict[str, float]:
    text = urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5).read().decode()
    out = {}
    for line in text.splitlines():
        if line and not line.startswith("#"):
            name, _, value = line.rpartition(" ")
            out[name] = float(value)
    return out


def test_events_become_counters_and_histograms():
    m = Metrics()
    assert m.serve("127.0.0.1", 0)
    try:
        for label in (1, 2, 3, 4, 2, 3, 4, 5, 6):
            m.write({"kind": "gesture", "label": label})
        for junk in (0, 9, -1, True, "G1", None, 2.0):  # no gesture, or no label at all
            m.write({"kind": "gesture", "label": junk})
        m.write({"kind": "claw_open", "claw": "right"})
        m.write({"kind": "cycle_complete", "cycle_time_s": 27.5})
        m.write({"kind": "cycle_timeout"})
        m.write({"kind": "anomaly", "code": "out_of_order"})
        m.write({"kind": "alarm", "alarm": "geometry", "what": "camera moved"})
        m.write({"kind": "frame_rejected"})
        got = _scrape(m.port)
    finally:
        m.close()
    assert got['gesture_agent_gestures_total{gesture="G2"}'] == 2
    assert got['gesture_agent_gestures_total{gesture="G5"}'] == 1
    assert got['gesture_agent_gestures_total{gesture="G6"}'] == 1  # a gesture added to the model
    assert sum(v for k, v in got.items() if k.startswith("gesture_agent_gestures_total{")) == 9
    assert got['gesture_agent_claw_opens_total{claw="right"}'] == 1
    assert got["gesture_agent_cycle_seconds_count"] == 1 and got["gesture_agent_cycle_seconds_sum"] == 27.5
    assert got['gesture_agent_cycle_seconds_bucket{le="30.0"}'] == 1
    assert got['gesture_agent_cycle_seconds_bucket{le="25.0"}'] == 0
    assert got["gesture_agent_cycles_abandoned_total"] == 1
    assert got['gesture_agent_anomalies_total{code="out_of_order"}'] == 1
    assert got["gesture_agent_geometry_alarms_total"] == 1
    assert got['gesture_agent_camera_drops_total{kind="frame_rejected"}'] == 1


def test_a_port_in_use_is_one_warning(caplog):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        m = Metrics()
        with caplog.at_level(logging.WARNING, logger="agent.plant.metrics"):
            assert not m.serve("127.0.0.1", taken.getsockname()[1])
    assert len(caplog.records) == 1 and "without metrics" in caplog.records[0].getMessage()
    m.write({"kind": "gesture", "label": 1})  # still counts, nobody scrapes
    m.close()


def test_parse_address():
    assert parse_address("127.0.0.1:9108") == ("127.0.0.1", 9108)
    for bad in ("9108", "host:", "host:99999", ":80"):
        with pytest.raises(ValueError, match="--metrics"):
            parse_address(bad)


def test_a_replay_is_scraped_while_it_runs(cycle_recording, tmp_path):
    port = free_port()
    proc = subprocess.Popen(
        agent_cmd("replay", str(cycle_recording), "--quiet", "--metrics", f"127.0.0.1:{port}"),
        cwd=ROOT,
        env=agent_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    last: dict[str, float] = {}
    try:
        while proc.poll() is None:
            with contextlib.suppress(OSError):
                last = _scrape(port)
            time.sleep(0.2)
    finally:
        _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert last["gesture_agent_frames_total"] > 100
    assert last['gesture_agent_stage_seconds_count{stage="perception"}'] > 100
    assert last['gesture_agent_stage_seconds_count{stage="recognition"}'] > 100
    assert last["gesture_agent_fps"] > 0
    assert last["gesture_agent_link_healthy"] == 1 and last["gesture_agent_board_armed"] == 1
    assert last['gesture_agent_imu_state{gesture_agent_imu_state="ok"}'] == 1
    assert sum(v for k, v in last.items() if k.startswith("gesture_agent_gestures_total")) >= 5
    assert sum(v for k, v in last.items() if k.startswith("gesture_agent_claw_opens_total")) >= 2


def test_counting_denials_leaves_every_interlock_decision_as_it_was():
    """The metrics see the interlock's decisions; they must never change one (default deny)."""
    from types import SimpleNamespace

    from agent.interlock import CLAWS, CONDITIONS, Interlock
    from tests.test_interlock import CFG, inputs

    plain = Interlock.from_config(CFG)
    watched = SimpleNamespace(
        perceiver=SimpleNamespace(process=lambda frame: None), interlock=Interlock.from_config(CFG)
    )
    m = Metrics()
    m.instrument(watched)
    expected = {}
    for claw in CLAWS:
        for failing in [None, *CONDITIONS]:
            kw = inputs(claw, **({failing: True} if failing else {}))
            a, b = plain.decide(**kw), watched.interlock.decide(**kw)
            assert a == b
            assert b.open_claws == (() if failing else (claw,))
            if failing not in (None, "gesture"):
                expected[(claw, failing)] = expected.get((claw, failing), 0) + 1
    got = {
        (s.labels["claw"], s.labels["reason"]): s.value
        for metric in m.registry.collect()
        if metric.name == "gesture_agent_claw_denials"
        for s in metric.samples
        if s.name.endswith("_total")
    }
    # the claw a take was for is counted with its first failed condition; the other claw's
    # "gesture" denial is not a denial of a take, and nothing is counted for it
    assert got == expected
