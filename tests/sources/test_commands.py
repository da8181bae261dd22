"""``gesture-agent devices`` and ``record``: their functions, on fake SDKs and the virtual cell."""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import sys
import types

import numpy as np
import pytest
import yaml

from agent.config import load_config
from agent.errors import InputError
from agent.recording import RecordingReader
from agent.records import DepthFrame, ImuBatch, SourceItem
from agent.sources import CameraError
from agent.sources.commands import (
    MAX_CONSECUTIVE_ERRORS,
    cmd_devices,
    cmd_record,
    record_live,
)


def _args(**kw):
    base = {
        "config": None,
        "out": None,
        "seconds": None,
        "source": None,
        "serial": None,
        "port": None,
        "worker_id": None,
    }
    base.update(kw)
    return argparse.Namespace(**base)


@pytest.fixture
def fake_config(tmp_path, camera_cfg):
    """The bundled cell with the fake cameras' 64x48 camera."""
    data = load_config().to_dict()
    data["camera"] = {
        k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(camera_cfg).items()
    }
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _port(device, vid, pid, description, serial_number=""):
    return types.SimpleNamespace(
        device=device, vid=vid, pid=pid, description=description, serial_number=serial_number
    )


def test_devices_lists_cameras_missing_sdks_and_boards(plug, monkeypatch, capsys):
    plug("realsense", serial="823112060123", name="D435")
    plug("openni", serial="7")
    monkeypatch.setitem(sys.modules, "pyorbbecsdk", None)
    from serial.tools import list_ports

    monkeypatch.setattr(
        list_ports,
        "comports",
        lambda: [
            _port("/dev/ttyACM0", 0x2341, 0x0043, "Arduino Uno", "75833353035351F0E0A1"),
            _port("/dev/ttyUSB0", 0x1A86, 0x7523, "USB2.0-Serial"),
            _port("/dev/ttyS0", None, None, "n/a"),
        ],
    )
    assert cmd_devices(argparse.Namespace()) == 0
    out = capsys.readouterr().out.splitlines()
    assert "camera: realsense 823112060123 (Intel RealSense D435, firmware 5.16.0.1)" in out
    assert any(line.startswith("camera: openni 1d27/0601@1/7") for line in out)
    assert any(
        line.startswith("camera: the orbbec source needs pyorbbecsdk2: pip install --no-deps") for line in out
    )
    assert "board: /dev/ttyACM0 Arduino (2341:0043, serial 75833353035351F0E0A1)" in out
    assert "board: /dev/ttyUSB0 CH340 USB-serial (Arduino clone) (1a86:7523)" in out
    assert not any("ttyS0" in line for line in out)


def test_devices_says_when_nothing_is_there(fake_sdks, monkeypatch, capsys):
    from serial.tools import list_ports

    monkeypatch.setattr(list_ports, "comports", list)
    assert cmd_devices(argparse.Namespace()) == 0
    out = capsys.readouterr().out
    assert "camera: none found" in out and "board: no serial port looks like a board" in out


def test_record_the_virtual_cell_end_to_end(tmp_path, capsys):
    out = tmp_path / "virtual.garec"
    assert cmd_record(_args(out=str(out), seconds=0.5, source="virtual")) == 0
    said = capsys.readouterr().out
    with RecordingReader(out) as rec:
        n = len(rec)
        assert 3 <= n <= 9  # half a second at 15 fps, in real time (fewer on a loaded machine)
        assert [rec[k].frame.index for k in range(n)] == list(range(n))
        assert rec.meta["source"] == "virtual-cell" and rec.meta["cell"] == "virtual-workcell"
        first, last = rec[0], rec[n - 1]
        assert first.truth is not None and first.frame.depth_mm.shape == (240, 320)
        assert last.frame.t == pytest.approx((n - 1) / 15.0)
        assert len(rec.imu) > 20  # the screwgun's 100 Hz
    assert f"recorded {n} frames (0 dropped)" in said and str(out) in said


def test_record_a_fake_realsense_end_to_end(plug, fake_config, tmp_path, capsys):
    dev = plug("realsense", serial="RS0007", unit_mm=0.1)
    out = tmp_path / "rs.garec"
    assert (
        cmd_record(
            _args(config=str(fake_config), out=str(out), seconds=0.5, source="realsense", worker_id="W03")
        )
        == 0
    )
    said = capsys.readouterr().out
    with RecordingReader(out) as rec:
        n = len(rec)
        assert 5 <= n <= 32  # half a second at 60 fps
        m = rec.meta
        assert (m["source"], m["serial"], m["worker_id"]) == ("realsense", "RS0007", "W03")
        assert m["depth_scale_mm"] == pytest.approx(0.1) and m["sdk_version"] == "2.55.1"
        assert rec.camera_config.fx == 57.0 and rec.camera_config.width == 64
        from agent.config import config_from_dict

        assert config_from_dict(m["cell_config"]).camera.width == 64  # the whole cell, loadable
        assert np.array_equal(rec[n // 2].frame.depth_mm, np.rint(dev.raw() * 0.1).astype(np.uint16))
        t = np.array([rec[k].frame.t for k in range(n)])
        assert (np.diff(t) > 0).all()
    assert not dev.streaming  # the camera was closed
    assert f"recorded {n} frames" in said


class _Listed:
    """A scripted source: items, or exceptions to raise in their place."""

    def __init__(self, script, camera_cfg):
        self.script = list(script)
        self.camera_config = camera_cfg
        self.meta = {"source": "scripted"}

    def __iter__(self):
        return self

    def __next__(self):
        if not self.script:
            raise StopIteration
        x = self.script.pop(0)
        if callable(x):
            x = x()
        if isinstance(x, Exception):
            raise x
        return x


def _item(k, cam, t=None):
    return SourceItem(
        DepthFrame(k, k / 30.0 if t is None else t, np.full((cam.height, cam.width), 1500, np.uint16))
    )


class _Link:
    """Stands in for a BoardLink: each poll returns a batch of 3 IMU samples."""

    def __init__(self):
        self.n = 0

    def poll(self):
        k = np.arange(self.n, self.n + 3)
        self.n += 3
        host = 0.01 * k
        return ImuBatch(
            host + 100.0, host, k.astype(np.int64), np.zeros((3, 3), np.float32), np.zeros((3, 3), np.float32)
        )


def test_record_live_takes_the_board_imu_and_waits_out_camera_errors(tmp_path, camera_cfg):
    script = [
        _item(1, camera_cfg),
        CameraError("device fault (x); reconnecting"),
        _item(2, camera_cfg),
        _item(5, camera_cfg),
    ]
    warned = []
    res = record_live(_Listed(script, camera_cfg), tmp_path / "a.garec", link=_Link(), warn=warned.append)
    assert (res.frames, res.dropped, res.source_errors, res.imu_samples) == (3, 2, 1, 9)
    assert warned == ["device fault (x); reconnecting"]
    with RecordingReader(tmp_path / "a.garec") as rec:
        assert len(rec) == 3 and [rec[k].frame.index for k in range(3)] == [1, 2, 5]
        assert len(rec.imu) == 9 and rec.imu.counter.tolist() == list(range(9))
        assert rec.meta["worker_id"] == "unknown" and rec.meta["source"] == "scripted"


def test_record_live_gives_up_after_consecutive_errors_keeping_the_frames(tmp_path, camera_cfg):
    script = [_item(1, camera_cfg), _item(2, camera_cfg)] + [CameraError("gone")] * MAX_CONSECUTIVE_ERRORS
    with pytest.raises(
        CameraError, match=f"failed {MAX_CONSECUTIVE_ERRORS} times in a row; recording stopped after 2"
    ):
        record_live(_Listed(script, camera_cfg), tmp_path / "b.garec", warn=lambda line: None)
    with RecordingReader(tmp_path / "b.garec") as rec:
        assert len(rec) == 2


def test_record_live_stops_cleanly_on_a_signal(tmp_path, camera_cfg):
    def interrupt():
        os.kill(os.getpid(), signal.SIGINT)
        return _item(3, camera_cfg)

    script = [_item(1, camera_cfg), _item(2, camera_cfg), interrupt] + [
        _item(k, camera_cfg) for k in range(4, 9)
    ]
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN when the suite runs in a background job
    res = record_live(_Listed(script, camera_cfg), tmp_path / "c.garec")
    assert res.stopped_by_signal and res.frames == 3
    with RecordingReader(tmp_path / "c.garec") as rec:
        assert len(rec) == 3 and not rec.truncated
    assert signal.getsignal(signal.SIGINT) is before  # the caller's handler is given back


def test_record_live_with_no_frame_at_all_is_an_error(tmp_path, camera_cfg):
    with pytest.raises(CameraError, match="no frame came from the camera"):
        record_live(_Listed([], camera_cfg), tmp_path / "d.garec")
    assert not (tmp_path / "d.garec").exists()


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"seconds": 0.0}, r"^--seconds: must be within \(0, 86400\], got 0.0$"),
        ({"seconds": float("nan")}, r"^--seconds: must be within"),
        ({"source": "recording"}, r"^source.kind: recording; record reads a camera"),
        ({"source": "virtual", "port": "/dev/ttyACM0"}, r"^--port: the virtual cell brings its own IMU"),
    ],
)
def test_record_refuses_bad_arguments_in_one_line(kw, match, tmp_path):
    with pytest.raises(InputError, match=match):
        cmd_record(_args(out=str(tmp_path / "x.garec"), **kw))


def test_record_never_overwrites(tmp_path):
    out = tmp_path / "keep.garec"
    out.write_bytes(b"precious")
    with pytest.raises(InputError, match="exists; a recording is never overwritten"):
        cmd_record(_args(out=str(out), seconds=1.0, source="virtual"))
    assert out.read_bytes() == b"precious"


def test_record_a_missing_camera_is_a_camera_error(fake_sdks, fake_config, tmp_path):
    with pytest.raises(CameraError, match="^realsense: no RealSense camera found"):
        cmd_record(
            _args(config=str(fake_config), out=str(tmp_path / "x.garec"), seconds=1.0, source="realsense")
        )
    assert not (tmp_path / "x.garec").exists()


def test_record_seconds_count_from_the_first_frame(tmp_path, camera_cfg):
    now = [0.0]

    def after(dt, k):
        def step():
            now[0] += dt
            return _item(k, camera_cfg)

        return step

    # the camera takes 5 s to deliver its first frame (warm-up), then one every 0.125 s
    script = [after(5.0, 1)] + [after(0.125, k) for k in range(2, 40)]
    res = record_live(_Listed(script, camera_cfg), tmp_path / "e.garec", seconds=1.0, clock=lambda: now[0])
    assert res.frames == 9 and res.wall_s == 1.0
