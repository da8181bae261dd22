#!/usr/bin/env python3
"""Is the virtual cell still as hard as a real one once it has what real cells have?

The paper's perception (``bench_perception``'s ``paper`` variant) and the paper's recogniser
(K = 15, 4 states, raw features; ``agent.training.configs.PAPER``), leave-one-worker-out, on
workcell-7's workers and session seeds in the plain cell and with the realism additions of
``agent/sim/realism.py`` on: all of them ("rough"), and with ``--each`` every addition alone.
Every cell of one run has the same workers, sessions and cycles, so two rows differ by the cell.
The paper measured 80 % on real workers (75-85 % is the band the cell is held to).

    nice -n 19 python tools/bench_realism.py --cycles 9            # plain and rough, 9 cycles/worker
    nice -n 19 python tools/bench_realism.py --each --cycles 2 --key each   # each addition alone

Writes ``docs/benchmarks/realism.json`` (keys of other runs are kept) and the "Realism" section
of ``docs/benchmarks.md``. Sessions are rendered in memory (no recordings) and their postures
cached in ``--cache`` by cell, worker, cycles and perception fingerprint.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np
from bench_perception import variants
from bench_report import write_section

from agent.config import CellConfig, load_config
from agent.feature_stream import claw_points, posture_arrays
from agent.perception import Perceiver, PerceptionParams
from agent.sim import VirtualCell, workcell7
from agent.sim.realism import Realism
from agent.training.configs import GESTURES, PAPER
from agent.training.dataset import CACHE_DIR, Session, perception_fingerprint
from agent.training.fitting import _features, _segments, fit, gesture_scores
from agent.training.tables import accuracy, confusion

REPO = Path(__file__).resolve().parent.parent
JSON_PATH = REPO / "docs" / "benchmarks" / "realism.json"
#: the recognition figures' file: the main run's paper-configuration accuracy goes there too
RECOGNITION_JSON = REPO / "docs" / "benchmarks" / "recognition.json"
MD_PATH = REPO / "docs" / "benchmarks.md"
MARKER = "realism"
#: the band the paper's configuration must stay in (the paper: 80 % on real workers)
PAPER_BAND = (0.75, 0.85)
#: the recogniser's seed, as tools/train_offline.py --jackknife uses by default
SEED = 0


def paper_perception(cfg: CellConfig) -> PerceptionParams:
    cfg_p, params, _ = variants(cfg)["paper"]
    assert cfg_p is cfg  # the paper row runs on the cell config as it is
    return params


def session(cfg, params, worker, n_cycles, seed, realism: Realism, cache: Path) -> Session:
    """One worker's session in the cell, through the paper's perception (cached)."""
    h = hashlib.sha256((perception_fingerprint(cfg) + repr(params) + json.dumps(realism.to_dict())).encode())
    for src in sorted((REPO / "agent" / "sim").glob("*.py")):  # the cell's code renders the frames
        h.update(src.read_bytes())
    fp = h.hexdigest()[:16]
    path = cache / f"realism-{worker.worker_id}-s{seed}-c{n_cycles}-{fp}.npz"
    cell = VirtualCell(cfg, worker, n_cycles=n_cycles, seed=seed, realism=realism)
    segments = np.array([[s.label, s.t_start, s.t_end] for s in cell.segments], float)
    if not path.exists():
        perceiver = Perceiver(cfg, params)
        postures = [perceiver.process(item.frame) for item in cell]
        arrays = {f"posture_{k}": v for k, v in posture_arrays(postures).items()}
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, **arrays)
        tmp.replace(path)
    with np.load(path, allow_pickle=False) as z:
        post = {k[len("posture_") :]: z[k] for k in z.files}
    return Session(
        worker.worker_id,
        path,
        cell.fps,
        post["t"],
        post,
        {},
        segments,
        cell.imu_between(-1.0, 0.0),
        claws_m=claw_points(cfg),
    )


def lowo_paper(sessions: list[Session]) -> dict:
    """Leave-one-worker-out with the paper's recogniser on depth: accuracy and Table I."""
    cache: dict = {}
    X = _features(sessions, PAPER, cache)
    segs = _segments(sessions, X)
    y_true, y_pred = [], []
    for test in sessions:
        clf = fit([x for s in sessions if s is not test for x in segs[s.worker_id]], PAPER, SEED)
        gestures = [x for x in segs[test.worker_id] if x[1] != 0]
        raw, _ = gesture_scores(clf, gestures)
        y_true += [x[1] for x in gestures]
        y_pred += list(np.array(GESTURES)[np.argmax(raw, axis=1)])
    m = confusion(y_true, y_pred)
    return {"accuracy": accuracy(m), "confusion": m[:, :5].tolist(), "n_gestures": int(m.sum())}


def run_cell(cfg, params, realism, cycles, cache) -> dict:
    wc = workcell7()
    t0 = time.process_time()
    sessions = [
        session(cfg, params, w, c, wc.session_seed(i), realism, cache)
        for i, (w, c) in enumerate(zip(wc.workers(), cycles))
    ]
    out = lowo_paper(sessions)
    out["cpu_s"] = round(time.process_time() - t0, 1)
    print(f"  {realism.label():>20}: {out['accuracy']:.3f} ({out['n_gestures']} gestures, {out['cpu_s']} s)")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realism", default="rough", help="the additions of the 'rough' row (default: all)")
    ap.add_argument("--each", action="store_true", help="also every addition alone")
    ap.add_argument("--cycles", type=int, default=None, help="cycles per worker (default: workcell-7's)")
    ap.add_argument("--key", default="main", help="name of this run in the JSON (runs are kept side by side)")
    ap.add_argument("--cache", type=Path, default=CACHE_DIR, help="postures cache directory")
    ap.add_argument("--json", type=Path, default=JSON_PATH)
    ap.add_argument("--markdown", type=Path, default=MD_PATH)
    ap.add_argument(
        "--recognition-json", type=Path, default=RECOGNITION_JSON, help="where the main run's key also goes"
    )
    ap.add_argument("--render-only", action="store_true", help="rewrite the Markdown section from the JSON")
    args = ap.parse_args(argv)
    if args.render_only:
        write_section(
            args.markdown, MARKER, render_section(json.loads(args.json.read_text(encoding="utf-8")))
        )
        return 0
    if args.cycles is not None and args.cycles < 1:
        ap.error(f"--cycles must be >= 1, got {args.cycles}")
    cfg = load_config()
    params = paper_perception(cfg)
    wc = workcell7()
    cycles = wc.cycles() if args.cycles is None else [args.cycles] * wc.n_workers
    args.cache.mkdir(parents=True, exist_ok=True)
    rough = Realism.parse(args.realism)
    cells = {"plain": Realism(), "rough": rough}
    if args.each:
        cells.update({n: Realism.only(n) for n in Realism.names()})
    t0 = time.time()
    rows = {name: run_cell(cfg, params, r, cycles, args.cache) for name, r in cells.items()}
    run = {
        "cycles_per_worker": cycles,
        "workers": wc.n_workers,
        "rough": rough.to_dict(),
        "cells": rows,
        "minutes": round((time.time() - t0) / 60.0, 1),
        "command": "python tools/bench_realism.py "
        + " ".join(_public(argv if argv is not None else sys.argv[1:])),
    }
    figures = json.loads(args.json.read_text(encoding="utf-8")) if args.json.exists() else {}
    figures.setdefault("runs", {})[args.key] = run
    if args.key == "main":
        figures["lowo_accuracy_depth_paper_perception_paper"] = rows["rough"]["accuracy"]
        figures["lowo_accuracy_depth_paper_perception_paper_plain"] = rows["plain"]["accuracy"]
        figures["paper_band"] = list(PAPER_BAND)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(figures, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    if args.key == "main":
        write_recognition_keys(args.recognition_json, rows, cycles, run["command"])
    write_section(args.markdown, MARKER, render_section(figures))
    return 0


def write_recognition_keys(path: Path, rows: dict, cycles: list[int], command: str) -> None:
    """The main run's paper-configuration accuracies into recognition.json, its other keys kept:
    the cell with the realism additions (the key the recognition floors name) and the plain one."""
    rec = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
    rec["lowo_accuracy_depth_paper_perception_paper"] = rows["rough"]["accuracy"]
    rec["lowo_accuracy_depth_paper_perception_paper_plain"] = rows["plain"]["accuracy"]
    rec["paper_perception_paper_cycles_per_worker"] = list(cycles)
    rec["paper_perception_paper_command"] = command
    path.write_text(json.dumps(rec, indent=2, sort_keys=True) + "\n", encoding="utf-8")


def _public(argv: list[str]) -> list[str]:
    """The command's arguments without where this machine keeps its caches and outputs."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a in ("--cache", "--json", "--markdown"):
            skip = True
        elif not a.startswith(("--cache=", "--json=", "--markdown=")):
            out.append(a)
    return out


def _table(m) -> str:
    head = "| in \\ out | " + " | ".join(f"G{g}" for g in GESTURES) + " |\n|---|" + "---|" * len(GESTURES)
    return head + "".join(
        f"\n| G{g} | " + " | ".join(str(v) for v in row) + " |" for g, row in zip(GESTURES, m)
    )


def render_section(figures: dict) -> str:
    lines = [
        "## Realism: the paper's configuration in a rougher cell",
        "",
        "`tools/bench_realism.py`: the paper's perception (`bench_perception`'s `paper` row) and the paper's "
        "recogniser (K = 15, 4 states, raw features), leave-one-worker-out on depth, on workcell-7's workers "
        "and session seeds in the plain cell and with what `agent/sim/realism.py` adds (docs/virtual-cell.md, "
        f"What real cells add). The paper measured 80 % on real workers; the cell is held to "
        f"{100 * PAPER_BAND[0]:.0f}-{100 * PAPER_BAND[1]:.0f} %. Every row of a run has the same workers, "
        "sessions and cycles; fewer cycles than workcell-7's 18-19 per worker train the HMMs on less, so "
        "compare rows within a run. ± is the binomial standard error of the accuracy.",
    ]
    for key, run in sorted(figures.get("runs", {}).items(), key=lambda kv: kv[0] != "main"):
        c = run["cycles_per_worker"]
        lines += [
            "",
            f"Run `{key}` ({sum(c)} cycles, {min(c)}-{max(c)} per worker; `{run['command']}`, "
            f"{run['minutes']} min):",
            "",
            "| cell | accuracy | gestures | G3→G4 | G4→G3 |",
            "|---|---|---|---|---|",
        ]
        order = ["plain", "rough", *Realism.names()]
        for name, row in sorted(run["cells"].items(), key=lambda kv: order.index(kv[0])):
            m, p, n = row["confusion"], row["accuracy"], row["n_gestures"]
            se = 100 * (p * (1 - p) / max(n, 1)) ** 0.5
            lines.append(f"| {name} | {100 * p:.1f} ± {se:.1f} % | {n} | {m[2][3]} | {m[3][2]} |")
        if key == "main":
            for name in ("plain", "rough"):
                lines += [
                    "",
                    f"Table I, {name} cell (run `main`):",
                    "",
                    _table(run["cells"][name]["confusion"]),
                ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
