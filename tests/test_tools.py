"""The workstation tools run end to end on the quick dataset (what CI can afford)."""

import os
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent


def _tool(*args, timeout=600):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout
    )


def test_make_dataset_quick_and_render_stills(tmp_path):
    out = tmp_path / "wc-quick"
    r = _tool("tools/make_dataset.py", "--out", str(out), "--quick", "--jobs", "1")
    assert r.returncode == 0, r.stderr[-2000:]
    m = yaml.safe_load((out / "dataset.yaml").read_text())
    assert m["dataset_id"] == "workcell-7-quick" and m["n_workers"] == 2
    assert m["gesture_counts"] == {"G1": 4, "G2": 8, "G3": 8, "G4": 8, "G5": 4}
    assert all((out / rec["file"]).stat().st_size > 0 for rec in m["recordings"])
    import numba
    import numpy

    assert m["environment"]["numpy"] == numpy.__version__ and m["environment"]["numba"] == numba.__version__
    stills = tmp_path / "stills"
    r = _tool(
        "tools/render_recording.py", str(out / "w1.garec"), "--stills", str(stills), "--labels", "1", "4"
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert sorted(p.name for p in stills.iterdir()) == ["w1_G1.png", "w1_G4.png"]


def test_make_dataset_of_other_people_names_their_seed(tmp_path):
    out = tmp_path / "dev"
    r = _tool("tools/make_dataset.py", "--out", str(out), "--seed", "4343", "--workers", "1", "--cycles", "1")
    assert r.returncode == 0, r.stderr[-2000:]
    m = yaml.safe_load((out / "dataset.yaml").read_text())
    assert m["dataset_id"] == "workcell-7-seed4343" and m["seed"] == 4343 and m["n_workers"] == 1
    assert [rec["n_cycles"] for rec in m["recordings"]] == [1]
    assert m["recordings"][0]["seed"] == 434300


def test_make_dataset_scales_its_workers_to_a_stature(tmp_path):
    out = tmp_path / "tall"
    args = ("tools/make_dataset.py", "--out", str(out), "--seed", "4343", "--workers", "2", "--cycles", "1")
    r = _tool(*args, "--stature", "1.95")
    assert r.returncode == 0, r.stderr[-2000:]
    m = yaml.safe_load((out / "dataset.yaml").read_text())
    assert m["dataset_id"] == "workcell-7-seed4343-stature-1.95" and m["stature_m"] == 1.95
    assert [rec["stature_m"] for rec in m["recordings"]] == [1.95, 1.95]
    before = (out / "dataset.yaml").read_text()
    bad = _tool(*args, "--stature", "2.5")
    assert bad.returncode != 0 and "--stature must be within 1.4..2.1 m, got 2.5" in bad.stderr
    assert (out / "dataset.yaml").read_text() == before


def test_make_dataset_moves_its_camera_and_the_recording_carries_it(tmp_path):
    from agent.recording import RecordingReader

    out = tmp_path / "cam"
    args = ("tools/make_dataset.py", "--out", str(out), "--seed", "4343", "--workers", "1", "--cycles", "1")
    r = _tool(*args, "--camera-height", "2.4")
    assert r.returncode == 0, r.stderr[-2000:]
    m = yaml.safe_load((out / "dataset.yaml").read_text())
    assert m["dataset_id"] == "workcell-7-seed4343-camera-2.40"
    assert m["config"]["camera"]["position_m"][2] == 2.4
    with RecordingReader(out / "w1.garec") as rec:
        assert rec.camera_config.position_m[2] == 2.4
    bad = _tool(*args, "--camera-height", "0.5")
    assert bad.returncode != 0 and "--camera-height 0.5: camera.position_m" in bad.stderr


def test_bench_perception_on_the_rough_cell_keeps_the_plain_cells_figures(tmp_path):
    import json

    from agent.sim.realism import Realism

    out = tmp_path / "perception.json"
    out.write_text(json.dumps({"hand_err_p95_m": 0.07, "meta": {"n_frames": 1}}))
    r = _tool("tools/bench_perception.py", "--realism", "rough", "--quick", "--json", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(out.read_text())
    assert res["hand_err_p95_m"] == 0.07 and res["meta"] == {"n_frames": 1}
    rough = res["rough_cell"]
    assert rough["realism"] == Realism.parse("rough").to_dict()
    assert rough["n_frames"] == 80 and rough["workers"] == [0, 1]
    assert 0 < rough["hand_err_median_m"] <= rough["hand_err_p95_m"] < 1.0


def test_bench_fusions_cell_imu_sessions_run_the_gun_detector(monkeypatch):
    import numpy as np

    from agent.config import load_config
    from agent.records import ImuBatch
    from agent.sim import VirtualCell, workcell7
    from agent.training import dataset

    monkeypatch.syspath_prepend(str(ROOT / "tools"))
    import bench_fusion

    cell = VirtualCell(load_config(), workcell7().workers()[0], n_cycles=1, seed=5)
    s = cell.imu
    session = bench_fusion.CellImuSession(
        "w1",
        np.arange(cell.n_frames) / cell.fps,
        {},
        ImuBatch(s.board_t, s.host_t, s.counter, s.accel_mps2, s.gyro_rps),
        s.sensor,
    )
    det = dataset.session_gun_detector(session)
    assert det.decided_until_s > 0.5 * session.t[-1]
