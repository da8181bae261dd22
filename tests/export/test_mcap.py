"""gesture-agent export --mcap, read back with the mcap reader."""

import base64
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from agent.errors import InputError
from agent.recording import RecordingReader

ROOT = Path(__file__).resolve().parents[2]
N_FRAMES = 60


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from agent.config import load_config
    from agent.recording import RecordingWriter
    from agent.sim import VirtualCell, make_workers

    path = tmp_path_factory.mktemp("rec") / "short.garec"
    cell = VirtualCell(load_config(), make_workers(1, seed=7)[0], n_cycles=1, seed=5)
    with RecordingWriter(path, cell.camera_config, dict(cell.meta), chunk_frames=16) as w:
        for k in range(N_FRAMES):
            w.add(cell.item(k))
    return path


def test_export_writes_foxglove_channels_with_the_recordings_times(recording, tmp_path):
    out = tmp_path / "out.mcap"
    r = subprocess.run(
        [sys.executable, "-m", "agent", "export", str(recording), "--mcap", str(out)],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    rec = RecordingReader(recording)
    items = list(rec)
    frame_ns = [int(round(it.frame.t * 1e9)) for it in items]
    imu_ns = [int(round(t * 1e9)) for it in items for t in it.imu.host_t]
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {s.id: s for s in summary.schemas.values()}
        channels = {c.topic: c for c in summary.channels.values()}
        assert {t: schemas[c.schema_id].name for t, c in channels.items()} == {
            "/camera/depth": "foxglove.RawImage",
            "/camera/calibration": "foxglove.CameraCalibration",
            "/agent/perception": "foxglove.ImageAnnotations",
            "/agent/log": "foxglove.Log",
            "/imu": "gesture_agent.ImuSample",
        }
        assert all(
            s.encoding == "jsonschema" and json.loads(s.data)["title"] == s.name for s in schemas.values()
        )
        assert all(c.message_encoding == "json" for c in channels.values())
        by_topic: dict[str, list] = {t: [] for t in channels}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            by_topic[channel.topic].append((message.log_time, json.loads(message.data)))
    counts = summary.statistics.channel_message_counts
    assert counts[channels["/camera/depth"].id] == N_FRAMES
    assert {t: len(v) for t, v in by_topic.items()} == {
        "/camera/depth": N_FRAMES,
        "/camera/calibration": N_FRAMES,
        "/agent/perception": N_FRAMES,
        "/agent/log": len(by_topic["/agent/log"]),
        "/imu": len(imu_ns),
    }
    assert len(imu_ns) > N_FRAMES  # the gun's IMU runs faster than the camera
    assert [t for t, _ in by_topic["/camera/depth"]] == frame_ns
    assert [t for t, _ in by_topic["/imu"]] == imu_ns
    # the image is the recording's depth, 16UC1 little-endian millimetres, stamped with its time
    t0, img = by_topic["/camera/depth"][7]
    assert img["encoding"] == "16UC1" and img["step"] == 2 * img["width"]
    depth = np.frombuffer(base64.b64decode(img["data"]), "<u2").reshape(img["height"], img["width"])
    assert np.array_equal(depth, items[7].frame.depth_mm)
    assert img["timestamp"]["sec"] * 10**9 + img["timestamp"]["nsec"] == t0
    cal = by_topic["/camera/calibration"][0][1]
    cam = rec.camera_config
    assert cal["K"] == [cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0]
    # the worker is in view: the head and both hands are annotated on most frames, inside the image
    circles = [len(m["circles"]) for _, m in by_topic["/agent/perception"]]
    assert sum(c == 3 for c in circles) > N_FRAMES // 2
    for _, m in by_topic["/agent/perception"]:
        for c in m["circles"]:
            assert 0 <= c["position"]["x"] < cam.width and 0 <= c["position"]["y"] < cam.height
    rec.close()


def test_without_the_mcap_package_the_error_names_the_extra(monkeypatch, recording, tmp_path):
    from agent.export import mcap_file

    monkeypatch.setitem(sys.modules, "mcap.writer", None)
    with pytest.raises(InputError, match=r"gesture-agent\[mcap\]"):
        mcap_file.export_mcap(None, tmp_path / "x.mcap", None, None, "segmental")
    assert not (tmp_path / "x.mcap").exists()


def test_gestures_are_info_and_alarms_warnings_in_the_log_channel():
    from agent.export.foxglove import LOG_INFO, LOG_WARNING
    from agent.export.mcap_file import _log_message

    g = _log_message(
        {"kind": "gesture", "t": 3.5, "label": 4, "t_start": 2.0, "t_end": 3.5, "fused": "paper"}, 3.5
    )
    assert (
        g["level"] == LOG_INFO
        and g["message"].startswith("gesture G4")
        and g["name"] == "gesture-agent/gesture"
    )
    assert g["timestamp"] == {"sec": 3, "nsec": 500_000_000}
    added = _log_message({"kind": "gesture", "t": 4.0, "label": 6}, 4.0)
    assert added["message"].startswith("gesture G6 ")
    junk = _log_message({"kind": "gesture", "t": 4.0, "label": 99}, 4.0)
    assert junk["message"].startswith("gesture ? ")
    a = _log_message({"kind": "alarm", "t": 9.0, "alarm": "geometry", "what": "camera moved"}, 9.0)
    assert a["level"] == LOG_WARNING and "camera moved" in a["message"]
