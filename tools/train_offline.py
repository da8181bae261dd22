#!/usr/bin/env python3
"""Train gesture models from recordings; evaluate them leave-one-worker-out (Tables I and II).

    python tools/train_offline.py --data data/workcell-7 --out models/default     # the bundled model
    python tools/train_offline.py --data data/workcell-7 --data data/workcell-dr-12 --out OUT  # both together
    python tools/train_offline.py --data data/workcell-7 --jackknife              # Tables I and II
    python tools/train_offline.py --data data/workcell-7 --jackknife --scheduler tcp://HOST:8786
    python tools/train_offline.py --adapt models/default --data NEW_WORKER_DIR --out models/w8   # one worker
    python tools/train_offline.py --add-class G6 --model models/default --data DIR --out models/g6  # a gesture

Pipeline: recordings -> perception (cached by recording hash) -> features -> segments (the
ground-truth gestures, and the gaps between them as examples of "no gesture") -> feature
scaling -> K-means -> one discrete HMM per class (agent.recognition.SequenceClassifier).
The training code is the ``agent.training`` package; this script parses arguments and prints.

Configurations: ``paper`` is the seed paper's (K = 15, 4 states, raw 10-D features); ``best``
is chosen among agent.training.configs.CANDIDATES by leave-one-worker-out cross-validation
*inside* the training workers only. The late-fusion parameters (paper's rule, the naive-Bayes and
graded alternatives) and the online spotter's null-rejection thresholds are learned the same
way: on cross-validated scores of the training workers, never on the worker under test.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from agent.errors import InputError
from agent.training.executors import LOCAL_CLUSTER
from agent.training.jackknife import jackknife, spotting_specs
from agent.training.model import train_full
from agent.training.tables import write_report

DEFAULT_DATA = Path("data/workcell-7")


def main(argv=None) -> int:
    try:
        return _main(argv)
    except InputError as exc:
        print(f"train_offline: {exc}", file=sys.stderr)
        return 1


def _main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument(
        "--data",
        type=Path,
        action="append",
        default=None,
        metavar="DIR",
        help=f"dataset directory (dataset.yaml + recordings; default {DEFAULT_DATA}); more than once: "
        "--out trains on the datasets' sessions together, each dataset's workers its own",
    )
    ap.add_argument("--out", type=Path, default=None, help="write the trained model directory here")
    ap.add_argument("--config", choices=("paper", "best"), default="best")
    ap.add_argument("--jackknife", action="store_true", help="leave-one-worker-out Tables I and II")
    ap.add_argument(
        "--spotting-specs",
        action="store_true",
        help="leave-one-worker-out: each fold's configuration for the online spotter, chosen on its training workers",
    )
    ap.add_argument("--report", type=Path, default=Path("docs/benchmarks/tables"), help="where the tables go")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2, help="local processes (and LocalCluster workers)")
    ap.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help=f"run the folds (and --out's spotting choice) on a Dask cluster: tcp://HOST:8786, or "
        f"{LOCAL_CLUSTER!r} for one on this machine (needs the dask extra; default: a local process pool)",
    )
    ap.add_argument(
        "--adapt",
        type=Path,
        default=None,
        metavar="MODEL",
        help="adapt MODEL to the one worker of --data (MAP emissions and durations, codebook kept); needs --out",
    )
    ap.add_argument(
        "--cycles",
        type=int,
        default=None,
        help="--adapt: use the first N cycles of each recording (default: all)",
    )
    ap.add_argument(
        "--tau",
        type=float,
        default=None,
        help="--adapt: prior weight (default agent.training.configs.ADAPTATION_TAU)",
    )
    ap.add_argument(
        "--add-class",
        default=None,
        metavar="NAME",
        help="add gesture NAME (G6..G8) to --model from its labelled examples in --data (the other "
        "classes, the codebook and the fusion kept); needs --out",
    )
    ap.add_argument("--model", type=Path, default=None, help="--add-class: the model directory to grow")
    args = ap.parse_args(argv)
    data = args.data or [DEFAULT_DATA]
    if len(data) > 1:
        for flag, given in (
            ("--jackknife", args.jackknife),
            ("--spotting-specs", args.spotting_specs),
            ("--adapt", args.adapt is not None),
            ("--add-class", args.add_class is not None),
        ):
            if given:
                ap.error(f"{flag} takes one --data, got {len(data)}: only --out trains on several")
        if len({d.resolve() for d in data}) < len(data):
            ap.error("--data: the same directory given twice")
    args.data = data[0]
    if args.add_class is not None:
        if args.model is None or args.out is None:
            ap.error("--add-class needs --model DIR and --out DIR")
        if args.adapt is not None:
            ap.error("--add-class and --adapt are separate steps: run one, then the other on its output")
        from agent.recognition.model_files import check_model_dir
        from agent.training.adapting import add_gesture_model

        path = add_gesture_model(
            args.model, args.data, args.out, args.add_class, seed=args.seed, jobs=args.jobs
        )
        print(check_model_dir(path))
        return 0
    if args.adapt is not None:
        if args.out is None:
            ap.error("--adapt needs --out DIR")
        if args.cycles is not None and args.cycles < 1:
            ap.error(f"--cycles must be >= 1, got {args.cycles}")
        if args.tau is not None and not args.tau > 0:
            ap.error(f"--tau must be > 0, got {args.tau}")
        from agent.recognition.model_files import check_model_dir
        from agent.training.adapting import adapt_model
        from agent.training.configs import ADAPTATION_TAU

        tau = ADAPTATION_TAU if args.tau is None else args.tau
        path = adapt_model(args.adapt, args.data, args.out, n_cycles=args.cycles, tau=tau, jobs=args.jobs)
        print(check_model_dir(path))
        return 0
    if not (args.jackknife or args.spotting_specs) and args.out is None:
        ap.error("give --out DIR (train a model), --jackknife or --spotting-specs (evaluate)")
    if args.spotting_specs:
        result = spotting_specs(args.data, args.seed, args.jobs, scheduler=args.scheduler)
        args.report.mkdir(parents=True, exist_ok=True)
        (args.report / "spotting_specs.json").write_text(json.dumps(result, indent=1, default=float))
        for f in result["folds"]:
            print(f["test_worker"], f["spec"], [round(x["inner_event_f1"], 3) for x in f["inner"]])
        print(f"spotting specs: {len(result['folds'])} folds in {result['minutes']:.1f} min -> {args.report}")
    if args.jackknife:
        result = jackknife(args.data, args.seed, args.jobs, scheduler=args.scheduler)
        write_report(result, args.report)
        (args.report / "jackknife.json").write_text(json.dumps(result, indent=1, default=float))
        print(f"jackknife: {len(result['workers'])} folds in {result['minutes']:.1f} min -> {args.report}")
    if args.out is not None:
        path = train_full(data, args.out, args.config, args.seed, args.jobs, args.scheduler)
        from agent.recognition.model_files import check_model_dir

        print(check_model_dir(path))
    return 0


if __name__ == "__main__":
    sys.exit(main())
