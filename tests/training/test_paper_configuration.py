"""The seed paper's configuration (tools/train_offline.py --config paper) trains a model the agent
loads: its gesture HMMs (4 states) are smaller than the spotter's usual filler."""

from pathlib import Path

from agent.recognition.model_files import load_model
from agent.training.configs import PAPER, SPOTTING_NULL_STATES

ROOT = Path(__file__).resolve().parents[2]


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
