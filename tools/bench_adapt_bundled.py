#!/usr/bin/env python3
"""The bundled model adapted to people unlike workcell-7's: into adaptation.json.

    nice python tools/make_dataset.py --out data/stature-2.00 --seed 2000 --workers 2 --stature 2.0
    nice python tools/bench_adapt_bundled.py --data data/stature-2.00

The leave-one-worker-out figures of tools/bench_adaptation.py adapt to workers drawn like the
training ones. Here the model a cell receives (``models/default``, trained on workcell-7 only)
meets each worker of ``--data`` (a body or a cell it never saw), is MAP-adapted on that worker's
first 0, 1, 2 and 4 cycles as ``tools/train_offline.py --adapt`` does (by default with its prior
weights, ``agent.training.configs.ADAPTATION_TAU`` and ``ADAPTATION_DURATION_TAU``), and is scored on the
worker's cycles after the fourth: Table I accuracy on the isolated gestures and event F1 of the
segmental spotter decoding those cycles' stream, as tools/bench_adaptation.py scores them. Writes
``bundled_adapted[<dataset id>]`` into docs/benchmarks/adaptation.json (the other keys and
datasets kept) and its section of docs/benchmarks.md, one row per dataset.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import yaml
from bench_adaptation import adapted_on_cycles, condition_counts, summarise
from bench_report import write_section

from agent.recognition.model_files import load_model
from agent.training import configs, dataset
from agent.training.adapting import cycle_cut

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "benchmarks" / "adaptation.json"
KEY = "bundled_adapted"
CYCLES = (1, 2, 4)


def _shown(path: Path) -> str:
    p = path.resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(path)


def worker_figures(model, session, cycles, tau: float, duration_tau: float) -> dict:
    """One worker: the model adapted on its first k cycles (k = 0 and ``cycles``), each scored on
    the cycles after the last of ``cycles``."""
    clf, extras = model.classifier, model.extras
    x = dataset.session_features(session, extras["features"]["name"])
    cache: dict = {}
    t_test = cycle_cut(session, max(cycles))
    scored = [p for p in dataset.gesture_segments(session, x, False) if p[2] >= t_test]
    out: dict = {"worker": session.worker_id, "n_scored": len(scored)}
    for k in (0, *cycles):
        a_clf, a_ex = adapted_on_cycles(clf, extras, session, x, k, tau, duration_tau, cache)
        out[str(k)] = condition_counts(a_clf, a_ex, session, x, scored, t_test, cache)
    return out


def write_markdown(runs: dict) -> None:
    """One table: every dataset the bundled model was adapted on, as many cycles as each run had."""
    cycles = sorted({k for r in runs.values() for k in r["cycles"]})
    head = " | ".join(f"{k} cycle{'s' if k > 1 else ''}" for k in cycles)
    rows = [
        f"| people (dataset) | model | tau, duration_tau | gestures scored | unadapted | {head} |",
        "|---|---|---|---|---|" + "---|" * len(cycles),
    ]

    def cell(r, name):
        if f"accuracy_{name}" not in r:
            return "-"
        return f"{r['accuracy_' + name]:.3f} / {r['event_f1_' + name]:.3f}"

    for did, r in sorted(runs.items()):
        adapted = " | ".join(cell(r, f"adapted_{k}_cycles") for k in cycles)
        rows.append(
            f"| {did} | {r['model']} | {r['tau']:g}, {r['duration_tau']:g} | {r['n_scored']} | "
            f"{cell(r, 'unadapted')} | {adapted} |"
        )
    body = [
        "## The bundled model adapted to people it never saw",
        "",
        "A model (`models/default` is the bundled one, trained on workcell-7 only) MAP-adapted as "
        "`train_offline.py --adapt` adapts it, on each worker's first cycles, and scored on the worker's cycles "
        "after the last of them: Table I accuracy / event F1. Commands (dataset, then benchmark): "
        + "; ".join(f"`{r.get('dataset_command')}`, `{r['command']}`" for _, r in sorted(runs.items()))
        + ".",
        "",
        *rows,
    ]
    write_section(ROOT / "docs" / "benchmarks.md", "adaptation-bundled", "\n".join(body))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--data", type=Path, required=True, help="a dataset of people the model never saw")
    ap.add_argument("--model", type=Path, default=ROOT / "models" / "default")
    ap.add_argument("--cycles", type=int, nargs="+", default=list(CYCLES), help="cycles adapted on")
    ap.add_argument("--tau", type=float, default=configs.ADAPTATION_TAU, help="the emissions' prior weight")
    ap.add_argument(
        "--duration-tau",
        type=float,
        default=configs.ADAPTATION_DURATION_TAU,
        help="the durations' prior weight",
    )
    ap.add_argument("--no-markdown", action="store_true", help="do not write docs/benchmarks.md (smoke runs)")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    t0 = time.time()
    model = load_model(args.model)
    sessions = dataset.load_sessions(args.data, progress=False)
    workers = []
    for s in sessions:
        workers.append(worker_figures(model, s, tuple(args.cycles), args.tau, args.duration_tau))
        print(json.dumps({k: workers[-1][k] for k in ("worker", *map(str, (0, *args.cycles)))}), flush=True)
    r = {
        "command": "python tools/bench_adapt_bundled.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "dataset": list(dataset.dataset_identity(args.data)),
        "dataset_command": yaml.safe_load((args.data / "dataset.yaml").read_text()).get("command"),
        "model": _shown(args.model),
        "tau": args.tau,
        "duration_tau": args.duration_tau,
        "workers": [w["worker"] for w in workers],
        "cycles": list(args.cycles),
        "n_scored": sum(w["n_scored"] for w in workers),
        **summarise(workers, args.cycles),
        "per_worker": workers,
        "minutes": (time.time() - t0) / 60,
    }
    doc = json.loads(args.out.read_text()) if args.out.exists() else {}
    doc.setdefault(KEY, {})[r["dataset"][0]] = r
    args.out.write_text(json.dumps(doc, indent=1, default=float) + "\n")
    if not args.no_markdown:
        write_markdown(doc[KEY])
    print({k: v for k, v in r.items() if k.startswith(("accuracy", "event_f1"))})
    return 0


if __name__ == "__main__":
    sys.exit(main())
