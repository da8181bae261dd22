#!/usr/bin/env python3
"""A new gesture without retraining: add_class leave-one-worker-out, into adaptation.json.

    nice python tools/make_dataset.py --out data/workcell-7-inspection --inspection 0.8 --workers 5 --cycles 4
    nice python tools/bench_new_gesture.py --data data/workcell-7-inspection --jobs 1

A dataset whose workers inspect the assembly in some cycles (label 6, agent.sim.script). For each
held-out worker: the fold's base model (classifier and segmental spotter) trained on the other
workers' G1..G5 and null gaps only, as a model trained before the inspection was a gesture; then
G6 added (agent.recognition.add_class) from those same workers' inspections. Scored on the held-out
worker: Table I style on its segments (the argmax over G1..G5 before, over G1..G6 after) and
online (the segmental spotter decoding its whole stream, events matched to the truth as
agent.online.evaluate does). ``existing_classes_accuracy_drop``: the accuracy on G1..G5 of the
base model less that of the grown model, on the same segments. Writes its keys into
docs/benchmarks/adaptation.json (the other keys kept) and its section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from bench_report import write_section

from agent.online.evaluate import OnlineScore, match_events
from agent.recognition.add_class import add_gesture
from agent.spotting.evaluation import decode_symbols
from agent.spotting.segmental import spotter_from_manifest
from agent.training import configs, dataset
from agent.training.adapting import new_gesture
from agent.training.fitting import _features, _gun_states, _motion_states, _segments, fit, segmental_spotting

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "benchmarks" / "adaptation.json"
#: the inspection of agent.sim.script
NEW = 6
#: one configuration for every fold: the one the spotting-configuration choice takes most often
#: on workcell-7 (docs/benchmarks/tables/spotting_specs.json)
SPEC = {
    "feature_set": "claws+velocity",
    "n_clusters": 40,
    "n_states": 6,
    "topology": "left-right",
    "standardize": True,
}


def _decode(clf, seg, session, x, cache) -> list:
    spotter = spotter_from_manifest(clf, seg, {}, float(session.fps))
    ok = np.all(np.isfinite(x), axis=1)
    gun, mo = _gun_states(session, cache), _motion_states(session, cache)
    ev = decode_symbols(spotter, clf.quantize([x[ok]])[0], session.t[ok], gun[ok], mo[ok])
    return [(e.label, e.t_start, e.t_end) for e in ev]


def _online(events, truth, labels) -> dict:
    ev = [e for e in events if e[0] in labels]
    tr = [e for e in truth if e[0] in labels]
    return {"n_true": len(tr), "n_events": len(ev), "n_matched": match_events(ev, tr)}


def run_fold(args) -> dict:
    data_dir, test_worker, spec, seed, fingerprint = args
    t0 = time.time()
    sessions = dataset.load_sessions(data_dir, progress=False, fingerprint=fingerprint)
    train = [s for s in sessions if s.worker_id != test_worker]
    test = next(s for s in sessions if s.worker_id == test_worker)
    cache: dict = {}
    X = _features(sessions, spec, cache)
    segs = _segments(train, X)
    base = fit([p for s in train for p in segs[s.worker_id] if p[1] != NEW], spec, seed)
    extras = {"spotting": {"segmental": segmental_spotting(train, base, X, seed, cache)}}
    new = new_gesture(train, X, NEW, cache)
    grown, g_extras = add_gesture(base, extras, new, NEW, float(test.fps), seed=seed)
    scored = dataset.gesture_segments(test, X[test_worker], False)
    y = np.array([p[1] for p in scored])
    old = np.isin(y, configs.GESTURES)

    def predict(clf, labels):
        ll = clf.log_likelihoods([p[0] for p in scored])
        cols = [int(np.flatnonzero(clf.classes_ == g)[0]) for g in labels]
        return np.array(labels)[np.argmax(ll[:, cols], axis=1)]

    before = predict(base, configs.GESTURES)
    after = predict(grown, (*configs.GESTURES, NEW))
    truth = [(int(g), a, b) for g, a, b in test.segments]
    ev_before = _decode(base, extras["spotting"]["segmental"], test, X[test_worker], cache)
    ev_after = _decode(grown, g_extras["spotting"]["segmental"], test, X[test_worker], cache)
    return {
        "test_worker": test_worker,
        "n_examples_added": len(new.examples),
        "n_new_scored": int((y == NEW).sum()),
        "n_old_scored": int(old.sum()),
        "new_recalled": int((after[y == NEW] == NEW).sum()),
        "old_correct_before": int((before[old] == y[old]).sum()),
        "old_correct_after": int((after[old] == y[old]).sum()),
        "old_as_new_after": int((after[old] == NEW).sum()),
        "online_new": _online(ev_after, truth, (NEW,)),
        "online_old_before": _online(ev_before, truth, configs.GESTURES),
        "online_old_after": _online(ev_after, truth, configs.GESTURES),
        "minutes": (time.time() - t0) / 60,
    }


def summarise(folds: list) -> dict:
    def total(key):
        return sum(f[key] for f in folds)

    def score(key) -> OnlineScore:
        n = [int(sum(f[key][k] for f in folds)) for k in ("n_true", "n_events", "n_matched")]
        return OnlineScore(n[0], n[1], n[2])

    n_old = max(total("n_old_scored"), 1)
    before, after = total("old_correct_before") / n_old, total("old_correct_after") / n_old
    on_new = score("online_new")
    return {
        "new_gesture_lowo_recall": total("new_recalled") / max(total("n_new_scored"), 1),
        "new_gesture_online_recall": on_new.n_matched / max(on_new.n_true, 1),
        "new_gesture_online_precision": on_new.n_matched / max(on_new.n_events, 1),
        "existing_classes_accuracy_before": before,
        "existing_classes_accuracy_after": after,
        "existing_classes_accuracy_drop": before - after,
        "existing_classes_event_f1_before": score("online_old_before").f1,
        "existing_classes_event_f1_after": score("online_old_after").f1,
    }


def write_markdown(r: dict) -> None:
    n = r["new_gesture"]
    body = [
        "## A new gesture without retraining (leave-one-worker-out)",
        "",
        f"`{n['command']}`: {len(n['folds'])} folds ({', '.join(n['workers'])}) of {n['dataset'][0]}, workers "
        f"inspecting the assembly (G6) in some cycles; each fold's base model (configuration {n['spec_name']}) "
        "trained on the other workers' G1..G5, then G6 added from their inspections "
        f"(agent.recognition.add_class, codebook and other classes kept). {n['minutes']:.1f} min.",
        "",
        "| | before add_class | after |",
        "|---|---|---|",
        f"| G6 recall, segments (Table I style) | - | {r['new_gesture_lowo_recall']:.4f} "
        f"({n['new_recalled']}/{n['n_new']}) |",
        f"| G6 recall, online events | - | {r['new_gesture_online_recall']:.4f} "
        f"(precision {r['new_gesture_online_precision']:.4f}) |",
        f"| G1..G5 accuracy, segments | {r['existing_classes_accuracy_before']:.4f} | "
        f"{r['existing_classes_accuracy_after']:.4f} |",
        f"| G1..G5 event F1, online | {r['existing_classes_event_f1_before']:.4f} | "
        f"{r['existing_classes_event_f1_after']:.4f} |",
    ]
    write_section(ROOT / "docs" / "benchmarks.md", "new-gesture", "\n".join(body))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument(
        "--data", type=Path, required=True, help="a dataset whose workers inspect (make_dataset --inspection)"
    )
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", nargs="*", default=None, help="held-out workers (default: every worker)")
    ap.add_argument("--no-markdown", action="store_true", help="do not write docs/benchmarks.md (smoke runs)")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--command", default=None, help="the command line to record (default: this one)")
    args = ap.parse_args(argv)
    t0 = time.time()
    sessions = dataset.load_sessions(args.data, jobs=args.jobs)
    if not any(int(g) == NEW for s in sessions for g in s.segments[:, 0]):
        print(
            f"bench_new_gesture: {args.data}: no G{NEW} segment (make it with make_dataset --inspection)",
            file=sys.stderr,
        )
        return 1
    workers = args.workers or [s.worker_id for s in sessions]
    todo = [(args.data, w, SPEC, args.seed, sessions[0].fingerprint) for w in workers]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        folds = list(pool.map(run_fold, todo))
    res = summarise(folds)
    command = args.command or "python tools/bench_new_gesture.py " + " ".join(
        argv if argv is not None else sys.argv[1:]
    )
    doc = json.loads(args.out.read_text()) if args.out.exists() else {}
    doc.update(res)
    doc["new_gesture"] = {
        "command": command,
        "dataset": list(dataset.dataset_identity(args.data)),
        "workers": workers,
        "spec": SPEC,
        "spec_name": f"{SPEC['feature_set']}, K={SPEC['n_clusters']}, {SPEC['n_states']} states {SPEC['topology']}",
        "n_new": sum(f["n_new_scored"] for f in folds),
        "new_recalled": sum(f["new_recalled"] for f in folds),
        "folds": folds,
        "minutes": (time.time() - t0) / 60,
    }
    args.out.write_text(json.dumps(doc, indent=1, default=float) + "\n")
    if not args.no_markdown:
        write_markdown(doc)
    print(res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
