#!/usr/bin/env python3
"""Per-worker adaptation, leave-one-worker-out; and training on labels against training on truth.

    nice python tools/bench_adaptation.py --data /work/data/workcell-7 --jobs 2   # adaptation.json
    python tools/bench_adaptation.py --data /tmp/wc-quick --labels-only            # labels.json's key

For each held-out worker: the fold model (the configuration tools/train_offline.py
--spotting-specs chose for that fold on its six training workers; classifier and segmental
spotter fitted on those six), then MAP-adapted (agent.training.adapting) on the held-out
worker's first 0, 1, 2 and 4 cycles, and scored on its cycles after the fourth (the same cycles
for every condition): Table I accuracy on the isolated gestures, and event F1 of the segmental
spotter decoding those cycles' stream (agent.spotting.evaluation, no null rejection). The prior
weights (tau for the emissions, duration_tau for the durations) are chosen per fold on its
training workers only, on what the floor measures: an inner model (classifier and spotter)
without one training worker, adapted on that worker's first cycles (as many as the most the
benchmark adapts on), the stream of its next 8 cycles decoded; the best inner event F1, then the inner segment
accuracy, then the mean log-posterior of the true class.

``--labels-only``: the quick dataset trained on its truth and, stripped of truth, on labels files
exported from it (agent.training.relabel): ``truth_vs_labels_model_identical`` in labels.json.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from bench_report import write_section

from agent.online.evaluate import OnlineScore, match_events
from agent.spotting.evaluation import decode_symbols
from agent.spotting.segmental import spotter_from_manifest
from agent.training import configs, dataset
from agent.training.adapting import (
    adapt_in_memory,
    adaptation_segments,
    cycle_cut,
    cycle_ends,
    motion_recording,
)
from agent.training.fitting import _features, _gun_states, _motion_states, _segments, fit, segmental_spotting

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "benchmarks" / "adaptation.json"
LABELS_OUT = ROOT / "docs" / "benchmarks" / "labels.json"
SPECS = ROOT / "docs" / "benchmarks" / "tables" / "spotting_specs.json"
CYCLES = (1, 2, 4)
#: where a --keep-hand-speed run (the spotter's hand-speed model not adapted) writes its figures
REFERENCE_KEY = "reference_hand_speed_kept"
#: the inner worker's cycles after those adapted on that judge the candidates (a part of its
#: session, as the tau grid multiplies the decodes)
INNER_SCORED_CYCLES = 8


def _log_posterior(clf, pieces) -> float:
    """Mean log-posterior of the true class (classes equally likely a priori)."""
    ll = clf.log_likelihoods([p[0] for p in pieces])
    ll = ll - ll.max(axis=1, keepdims=True)
    lp = ll - np.log(np.exp(ll).sum(axis=1, keepdims=True))
    cols = [int(np.flatnonzero(clf.classes_ == p[1])[0]) for p in pieces]
    return float(np.mean(lp[np.arange(len(pieces)), cols]))


def _accuracy(clf, pieces) -> float:
    ll = clf.log_likelihoods([p[0] for p in pieces])
    gest = [int(np.flatnonzero(clf.classes_ == g)[0]) for g in configs.GESTURES]
    pred = np.array(configs.GESTURES)[np.argmax(ll[:, gest], axis=1)]
    return float(np.mean(pred == np.array([p[1] for p in pieces])))


def choose_tau(
    train, X, spec, seed, cache, n_inner: int, n_cycles: int, motion_on: bool = True
) -> tuple[tuple, list]:
    """(tau, duration_tau) by the training workers only, on what the floor measures: each of
    ``n_inner`` of them held out of an inner model (classifier and spotter), adapted on its
    first ``n_cycles`` cycles, the stream of its next INNER_SCORED_CYCLES decoded; the best inner event F1 wins, then
    the segment accuracy, then the mean log-posterior of the true class."""
    if n_inner == 0:
        return (configs.ADAPTATION_TAU, configs.ADAPTATION_DURATION_TAU), []
    fps = float(train[0].fps)
    grid = [(t, d) for t in configs.ADAPTATION_TAUS for d in configs.ADAPTATION_DURATION_TAUS]
    counts = np.zeros((len(grid), 3))
    acc, lp = np.zeros(len(grid)), np.zeros(len(grid))
    for v in train[:n_inner]:
        rest = [s for s in train if s is not v]
        segs = _segments(rest, X)
        clf = fit([x for s in rest for x in segs[s.worker_id]], spec, seed)
        extras = {"spotting": {"segmental": segmental_spotting(rest, clf, X, seed, cache)}}
        cut = cycle_cut(v, n_cycles)
        ends = cycle_ends(v.segments)
        stop = float(ends[min(n_cycles + INNER_SCORED_CYCLES, len(ends)) - 1])
        pieces = adaptation_segments(v, X[v.worker_id], cut)
        motion = [motion_recording(v, _motion_states(v, cache), cut)] if motion_on else None
        later = [
            x for x in dataset.gesture_segments(v, X[v.worker_id], False) if cut <= x[2] and x[3] <= stop
        ]
        for i, (tau, dtau) in enumerate(grid):
            adapted, a_ex = adapt_in_memory(clf, extras, pieces, fps, tau, dtau, motion)
            events, truth = _events(
                adapted, a_ex["spotting"]["segmental"], v, X[v.worker_id], cut, cache, stop
            )
            counts[i] += (len(truth), len(events), match_events(events, truth))
            acc[i] += _accuracy(adapted, later) / n_inner
            lp[i] += _log_posterior(adapted, later) / n_inner
    f1 = [OnlineScore(int(a), int(b), int(c)).f1 for a, b, c in counts]
    best = max(
        range(len(grid)), key=lambda i: (round(float(f1[i]), 12), round(float(acc[i]), 12), float(lp[i]))
    )
    table = [
        {
            "tau": t,
            "duration_tau": d,
            "inner_event_f1": f1[i],
            "inner_accuracy": acc[i],
            "inner_log_posterior": lp[i],
        }
        for i, (t, d) in enumerate(grid)
    ]
    return grid[best], table


def _events(clf, seg, session, x, t_from, cache, t_to=np.inf) -> tuple[list, list]:
    spotter = spotter_from_manifest(clf, seg, {}, float(session.fps))
    ok = np.all(np.isfinite(x), axis=1) & (session.t >= t_from) & (session.t <= t_to)
    gun, mo = _gun_states(session, cache), _motion_states(session, cache)
    ev = decode_symbols(spotter, clf.quantize([x[ok]])[0], session.t[ok], gun[ok], mo[ok])
    events = [(e.label, e.t_start, e.t_end) for e in ev]
    truth = [(int(g), a, b) for g, a, b in session.segments if int(g) != 0 and a >= t_from and b <= t_to]
    return events, truth


def run_fold(args) -> dict:
    data_dir, test_worker, spec, seed, fingerprint, n_inner, cycles, motion_on = args
    t0 = time.time()
    sessions = dataset.load_sessions(data_dir, progress=False, fingerprint=fingerprint)
    train = [s for s in sessions if s.worker_id != test_worker]
    test = next(s for s in sessions if s.worker_id == test_worker)
    cache: dict = {}
    X = _features(sessions, spec, cache)
    segs = _segments(train, X)
    clf = fit([x for s in train for x in segs[s.worker_id]], spec, seed)
    extras = {"spotting": {"segmental": segmental_spotting(train, clf, X, seed, cache)}}
    (tau, dtau), inner = choose_tau(train, X, spec, seed, cache, n_inner, max(cycles), motion_on)
    x = X[test_worker]
    t_test = cycle_cut(test, max(cycles))
    scored = [p for p in dataset.gesture_segments(test, x, False) if p[2] >= t_test]
    out: dict = {
        "test_worker": test_worker,
        "spec": spec,
        "tau": tau,
        "duration_tau": dtau,
        "inner": inner,
        "n_scored": len(scored),
    }
    for k in (0, *cycles):
        a_clf, a_ex = adapted_on_cycles(clf, extras, test, x, k, tau, dtau, cache, motion_on)
        out[str(k)] = condition_counts(a_clf, a_ex, test, x, scored, t_test, cache)
    out["minutes"] = (time.time() - t0) / 60
    return out


def adapted_on_cycles(clf, extras, session, x, k: int, tau, dtau, cache, motion_on: bool = True):
    """The classifier and extras adapted on the session's first ``k`` cycles (0: as they are)."""
    cut = cycle_cut(session, k)
    pieces = adaptation_segments(session, x, cut) if k else []
    motion = [motion_recording(session, _motion_states(session, cache), cut)] if k and motion_on else None
    return adapt_in_memory(clf, extras, pieces, float(session.fps), tau, dtau, motion)


def condition_counts(clf, extras, session, x, scored, t_test, cache) -> dict:
    """Table I counts on the ``scored`` segments and event counts of the stream after ``t_test``."""
    y = np.array([p[1] for p in scored])
    ll = clf.log_likelihoods([p[0] for p in scored])
    gest = [int(np.flatnonzero(clf.classes_ == g)[0]) for g in configs.GESTURES]
    pred = np.array(configs.GESTURES)[np.argmax(ll[:, gest], axis=1)]
    events, truth = _events(clf, extras["spotting"]["segmental"], session, x, t_test, cache)
    return {
        "correct": int((pred == y).sum()),
        "n": len(y),
        "n_true": len(truth),
        "n_events": len(events),
        "n_matched": match_events(events, truth),
    }


def summarise(folds: list, cycles) -> dict:
    res: dict = {}
    for k in (0, *cycles):
        name = "unadapted" if k == 0 else f"adapted_{k}_cycles"
        c = sum(f[str(k)]["correct"] for f in folds)
        n = sum(f[str(k)]["n"] for f in folds)
        sc = OnlineScore(
            sum(f[str(k)]["n_true"] for f in folds),
            sum(f[str(k)]["n_events"] for f in folds),
            sum(f[str(k)]["n_matched"] for f in folds),
        )
        res[f"accuracy_{name}"] = c / max(n, 1)
        res[f"event_f1_{name}"] = sc.f1
    return res


def reference_entry(r: dict) -> dict:
    """A --keep-hand-speed run's figures, kept beside the main run's under REFERENCE_KEY."""
    return {k: v for k, v in r.items() if k.startswith(("command", "accuracy", "event_f1", "spotting_specs"))}


def labels_identity(data_dir: Path) -> bool:
    from agent.training.model import train_full
    from agent.training.relabel import labelled_copy, same_model

    with tempfile.TemporaryDirectory(prefix="bench-adapt-") as tmp:
        copy = labelled_copy(data_dir, Path(tmp) / "labelled")
        a = train_full(data_dir, Path(tmp) / "truth", "best", 0, 1)
        b = train_full(copy, Path(tmp) / "labels", "best", 0, 1)
        diffs = same_model(a, b)
    if diffs:
        print("truth vs labels:", "; ".join(diffs), file=sys.stderr)
    return not diffs


def write_markdown(r: dict) -> None:
    rows = ["| cycles adapted on | Table I accuracy | event F1 |", "|---|---|---|"]
    chosen = ", ".join(f"({f['tau']:g}, {f['duration_tau']:g})" for f in r["folds"])
    for k in (0, *r["cycles"]):
        name = "unadapted" if k == 0 else f"adapted_{k}_cycles"
        rows.append(f"| {k} | {r['accuracy_' + name]:.4f} | {r['event_f1_' + name]:.4f} |")
    body = [
        "## Per-worker adaptation (leave-one-worker-out)",
        "",
        f"`{r['command']}`: {r['n_folds']} folds ({', '.join(r['workers'])}) of {r['dataset'][0]}; each "
        "fold's model trained on the other workers, MAP-adapted (emissions, the stream's fillers, durations and hand-speed model) on the held-out "
        f"worker's first cycles, scored on its cycles after the last of them ({r['n_scored']} gestures); (tau, "
        "duration_tau) chosen per fold on its training workers by inner event F1 (chosen: "
        f"{chosen}). "
        f"{r['minutes']:.1f} min.",
        "",
        *rows,
    ]
    ref = r.get(REFERENCE_KEY)
    if ref:
        body += [
            "",
            f"With the spotter's hand-speed model left as the base model's (`{ref['command']}`): event F1 "
            + ", ".join(f"{ref[f'event_f1_adapted_{k}_cycles']:.4f}" for k in r["cycles"])
            + f" after {', '.join(map(str, r['cycles']))} cycles (unadapted {ref['event_f1_unadapted']:.4f})"
            + (
                "."
                if ref.get("spotting_specs_sha256") == r.get("spotting_specs_sha256")
                else "; an earlier run, with other spotting specs and code, not comparable figure for figure."
            ),
        ]
    write_section(ROOT / "docs" / "benchmarks.md", "adaptation", "\n".join(body))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--data", type=Path, default=ROOT / "data" / "workcell-7")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", nargs="*", default=None, help="held-out workers (default: every worker)")
    ap.add_argument("--inner", type=int, default=1, help="training workers held out to choose tau")
    ap.add_argument("--cycles", type=int, nargs="+", default=list(CYCLES), help="cycles adapted on")
    ap.add_argument(
        "--keep-hand-speed",
        action="store_true",
        help="do not adapt the spotter's hand-speed model (the reference it is measured against)",
    )
    ap.add_argument("--no-markdown", action="store_true", help="do not write docs/benchmarks.md (smoke runs)")
    ap.add_argument("--labels-only", action="store_true", help="only truth_vs_labels_model_identical")
    ap.add_argument("--labels-data", type=Path, default=None, help="dataset for the labels check")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    if args.labels_only or args.labels_data:
        same = labels_identity(args.labels_data or args.data)
        doc = json.loads(LABELS_OUT.read_text()) if LABELS_OUT.exists() else {}
        doc["truth_vs_labels_model_identical"] = same
        LABELS_OUT.write_text(json.dumps(doc, indent=1) + "\n")
        print("truth_vs_labels_model_identical", same)
        if args.labels_only:
            return 0
    t0 = time.time()
    sessions = dataset.load_sessions(args.data, jobs=args.jobs)
    workers = args.workers or [s.worker_id for s in sessions]
    chosen = (
        {f["test_worker"]: f["spec"] for f in json.loads(SPECS.read_text())["folds"]}
        if SPECS.exists()
        else {}
    )
    todo = [
        (
            args.data,
            w,
            chosen.get(w, configs.PAPER),
            args.seed,
            sessions[0].fingerprint,
            args.inner,
            tuple(args.cycles),
            not args.keep_hand_speed,
        )
        for w in workers
    ]
    folds = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for f in pool.map(run_fold, todo):
            # each fold as it ends: an interrupted run keeps the folds it finished
            print(
                json.dumps(
                    {k: f[k] for k in ("test_worker", "tau", "duration_tau", *map(str, (0, *args.cycles)))}
                ),
                flush=True,
            )
            folds.append(f)
    r = {
        "command": "python tools/bench_adaptation.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "dataset": list(dataset.dataset_identity(args.data)),
        "spotting_specs_sha256": hashlib.sha256(SPECS.read_bytes()).hexdigest() if SPECS.exists() else None,
        "n_folds": len(folds),
        "workers": workers,
        "n_scored": sum(f["n_scored"] for f in folds),
        "cycles": list(args.cycles),
        **summarise(folds, args.cycles),
        "folds": folds,
        "minutes": (time.time() - t0) / 60,
    }
    # other benchmarks' keys in the same file (tools/bench_new_gesture.py) are kept
    doc = json.loads(args.out.read_text()) if args.out.exists() else {}
    if args.keep_hand_speed:
        doc[REFERENCE_KEY] = reference_entry(r)
    else:
        doc.update(r)
    args.out.write_text(json.dumps(doc, indent=1, default=float) + "\n")
    if not args.no_markdown and not args.keep_hand_speed:
        write_markdown({**r, REFERENCE_KEY: doc.get(REFERENCE_KEY)})
    print({k: v for k, v in r.items() if k.startswith(("accuracy", "event_f1"))})
    return 0


if __name__ == "__main__":
    sys.exit(main())
