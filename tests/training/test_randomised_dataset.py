"""make_dataset --randomised: deterministic, each session with its own cell config, and the
training pipeline perceiving each session with that config."""

import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from agent.config import ConfigError, load_config
from agent.training import dataset

ROOT = Path(__file__).resolve().parents[2]
#: small frames keep the two renders of the determinism test to seconds
ARGS = ("--randomised", "2", "--quick", "--resolution", "160x120", "--jobs", "1")


def _make(out: Path) -> Path:
    r = subprocess.run(
        [sys.executable, "tools/make_dataset.py", "--out", str(out), *ARGS],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return out


def _digests(d: Path) -> dict:
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(d.iterdir())
        if p.name != "dataset.yaml"
    }


@pytest.fixture(scope="module")
def dr_tiny(tmp_path_factory) -> Path:
    return _make(tmp_path_factory.mktemp("dr") / "dr-tiny")


@pytest.mark.slow
def test_regenerates_bit_identically(dr_tiny, tmp_path):
    again = _make(tmp_path / "again")
    assert _digests(again) == _digests(dr_tiny)
    assert sorted(_digests(dr_tiny)) == ["dr01.garec", "dr01.yaml", "dr02.garec", "dr02.yaml"]
    a, b = (yaml.safe_load((d / "dataset.yaml").read_text()) for d in (dr_tiny, again))
    assert a["dataset_hash"] == b["dataset_hash"]
    assert a["recordings"] == b["recordings"]
    assert a["dataset_id"] == "workcell-dr-2-quick"


def test_each_session_has_its_own_cell(dr_tiny):
    m = yaml.safe_load((dr_tiny / "dataset.yaml").read_text())
    cfgs = [load_config(dr_tiny / r["config"]) for r in m["recordings"]]
    assert cfgs[0].camera != cfgs[1].camera and cfgs[0].bench != cfgs[1].bench
    for r, c in zip(m["recordings"], cfgs):
        assert (c.camera.width, c.camera.height) == (160, 120)  # the geometry it was rendered with
        assert r["cell"]["camera_height_m"] == pytest.approx(c.camera.position_m[2], abs=1e-4)
    # the hash covers the configs: a session trains on its recording and its cell
    assert (
        m["dataset_hash"]
        != hashlib.sha256("".join(r["sha256"] for r in m["recordings"]).encode()).hexdigest()
    )


def _head_error(session) -> float:
    found = session.postures["present"].astype(bool) & session.truth["visible"][:, 0]
    err = np.linalg.norm(session.postures["head_m"][found] - session.truth["points_m"][found, 0], axis=1)
    return float(np.median(err))


@pytest.mark.slow
def test_training_perceives_each_session_with_its_config(dr_tiny, tmp_path, monkeypatch):
    monkeypatch.setattr(dataset, "CACHE_DIR", tmp_path / "cache")
    own = dataset.load_sessions(dr_tiny, jobs=1, progress=False)
    base = load_config()
    for s in own:
        mine = load_config(dr_tiny / f"{s.worker_id}.yaml")
        assert s.config is not None
        assert s.config.camera == mine.camera and s.config.bench == mine.bench
        assert s.config.gun_rest_m == mine.gun_rest_m
        assert s.config.perception == base.perception  # tunables are the training config's
    # a session whose bench is far from the default cell's, perceived as if it were that cell
    # (the recording itself carries its camera pose; the bench and fixtures come from the config)
    far = [s for s in own if abs(s.config.bench.top_height_m - base.bench.top_height_m) > 0.05]
    assert far, "the tiny set should hold a session with a raised or lowered bench"
    blind = tmp_path / "blind"
    shutil.copytree(dr_tiny, blind)
    m = yaml.safe_load((blind / "dataset.yaml").read_text())
    m["recordings"] = [r for r in m["recordings"] if r["worker_id"] == far[0].worker_id]
    del m["recordings"][0]["config"]
    (blind / "dataset.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    (wrong,) = dataset.load_sessions(blind, jobs=1, progress=False)
    assert wrong.config is None
    assert _head_error(far[0]) < 0.06
    assert _head_error(wrong) > _head_error(far[0]) + 0.03


def test_changed_session_config_is_refused(dr_tiny, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(dr_tiny, bad)
    p = bad / "dr01.yaml"
    p.write_text(p.read_text().replace("top_height_m:", "top_height_m: 0.9 #"))
    m = yaml.safe_load((bad / "dataset.yaml").read_text())
    with pytest.raises(ConfigError, match="config_sha256"):
        dataset.session_config(bad, m["recordings"][0], load_config())
    m["recordings"][0]["config"] = "../dr01.yaml"
    with pytest.raises(ConfigError, match="beside the recording"):
        dataset.session_config(bad, m["recordings"][0], load_config())


def test_cycles_sets_every_randomised_sessions_length(tmp_path):
    out = tmp_path / "dr-one-cycle"
    r = subprocess.run(
        [sys.executable, "tools/make_dataset.py", "--out", str(out), "--randomised", "1", "--cycles", "1"]
        + ["--resolution", "160x120", "--jobs", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    m = yaml.safe_load((out / "dataset.yaml").read_text())
    assert m["dataset_id"] == "workcell-dr-1-cycles-1"
    # every cycle ends with the assembly put in the box, so one G5 per cycle
    assert m["gesture_counts"]["G5"] == 1


@pytest.mark.parametrize(
    "extra, message",
    [
        (("--quick", "--cycles", "3"), "--quick sets the cycles: no --cycles with --randomised --quick"),
        (("--workers", "3"), "--randomised draws its own workers: no --inspection or --workers"),
        (("--cycles", "0"), "--cycles must be >= 1, got 0"),
    ],
)
def test_randomised_options_that_conflict_are_refused_with_one_line(tmp_path, extra, message):
    r = subprocess.run(
        [sys.executable, "tools/make_dataset.py", "--out", str(tmp_path / "x"), "--randomised", "2", *extra],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1].endswith(message)
    assert not (tmp_path / "x" / "dataset.yaml").exists()
