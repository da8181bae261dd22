"""What the commands share: their options, loading the inputs, and the run summary."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from agent.online import DEFAULT_SPOTTER, SPOTTERS


class StoppedEarly(Exception):
    """A replay or run that ended before its source did; the message says why and how far."""


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text[:300] if text else type(exc).__name__


def resolution(text: str | None):
    if not text:
        return None
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"resolution must look like 640x480, got {text!r}") from None
    return w, h


def agent_options(p, demo: bool = False, top: bool = False) -> None:
    """Options of the agent's commands. Given before the command (``top``) they are the defaults;
    given after it, they win: ``gesture-agent run --config cell.yaml`` and
    ``gesture-agent --config cell.yaml run`` mean the same."""

    def default(value):
        return value if top else argparse.SUPPRESS

    p.add_argument(
        "--config", default=default(None), help="cell config YAML (default: the bundled models/cell.yaml)"
    )
    p.add_argument("--model", default=default(None), help="model directory (default: models/default)")
    p.add_argument("--log", default=default(None), help="append one JSON object per event to this file")
    p.add_argument(
        "--spotter",
        choices=SPOTTERS,
        default=default(DEFAULT_SPOTTER),
        help="continuous recognition method (segmental: semi-Markov decoding with gesture durations)",
    )
    p.add_argument("--quiet", action="store_true", default=default(False), help="no live status line")
    p.add_argument(
        "--metrics",
        default=default(None),
        metavar="HOST:PORT",
        help="serve Prometheus metrics (e.g. 127.0.0.1:9108)",
    )
    p.add_argument(
        "--state-dir",
        default=default(None),
        help="keep the cycle state (and the MQTT spool) here; default: systemd's $STATE_DIRECTORY",
    )
    p.add_argument(
        "--worker",
        default=default(None),
        help="who works at the cell (for the reports; with label --import: the labels' worker)",
    )
    p.add_argument("--shift", default=default(None), help="the shift's name (default: from the clock)")
    if demo:
        p.add_argument("--cycles", type=int, default=default(2), help="assembly cycles of the virtual worker")
        p.add_argument(
            "--fast",
            action="store_true",
            default=default(False),
            help="as fast as the machine goes, not the camera's pace",
        )
        p.add_argument(
            "--forever", action="store_true", default=default(False), help="keep going until Ctrl-C"
        )


def load_config(path):
    from agent.config import load_config

    return load_config(path)


def load_model(path):
    from agent import models_dir
    from agent.recognition.model_files import load_model

    path = Path(path) if path else models_dir() / "default"
    return load_model(path)


def open_recording(path):
    from agent.recording import RecordingReader

    rec = RecordingReader(path, warn=False)
    for line in recording_problems(rec):
        print(f"gesture-agent: warning: {line}", file=sys.stderr)
    return rec


def recording_problems(rec) -> list[str]:
    """The reader's one line on the damage it found (it skips damaged chunks and reads on)."""
    report = rec.damage_report() if hasattr(rec, "damage_report") else None
    return [f"{rec.path.name}: {report}"] if report else []


def check_complete(res, source, what: str) -> None:
    """Raise :class:`StoppedEarly` when the loop or the source lost frames."""
    total = len(source) if hasattr(source, "__len__") else None
    if res.stopped_by_signal:
        return
    if res.stop_reason:
        of = f" of {total}" if total is not None else ""
        raise StoppedEarly(f"{what} stopped early after {res.n_frames}{of} frames: {res.stop_reason}")
    problems = recording_problems(source) if hasattr(source, "path") else []
    if problems:
        raise StoppedEarly(f"{what} read only part of the recording ({res.n_frames} frames): {problems[0]}")


def summary(out: dict, log) -> None:
    """The run's lines for the operator. ``out["score"]`` is None where there is no truth to
    score against (the live cell, a real recording, a recording cut before its segments): then
    what the agent did is counted, not judged."""
    res, score, agent = out["result"], out["score"], out["agent"]
    a = agent.assembly
    print(
        f"{res.n_frames} frames in {res.wall_s:.1f} s ({res.fps:.0f} frames/s); "
        f"{a.n_cycles_complete} assembly cycle(s) complete, {a.n_cycles_aborted} abandoned"
    )
    if score is None:
        by_claw = {c: sum(1 for o in agent.claw_opens if o["claw"] == c) for c in ("right", "left")}
        print(f"gestures: {len(agent.gestures)} recognised (no truth to score them against)")
        print(f"claws: {by_claw['right']} right and {by_claw['left']} left opened (not judged: no truth)")
    else:
        s = score.summary()
        print(
            f"gestures: {s['n_events']} recognised, {s['n_true_gestures']} performed, {s['n_matched']} "
            f"matched within 0.3 s (precision {100 * s['event_precision']:.0f} %, "
            f"recall {100 * s['event_recall']:.0f} %)"
        )
        lat = s["open_latency_median_ms"]
        print(
            f"claws: {s['correct_opens']} opened with the hand under the claw, {s['wrong_opens']} wrong, "
            f"{s['missed_opens']} of {s['takes']} takes not opened"
            + (f"; median {lat:.0f} ms after the hand arrived" if lat == lat else "")
        )
    c = agent.counters
    if c.get("fused_depth_only") or c.get("frames_corrupt") or c.get("frames_out_of_order"):
        print(
            f"degraded: {c.get('fused_depth_only', 0)} gesture(s) decided without IMU, "
            f"{c.get('frames_corrupt', 0)} corrupt and {c.get('frames_out_of_order', 0)} out-of-order frame(s) dropped"
        )
    for alarm in getattr(agent.motion, "alarms", []):
        print(f"gesture-agent: warning: gun IMU: {' '.join(alarm.message.split())[:300]}", file=sys.stderr)
    if c.get("imu_batches_rejected"):
        print(
            f"gesture-agent: warning: {c['imu_batches_rejected']} malformed IMU batch(es) rejected",
            file=sys.stderr,
        )
    stats = agent.board.stats() if hasattr(agent.board, "stats") else {}
    shown = (
        "n_bad_frames",
        "n_rejected_frames",
        "n_lost_frames",
        "n_duplicate_frames",
        "n_arm_failures",
        "n_port_errors",
        "n_internal_errors",
        "n_reconnects",
    )
    noisy = {k: v for k, v in stats.items() if v and k in shown}
    if noisy:
        print("board link: " + ", ".join(f"{v} {k[2:].replace('_', ' ')}" for k, v in noisy.items()))
    if log:
        print(f"events logged to {log}")


def shutdown_link(link) -> None:
    """Close both claws (best effort: the firmware closes them anyway once heartbeats stop), then the port."""
    try:
        link.close_all()
        link.poll()
    except Exception:
        pass
    link.close()
