"""The gesture-agent command: check, calibrate, sim (the demo and faults are in tests/online)."""

import os
import subprocess
import sys
from pathlib import Path

import yaml

from agent.config import load_config

ROOT = Path(__file__).resolve().parent.parent


def _run(*args, timeout=120):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-m", "agent", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_check_reports_config_and_model_one_line_each():
    r = _run("check")
    assert r.returncode == 0, r.stdout + r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines[0].startswith("config ok:") and lines[1] == "camera view ok: workers 1.50-2.00 m tall"
    assert lines[2].startswith("model ok:") and lines[3].startswith("board: not checked")


def test_check_fails_on_a_camera_that_does_not_see_the_workers_head(tmp_path):
    import yaml

    from agent.config import load_config
    from agent.sim.cells import moved_camera

    away = moved_camera(load_config(), shift_m=(0.0, 0.02, -0.46), tilt_deg=9.5, roll_deg=5.0, yaw_deg=-12.0)
    path = tmp_path / "away.yaml"
    path.write_text(yaml.safe_dump(away.to_dict(), sort_keys=False))
    r = _run("check", "--config", str(path))
    assert r.returncode == 1
    errors = [line for line in r.stderr.splitlines() if line.startswith("camera view error:")]
    assert len(errors) == 1 and "does not see a 1.50 m worker's head" in errors[0]


def test_check_fails_on_a_bad_model_dir(tmp_path):
    (tmp_path / "manifest.yaml").write_text("format: nope\n")
    r = _run("check", "--model", str(tmp_path))
    assert r.returncode == 1
    assert any(line.startswith("model error:") for line in r.stderr.splitlines())


def test_check_fails_on_an_absent_board():
    r = _run("check", "--port", "/dev/does-not-exist", "--timeout", "0.5")
    assert r.returncode == 1
    assert any(line.startswith("board error:") for line in r.stderr.splitlines())


def test_calibrate_writes_a_config_that_loads(tmp_path):
    out = tmp_path / "cell.yaml"
    r = _run("calibrate", "--frames", "5", "--out", str(out))
    assert r.returncode == 0, r.stderr
    cfg = load_config(out)
    ref = load_config()
    assert abs(cfg.bench.top_height_m - ref.bench.top_height_m) < 0.01
    assert abs(cfg.camera.tilt_deg - ref.camera.tilt_deg) < 0.5
    assert yaml.safe_load(out.read_text())["format_version"] == 1


def test_sim_records_a_session(tmp_path):
    rec = tmp_path / "s.garec"
    r = _run("sim", "--cycles", "1", "--worker", "2", "--out", str(rec))
    assert r.returncode == 0, r.stderr
    assert "rendered" in r.stdout and rec.stat().st_size > 100_000
    r = _run("sim", "--worker", "9")
    assert r.returncode == 2 and "--worker must be within 1..7" in r.stderr


def test_a_replay_without_truth_counts_what_the_agent_did_instead_of_zeros(tmp_path):
    import json

    rec = tmp_path / "s.garec"
    assert _run("sim", "--cycles", "1", "--worker", "2", "--out", str(rec)).returncode == 0
    # cut mid-session: the truth's segments (written at the end) are lost, as a real recording has none
    cut = tmp_path / "cut.garec"
    raw = rec.read_bytes()
    cut.write_bytes(raw[: len(raw) // 2])
    log = tmp_path / "events.jsonl"
    r = _run("--quiet", "--log", str(log), "replay", str(cut), "--fast", timeout=300)
    assert r.returncode == 1 and "read only part of the recording" in r.stderr, r.stderr
    events = [json.loads(line) for line in log.read_text().splitlines()]
    n_gestures = sum(e["kind"] == "gesture" for e in events)
    opens = [e["claw"] for e in events if e["kind"] == "claw_open"]
    assert n_gestures > 0 and opens
    assert f"gestures: {n_gestures} recognised (no truth to score them against)" in r.stdout
    assert (
        f"claws: {opens.count('right')} right and {opens.count('left')} left opened (not judged: no truth)"
        in r.stdout
    )
