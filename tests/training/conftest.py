import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from agent.training import dataset

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def quick_dataset(tmp_path_factory) -> Path:
    """The quick virtual-cell dataset (2 workers x 2 cycles), with its truth."""
    out = tmp_path_factory.mktemp("data") / "wc-quick"
    r = subprocess.run(
        [sys.executable, "tools/make_dataset.py", "--out", str(out), "--quick", "--jobs", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return out


@pytest.fixture(scope="session")
def perception_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def cached(perception_cache):
    """Perception cached in ``perception_cache``, in this process and in pool processes."""
    mp = pytest.MonkeyPatch()
    mp.setattr(dataset, "CACHE_DIR", perception_cache)
    mp.setenv("GESTURE_AGENT_CACHE", str(perception_cache))
    yield
    mp.undo()


@pytest.fixture(scope="module")
def tool():
    """tools/train_offline.py as a module (its ``main`` takes argv)."""
    spec = importlib.util.spec_from_file_location("train_offline", ROOT / "tools" / "train_offline.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def inspection_dataset(tmp_path_factory) -> Path:
    """The quick dataset's two workers, two cycles each, inspecting the assembly (G6) in every cycle."""
    out = tmp_path_factory.mktemp("data") / "wc-inspection"
    r = subprocess.run(
        [
            sys.executable,
            "tools/make_dataset.py",
            "--out",
            str(out),
            "--quick",
            "--inspection",
            "1",
            "--jobs",
            "1",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return out


@pytest.fixture(scope="session")
def cfg_default():
    from agent.config import load_config

    return load_config()
