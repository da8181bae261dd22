"""Leave-one-worker-out evaluation: Tables I and II, each fold's spotting configuration, and
the full model's spotting choice (:func:`parallel_select_for_spotting`).

Folds run on a ``concurrent.futures.Executor`` (:func:`agent.training.executors.open_executor`):
a local process pool or a Dask cluster, with the same results."""

from __future__ import annotations

import hashlib
import json
import time
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

from agent.training import dataset
from agent.training.configs import GESTURES, PAPER, SPOTTING_CANDIDATES
from agent.training.executors import open_executor
from agent.training.fitting import (
    _features,
    _segments,
    cross_val_scores,
    fit,
    gesture_scores,
    gun_verdicts,
    learn_fusion,
    pooled_scores,
    select_best,
    select_for_spotting,
    spotting_choice,
    spotting_complexity,
    spotting_counts,
    spotting_seeds,
)
from agent.training.tables import TITLES, accuracy, confusion


def fold_spotting_choice(sessions, test_worker: str, seed: int) -> dict:
    """One fold's spotting configuration, chosen on every worker of ``sessions`` but
    ``test_worker``: the held-out worker's sessions are dropped before anything is computed."""
    train = [s for s in sessions if s.worker_id != test_worker]
    spec, inner = select_for_spotting(train, seed, {})
    return {"test_worker": test_worker, "spec": spec, "inner": inner}


def spotting_fold(args) -> dict:
    data_dir, test_worker, seed, fingerprint = args
    sessions = dataset.load_sessions(data_dir, progress=False, fingerprint=fingerprint)
    return fold_spotting_choice(sessions, test_worker, seed)


_PROCESS_SESSIONS: dict = {}
_PROCESS_CACHE: dict = {}


def spotting_pair(args) -> tuple:
    """One (candidate, seed, workers held out) of :func:`spotting_pair_tasks` or
    :func:`spotting_fold_tasks`: the spotter trained on every other worker of the dataset (or of
    the datasets, :func:`agent.training.dataset.load_datasets`), decoding each held-out one."""
    data_dir, fingerprint, i, seed, pair = args
    dirs = dataset.as_dirs(data_dir)
    key = (tuple(map(str, dirs)), fingerprint)
    if key not in _PROCESS_SESSIONS:  # once per process: the pairs share sessions and features
        _PROCESS_SESSIONS.clear()
        _PROCESS_CACHE.clear()
        _PROCESS_SESSIONS[key] = dataset.load_datasets(dirs, progress=False, fingerprint=fingerprint)
    sessions = _PROCESS_SESSIONS[key]
    train = [s.worker_id for s in sessions if s.worker_id not in pair]
    counts = spotting_counts(sessions, train, pair, SPOTTING_CANDIDATES[i], seed, _PROCESS_CACHE)
    return (i, seed, pair), counts


class PairLog:
    """The pairs already scored, in the perception cache: an interrupted run resumes where it
    stopped. A line counts only for the same dataset, perception and agent code."""

    def __init__(self, data_dir: Path, fingerprint: str):
        h = hashlib.sha256(repr(dataset.dataset_identity(data_dir)).encode() + fingerprint.encode())
        for p in sorted((dataset.ROOT / "agent").rglob("*.py")):
            h.update(p.read_bytes())
        self.path = dataset.CACHE_DIR / f"spotting-pairs-{h.hexdigest()[:16]}.jsonl"

    @staticmethod
    def _key(i: int, seed: int, pair) -> str:
        return json.dumps([SPOTTING_CANDIDATES[i], seed, list(pair)], sort_keys=True)

    def read(self, tasks: list[tuple]) -> dict:
        """The counts of those of ``tasks`` (candidate, seed, pair) already in the log."""
        if not self.path.exists():
            return {}
        wanted = {self._key(*t): t for t in tasks}
        out = {}
        for line in self.path.read_text().splitlines():
            try:
                rec = json.loads(line)
            except ValueError:
                continue  # a line cut by an interrupted write
            if rec.get("key") in wanted:
                out[wanted[rec["key"]]] = {w: tuple(c) for w, c in rec["counts"].items()}
        return out

    def write(self, key: tuple, counts: dict) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as f:
            f.write(json.dumps({"key": self._key(*key), "counts": counts}) + "\n")


def spotting_tasks(held_out, seed: int) -> list[tuple]:
    """(candidate, seed, workers held out) for each of ``held_out`` (tuples of worker ids),
    every candidate and every seed of :func:`spotting_seeds`, the larger models first: the
    longest tasks start first and the pool's last ones are short."""
    held_out = [tuple(h) for h in held_out]
    order = sorted(
        range(len(SPOTTING_CANDIDATES)), key=lambda i: -spotting_complexity(SPOTTING_CANDIDATES[i])
    )
    return [(i, k, h) for i in order for k in spotting_seeds(seed) for h in held_out]


def spotting_pair_tasks(workers, seed: int) -> list[tuple]:
    """(candidate, seed, pair) of every score the folds' choices need, the larger models first."""
    return spotting_tasks(combinations(workers, 2), seed)


def spotting_fold_tasks(workers, seed: int) -> list[tuple]:
    """(candidate, seed, (worker,)) of every score :func:`select_for_spotting` pools over
    ``workers``: one worker held out at a time."""
    return spotting_tasks([(w,) for w in workers], seed)


def choice_from_folds(workers, seed: int, counts: dict) -> tuple[dict, list]:
    """:func:`select_for_spotting`'s choice and record from the counts of
    :func:`spotting_fold_tasks` (``counts[(i, seed, (w,))]``: ``{w: (true, events, matched)}``),
    pooled in the order of ``workers`` as :func:`agent.training.fitting.spotting_scores` does."""
    scores = {
        (i, k): pooled_scores(counts[(i, k, (w,))][w] for w in workers)
        for i in range(len(SPOTTING_CANDIDATES))
        for k in spotting_seeds(seed)
    }
    return spotting_choice(scores, seed)


def parallel_select_for_spotting(
    data_dirs, sessions, seed: int, cache, jobs: int = 1, scheduler: str | None = None
) -> tuple[dict, list]:
    """:func:`agent.training.fitting.select_for_spotting` on ``sessions`` (every session of
    ``data_dirs``, one dataset directory or several, as :func:`agent.training.dataset.load_datasets`
    gives them), its out-of-fold scores computed on ``jobs`` processes or on ``scheduler``'s
    cluster (:func:`agent.training.executors.open_executor`). The same choice and record, bit
    for bit, whatever ``jobs`` and ``scheduler``.

    One process (``jobs`` 1, no scheduler) runs it in this process with ``cache``, which then
    holds the features the model is fitted on next; so does a dataset of a single worker, scored
    in sample."""
    workers = [s.worker_id for s in sessions]
    if (jobs <= 1 and scheduler is None) or len(set(workers)) < 2:
        return select_for_spotting(sessions, seed, cache)
    fp = sessions[0].fingerprint
    dirs = dataset.as_dirs(data_dirs)
    tasks = [(dirs, fp, *t) for t in spotting_fold_tasks(dict.fromkeys(workers), seed)]
    with open_executor(scheduler, jobs) as pool:
        counts = dict(pool.map(spotting_pair, tasks))
    return choice_from_folds(workers, seed, counts)


def folds_from_pairs(workers, seed: int, counts: dict) -> list[dict]:
    """Each fold's choice from the pairs' counts: fold ``o``'s inner leave-one-worker-out holds out
    each other worker ``w`` from a spotter trained on every worker but ``o`` and ``w``, the pair
    (o, w)'s; the counts of ``o`` itself are never read."""
    folds = []
    for o in workers:
        scores = {
            (i, k): pooled_scores(
                counts[(i, k, tuple(sorted((o, w), key=workers.index)))][w] for w in workers if w != o
            )
            for i in range(len(SPOTTING_CANDIDATES))
            for k in spotting_seeds(seed)
        }
        spec, inner = spotting_choice(scores, seed)
        folds.append({"test_worker": o, "spec": spec, "inner": inner})
    return folds


def spotting_specs(data_dir: Path, seed: int = 0, jobs: int = 2, scheduler: str | None = None) -> dict:
    """Leave-one-worker-out: per fold, the spotting configuration chosen on its training workers
    (:func:`agent.training.fitting.select_for_spotting`, which :func:`fold_spotting_choice` runs
    fold by fold). Two folds' inner models coincide (fold o holding out w trains on the same
    workers as fold w holding out o), so each is trained once, on a pair of workers left out."""
    t0 = time.time()
    sessions = dataset.load_sessions(data_dir, jobs=jobs)
    workers = [s.worker_id for s in sessions]
    if len(workers) < 3:  # no pair leaves a worker to train on
        folds = [fold_spotting_choice(sessions, w, seed) for w in workers]
    else:
        log = PairLog(data_dir, sessions[0].fingerprint)
        every = spotting_pair_tasks(workers, seed)
        counts = log.read(every)
        todo = [t for t in every if t not in counts]
        tasks = [(data_dir, sessions[0].fingerprint, *t) for t in todo]
        with open_executor(scheduler, jobs) as pool:
            for n, (key, c) in enumerate(pool.map(spotting_pair, tasks), 1):
                counts[key] = c
                log.write(key, c)
                print(f"spotting pairs: {n}/{len(tasks)} after {(time.time() - t0) / 60:.1f} min", flush=True)
        folds = folds_from_pairs(workers, seed, counts)
    return {
        "dataset": dataset.dataset_identity(data_dir),
        "workers": workers,
        "folds": folds,
        "minutes": (time.time() - t0) / 60.0,
    }


def run_fold(args) -> dict:
    """Train on every worker but ``test_worker``; test on it. Both configurations."""
    data_dir, test_worker, seed, configs, fingerprint = args
    sessions = dataset.load_sessions(data_dir, progress=False, fingerprint=fingerprint)
    by_id = {s.worker_id: s for s in sessions}
    train_s = [s for s in sessions if s.worker_id != test_worker]
    test_s = by_id[test_worker]
    cache: dict = {}
    det_cache: dict = {}
    inner: list
    out = {"test_worker": test_worker}
    for name in configs:
        if name == "paper":
            spec, inner = PAPER, []
        else:
            spec, inner = select_best(train_s, seed, cache)
        X = _features(train_s + [test_s], spec, cache)
        segs = _segments(train_s + [test_s], X)
        clf = fit([x for s in train_s for x in segs[s.worker_id]], spec, seed)
        test = [x for x in segs[test_worker] if x[1] != 0]
        raw, pf = gesture_scores(clf, test)
        y = np.array([x[1] for x in test])
        depth = np.array(GESTURES)[np.argmax(raw, axis=1)]
        rows = cross_val_scores(train_s, spec, seed, cache)
        paper_fusion, ru_fusion, nb_fusion, graded_fusion = learn_fusion(rows, by_id, det_cache)
        verdicts, shares = gun_verdicts(test_s, [(x[2], x[3]) for x in test], det_cache)
        fused_paper, depth_only = paper_fusion.predict(pf, verdicts, raw)
        fused_ru, _ = ru_fusion.predict(pf, verdicts, raw)
        fused_nb, _ = nb_fusion.predict(pf, verdicts, raw)
        fused_graded, _ = graded_fusion.predict(pf, verdicts, raw, moving_share=shares)
        out[name] = {
            "spec": spec,
            "inner": inner,
            "y_true": y.tolist(),
            "y_depth": depth.tolist(),
            "y_fused_paper": fused_paper.tolist(),
            "y_fused_runner_up": fused_ru.tolist(),
            "y_fused_nb": fused_nb.tolist(),
            "y_fused_graded": fused_graded.tolist(),
            "gun_verdict": verdicts,
            "gun_moving_share": shares,
            "depth_only": depth_only.tolist(),
            "log_lik_per_frame": pf.tolist(),
            "log_lik": raw.tolist(),
            "spans": [[x[2], x[3]] for x in test],
            "fusion_paper": paper_fusion.to_manifest(),
            "fusion_runner_up": ru_fusion.to_manifest(),
            "fusion_nb": nb_fusion.to_manifest(),
            "fusion_graded": graded_fusion.to_manifest(),
        }
    return out


def jackknife(
    data_dir: Path, seed: int = 0, jobs: int = 2, configs=("paper", "best"), scheduler: str | None = None
) -> dict:
    """Leave-one-worker-out over every worker of the dataset; folds in parallel processes."""
    t0 = time.time()
    sessions = dataset.load_sessions(data_dir, jobs=jobs)
    workers = [s.worker_id for s in sessions]
    try:
        from tqdm import tqdm
    except ImportError:
        tqdm = None
    folds = []
    with open_executor(scheduler, jobs) as pool:
        it = pool.map(
            run_fold, [(data_dir, w, seed, tuple(configs), sessions[0].fingerprint) for w in workers]
        )
        if tqdm:
            it = tqdm(it, total=len(workers), desc="jackknife folds", unit="fold")
        folds = list(it)
    result: dict[str, Any] = {
        "dataset": dataset.dataset_identity(data_dir),
        "workers": workers,
        "folds": folds,
        "minutes": (time.time() - t0) / 60.0,
        "tables": {},
    }
    for name in configs:
        y = np.concatenate([f[name]["y_true"] for f in folds])
        for kind in TITLES:
            p = np.concatenate([f[name]["y_" + kind] for f in folds])
            m = confusion(y, p)
            result["tables"][f"{name}/{kind}"] = {"confusion": m.tolist(), "accuracy": accuracy(m)}
        result[f"chosen_{name}"] = [f[name]["spec"] for f in folds]
    return result
