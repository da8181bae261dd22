"""The seed paper's configuration (tools/train_offline.py --config paper) trains a model the agent
loads: its gesture HMMs (4 states) are smaller than the spotter's usual filler."""

import importlib.util
from pathlib import Path

import pytest

from agent.recognition.model_files import load_model
from agent.training import dataset
from agent.training.configs import PAPER, SPOTTING_NULL_STATES

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def cached(perception_cache):
    mp = pytest.MonkeyPatch()
    mp.setattr(dataset, "CACHE_DIR", perception_cache)
    mp.setenv("GESTURE_AGENT_CACHE", str(perception_cache))
    yield
    mp.undo()


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("train_offline", ROOT / "tools" / "train_offline.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _filler_states(model) -> dict:
    seg = model.extras["spotting"]["segmental"]
    return {k: len(seg[k]["startprob"]) for k in ("null_hmm", "hold_hmm")}


def test_the_paper_configuration_trains_a_model_the_agent_loads(quick_dataset, cached, tool, tmp_path):
    out = tmp_path / "paper"
    assert (
        tool.main(["--data", str(quick_dataset), "--out", str(out), "--config", "paper", "--jobs", "1"]) == 0
    )
    m = load_model(out)  # builds the segmental spotter over the classifier's HMMs
    assert m.provenance.training_config["configuration"] == "paper"
    assert m.provenance.training_config["spec"] == PAPER
    assert (m.classifier.bank_.n_states, m.classifier.bank_.n_symbols) == (4, 15)
    assert PAPER["n_states"] < SPOTTING_NULL_STATES
    assert _filler_states(m) == {"null_hmm": 4, "hold_hmm": 4}


def test_the_bundled_models_fillers_keep_their_states():
    m = load_model(ROOT / "models" / "default")
    assert m.classifier.bank_.n_states >= SPOTTING_NULL_STATES
    assert _filler_states(m) == {"null_hmm": SPOTTING_NULL_STATES, "hold_hmm": SPOTTING_NULL_STATES}
