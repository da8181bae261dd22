"""Training the model the agent loads, on every worker of a dataset, and writing its directory."""

from __future__ import annotations

import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path

from agent.training import dataset
from agent.training.configs import N_RESTARTS, PAPER
from agent.training.fitting import train_model
from agent.training.jackknife import parallel_select_for_spotting


def code_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).resolve().parents[2],
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "agent", "tools"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).resolve().parents[2],
        ).stdout.strip()
        return (out or "unknown") + ("+dirty" if dirty else "")
    except OSError:
        return "unknown"


def train_full(
    data_dir: Path, out: Path, config: str, seed: int, jobs: int, scheduler: str | None = None
) -> Path:
    """Train on every worker: the model the agent loads (with fusion and spotting values).

    The spotting choice's out-of-fold scores run on ``jobs`` processes, or on ``scheduler``'s
    Dask cluster (:func:`agent.training.executors.open_executor`); the model is the same."""
    from agent.recognition.model_files import ModelProvenance, save_model

    sessions = dataset.load_sessions(data_dir, jobs=jobs)
    cache: dict = {}
    inner: list
    if config == "paper":
        spec, inner = PAPER, []
    else:  # the agent spots gestures in the stream: the configuration that spots best
        spec, inner = parallel_select_for_spotting(data_dir, sessions, seed, cache, jobs, scheduler)
    clf, extras = train_model(sessions, spec, seed, cache)
    dataset_id, dataset_hash = dataset.dataset_identity(data_dir)
    prov = ModelProvenance(
        dataset_id,
        dataset_hash,
        {
            "configuration": config,
            "spec": spec,
            "seed": seed,
            "n_restarts": N_RESTARTS,
            "command": "python tools/train_offline.py " + " ".join(sys.argv[1:]),
            "selection": inner,
        },
        code_commit(),
        datetime.now(UTC).replace(microsecond=0).isoformat(),
    )
    save_model(out, clf, prov, extras=extras, overwrite=True)
    return out
