"""A recording, with what the agent perceived and decided, as an MCAP file for Foxglove or Lichtblick.

Channels (JSON messages, Foxglove's well-known schemas, :mod:`agent.export.foxglove`):

=======================  ============================  ===========================================
topic                    schema                        what
=======================  ============================  ===========================================
``/camera/depth``        ``foxglove.RawImage``         the depth frame, ``16UC1`` in millimetres
``/camera/calibration``  ``foxglove.CameraCalibration``  the pinhole model, with every frame
``/agent/perception``    ``foxglove.ImageAnnotations``   head and hands where the agent saw them
``/agent/log``           ``foxglove.Log``              gestures, claw opens, cycle events, alarms
``/imu``                 ``gesture_agent.ImuSample``   each screwgun IMU sample
=======================  ============================  ===========================================

Log times are the recording's clock in nanoseconds (a frame's capture time, an IMU sample's
receive time, an event's time). The agent runs without a board, as ``replay`` would without
claws: what it recognises is what the log channel shows.
"""

from __future__ import annotations

import base64
import json
import math
from pathlib import Path

import numpy as np

from agent.errors import InputError
from agent.export.foxglove import LOG_INFO, LOG_WARNING, schema_bytes, stamp

#: the depth camera's frame in Foxglove (images and annotations are drawn in it)
CAMERA_FRAME = "depth_camera"
#: topic -> schema
CHANNELS = {
    "/camera/depth": "foxglove.RawImage",
    "/camera/calibration": "foxglove.CameraCalibration",
    "/agent/perception": "foxglove.ImageAnnotations",
    "/agent/log": "foxglove.Log",
    "/imu": "gesture_agent.ImuSample",
}
#: events shown at WARNING in the log channel; every other event is INFO
WARNING_KINDS = ("alarm", "anomaly", "cycle_timeout", "cycle_abandoned", "frame_rejected", "imu_rejected")
#: marker colours (RGBA in [0, 1]) and sizes (pixels) of the perceived points
HEAD_COLOR = {"r": 1.0, "g": 0.8, "b": 0.0, "a": 1.0}
HAND_COLOR = {
    "left": {"r": 0.2, "g": 0.6, "b": 1.0, "a": 1.0},
    "right": {"r": 1.0, "g": 0.3, "b": 0.3, "a": 1.0},
}
MARKER_DIAMETER_PX = 10.0


class McapUnavailable(InputError):
    """export --mcap without the mcap package."""


def _mcap_writer():
    try:
        from mcap.writer import Writer
    except ImportError:
        raise McapUnavailable(
            "--mcap: the mcap package is not installed (pip install 'gesture-agent[mcap]')"
        ) from None
    return Writer


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _calibration(cam, t: float) -> dict:
    return {
        "timestamp": stamp(t),
        "frame_id": CAMERA_FRAME,
        "width": cam.width,
        "height": cam.height,
        "distortion_model": "plumb_bob",
        "D": [0.0, 0.0, 0.0, 0.0, 0.0],
        "K": [cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0],
        "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "P": [cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }


def _annotations(camera, posture, t: float) -> dict:
    circles, texts = [], []
    if posture is not None:
        marks = [
            ("head", posture.head_found, posture.head_m, HEAD_COLOR),
            ("left hand", posture.left_found, posture.left_hand_m, HAND_COLOR["left"]),
            ("right hand", posture.right_found, posture.right_hand_m, HAND_COLOR["right"]),
        ]
        for name, found, point, color in marks:
            if not found or not np.all(np.isfinite(point)):
                continue
            uv, z = camera.project(np.asarray(point, float))
            if not (z > 0 and np.all(np.isfinite(uv))):
                continue
            pos = {"x": float(uv[0]), "y": float(uv[1])}
            circles.append(
                {
                    "timestamp": stamp(t),
                    "position": pos,
                    "diameter": MARKER_DIAMETER_PX,
                    "thickness": 2.0,
                    "fill_color": {**color, "a": 0.3},
                    "outline_color": color,
                }
            )
            texts.append(
                {
                    "timestamp": stamp(t),
                    "position": {"x": pos["x"] + MARKER_DIAMETER_PX, "y": pos["y"]},
                    "text": name + (" (merged)" if posture.hands_merged and "hand" in name else ""),
                    "font_size": 10.0,
                    "text_color": color,
                    "background_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.5},
                }
            )
    return {"circles": circles, "points": [], "texts": texts}


def _log_message(event: dict, t: float) -> dict:
    kind = str(event.get("kind", "event"))
    details = {k: v for k, v in event.items() if k not in ("kind", "t")}
    if kind == "gesture":
        from agent.records import gesture_name

        name = gesture_name(event.get("label"))
        text = f"gesture {name} ({event.get('t_start', '?')} s - {event.get('t_end', '?')} s, {event.get('fused', '')})"
    else:
        text = f"{kind}: {json.dumps(details, default=str)[:500]}"
    return {
        "timestamp": stamp(t),
        "level": LOG_WARNING if kind in WARNING_KINDS else LOG_INFO,
        "message": text,
        "name": f"gesture-agent/{kind}",
        "file": "",
        "line": 0,
    }


class _Collect:
    def __init__(self) -> None:
        self.events: list[dict] = []

    def write(self, event: dict) -> None:
        self.events.append(event)


def export_mcap(rec, out: str | Path, cfg, model, spotter: str) -> dict[str, int]:
    """Write ``rec`` (a RecordingReader) with the agent's perception and events to ``out``;
    returns the message count of each topic."""
    Writer = _mcap_writer()
    from agent.geometry import Camera
    from agent.online.runtime import CellAgent, EventLog

    cfg = cfg.with_camera(rec.camera_config)
    camera = Camera.from_config(rec.camera_config)
    collect = _Collect()
    agent = CellAgent(cfg, model, None, spotter=spotter, log=EventLog(None, [collect]))
    counts = dict.fromkeys(CHANNELS, 0)
    last_t = 0.0
    with open(out, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="gesture-agent")
        ids = {}
        for topic, schema in CHANNELS.items():
            sid = w.register_schema(name=schema, encoding="jsonschema", data=schema_bytes(schema))
            ids[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)

        def put(topic: str, t: float, msg: dict) -> None:
            w.add_message(ids[topic], log_time=_ns(t), data=json.dumps(msg).encode(), publish_time=_ns(t))
            counts[topic] += 1

        def flush_events(t_default: float) -> None:
            for ev in collect.events:
                t = ev.get("t")
                ok = isinstance(t, (int, float)) and math.isfinite(t) and t >= 0
                te = float(t) if ok else t_default  # type: ignore[arg-type]
                put("/agent/log", te, _log_message(ev, te))
            collect.events.clear()

        for item in rec:
            frame = item.frame
            t = float(frame.t)
            if not (math.isfinite(t) and t >= 0):
                continue
            last_t = max(last_t, t)
            depth = np.ascontiguousarray(frame.depth_mm, dtype="<u2")
            h, wd = depth.shape
            put(
                "/camera/depth",
                t,
                {
                    "timestamp": stamp(t),
                    "frame_id": CAMERA_FRAME,
                    "width": int(wd),
                    "height": int(h),
                    "encoding": "16UC1",
                    "step": int(wd) * 2,
                    "data": base64.b64encode(depth.tobytes()).decode(),
                },
            )
            put("/camera/calibration", t, _calibration(camera, t))
            imu = item.imu
            for k in range(len(imu)):
                ts = float(imu.host_t[k])
                if not (math.isfinite(ts) and ts >= 0):
                    continue
                a, g = imu.accel_mps2[k], imu.gyro_rps[k]
                put(
                    "/imu",
                    ts,
                    {
                        "timestamp": stamp(ts),
                        "board_t": float(imu.board_t[k]),
                        "accel": {"x": float(a[0]), "y": float(a[1]), "z": float(a[2])},
                        "gyro": {"x": float(g[0]), "y": float(g[1]), "z": float(g[2])},
                    },
                )
            report = agent.process(item)
            put("/agent/perception", t, _annotations(camera, report.posture, t))
            flush_events(t)
        agent.finish(last_t)
        flush_events(last_t)
        w.finish()
    return counts
