"""Training the model the agent loads, on every worker of a dataset, and writing its directory."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from collections.abc import Sequence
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


def data_provenance(data_dirs) -> tuple[str, str, dict]:
    """The dataset id and sha256 the manifest of a model trained on ``data_dirs`` (one dataset
    directory or several) names, and the entries its training config gains.

    One dataset: its own id and hash, nothing more. Several: their ids joined by ``+``, the
    sha256 of every (id, hash) in order, and each dataset's under ``datasets``; a loader that
    knows one dataset per model reads it as one.
    """
    ids = [dataset.dataset_identity(d) for d in dataset.as_dirs(data_dirs)]
    if len(ids) == 1:
        return ids[0][0], ids[0][1], {}
    digest = hashlib.sha256(json.dumps([list(i) for i in ids]).encode()).hexdigest()
    each = [{"dataset_id": name, "dataset_sha256": h} for name, h in ids]
    return "+".join(name for name, _ in ids), digest, {"datasets": each}


def train_full(
    data_dir: Path | Sequence[Path],
    out: Path,
    config: str,
    seed: int,
    jobs: int,
    scheduler: str | None = None,
) -> Path:
    """Train on every worker of ``data_dir`` (one dataset directory, or several whose sessions
    are trained on together: :func:`agent.training.dataset.load_datasets`): the model the agent
    loads (with fusion and spotting values).

    The spotting choice's out-of-fold scores run on ``jobs`` processes, or on ``scheduler``'s
    Dask cluster (:func:`agent.training.executors.open_executor`); the model is the same."""
    from agent.recognition.model_files import ModelProvenance, save_model

    sessions = dataset.load_datasets(data_dir, jobs=jobs)
    cache: dict = {}
    inner: list
    if config == "paper":
        spec, inner = PAPER, []
    else:  # the agent spots gestures in the stream: the configuration that spots best
        spec, inner = parallel_select_for_spotting(data_dir, sessions, seed, cache, jobs, scheduler)
    clf, extras = train_model(sessions, spec, seed, cache)
    dataset_id, dataset_hash, datasets = data_provenance(data_dir)
    prov = ModelProvenance(
        dataset_id,
        dataset_hash,
        {
            **datasets,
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
