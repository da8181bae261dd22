#!/usr/bin/env python3
"""Generalisation benchmark: the bundled model on new workers, in cells unlike workcell-7's.

Writes ``docs/benchmarks/generalization.json`` and the "Generalisation" section of
``docs/benchmarks.md`` (between ``<!-- generalization -->`` and ``<!-- /generalization -->``).

    python tools/bench_generalization.py --jobs 2    # every scenario, 2 workers x 2 cycles each
    python tools/bench_generalization.py --quick     # one worker, one cycle, the default cell;
                                                     # writes nothing unless --json/--md

The scenarios, their workers and seeds are ``agent.sim.scenarios``. In each, the whole agent
(perception, spotting, fusion through the virtual board, assembly, interlock) runs with the
bundled model (``models/default``, trained on workcell-7 only) and a config describing the
scenario's true geometry; claw opens are judged by the scene's truth (the hand within the
interlock radius of the scene's claw), as the demo judges them. Hand errors and left/right
swaps are scored from the agent's own postures by ``tools/bench_perception.py``'s ``score``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from bench_perception import FrameSet, score
from bench_report import write_section

from agent.config import CellConfig, load_config
from agent.online import DEFAULT_SPOTTER
from agent.online.evaluate import OnlineScore, score_run
from agent.online.runtime import CellAgent

REPO = Path(__file__).resolve().parent.parent
N_CYCLES = 2
#: The floors of issue #17, every scenario: (operator, value).
FLOORS = {
    "hand_err_p95_m": ("<=", 0.08),
    "event_f1": (">=", 0.93),
    "wrong_opens": ("==", 0),
    "takes_opened": (">=", 0.98),
}


class PostureLog(CellAgent):
    """The cell agent, keeping each processed frame's posture with the frame's truth."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.seen = []

    def process(self, item, posture=None):
        report = super().process(item, posture)
        if report.posture is not None and item.truth is not None:
            self.seen.append((report.t, report.posture, item.truth))
        return report


def run_session(
    cfg: CellConfig, scene: CellConfig, model, worker, seed: int, n_cycles: int, geometry_watch: bool = True
) -> dict:
    """The agent on ``cfg`` over one session of ``worker`` in the virtual cell ``scene``
    (``geometry_watch=False``: without the watch that compares the cell with ``cfg``).

    The agent is assembled as ``agent.online.demo.run_demo`` assembles it (the virtual board on
    the cell's clock, IMU through the board), with the benchmark's worker instead of the demo's.
    Returns the run's score and the per-frame postures and truth.
    """
    from agent.board.link import BoardLink
    from agent.board.virtual_board import VirtualBoard
    from agent.online.demo import BoardFedCell, SimClock
    from agent.online.loop import run
    from agent.sim import VirtualCell

    clock = SimClock()
    board = VirtualBoard(clock=clock)
    link = BoardLink(board.serial(), cfg.board, clock=clock)
    cell = VirtualCell(scene, worker, n_cycles=n_cycles, seed=seed)
    source = BoardFedCell([cell], board, clock)
    agent = PostureLog(
        cfg, model, link, spotter=DEFAULT_SPOTTER, imu_from_source=False, geometry_watch=geometry_watch
    )
    res = run(agent, source, realtime=False, status=False)
    segs = np.array(source.segments, float).reshape(-1, 3)
    ft = np.array(source.frame_t[: res.n_frames])
    hand_at = {k: np.array(v[: res.n_frames], bool) for k, v in source.hand_at.items()}
    if len(segs):
        segs = segs[segs[:, 2] <= (ft[-1] if len(ft) else 0) + 1e-9]
    sc = score_run(agent.gestures, agent.claw_opens, segs, ft, hand_at)
    link.close_all()
    link.poll()
    postures = [p for _, p, _ in agent.seen]
    truths = [t for _, _, t in agent.seen]
    return {
        "score": sc,
        "claw_opens": list(agent.claw_opens),
        "geometry_alarms": agent.geometry.alarms,
        "segments": segs,
        "n_frames": res.n_frames,
        "est": np.array([np.stack([p.head_m, p.left_hand_m, p.right_hand_m]) for p in postures]).reshape(
            -1, 3, 3
        ),
        "ang": np.array([p.torso_angle_rad for p in postures], float),
        "label": np.array([t.label for t in truths], int),
        "points": np.array([t.points_m for t in truths], float).reshape(-1, 3, 3),
        "visible": np.array([t.visible for t in truths], bool).reshape(-1, 3),
        "torso": np.array([t.torso_angle_rad for t in truths], float),
        "t": np.array([t for t, _, _ in agent.seen], float),
    }


def _scenario_task(args) -> dict:
    """One (scenario, worker) session, in a pool process: everything rebuilt from the seeds."""
    name, worker_index, n_workers, n_cycles, model_dir = args
    from agent.recognition.model_files import load_model
    from agent.sim.scenarios import generalization_scenarios, scenario_workers, session_seed

    sc = next(s for s in generalization_scenarios(load_config()) if s.name == name)
    worker = scenario_workers(n_workers, sc.stature_m)[worker_index]
    model = load_model(Path(model_dir))
    t0 = time.perf_counter()
    out = run_session(sc.cell, sc.cell, model, worker, session_seed(worker_index), n_cycles)
    out.update(scenario=name, worker_index=worker_index, seconds=time.perf_counter() - t0)
    return out


def _finite(v):
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _met(value, op: str, floor: float):
    if value is None:
        return False
    return {"<=": value <= floor, ">=": value >= floor, "==": value == floor}[op]


def frame_set(sessions: list[dict]) -> tuple[FrameSet, np.ndarray, np.ndarray]:
    """The frames of ``sessions`` as bench_perception's FrameSet, with estimates and angles."""
    fs = FrameSet(
        t=np.concatenate([s["t"] for s in sessions]),
        session=np.concatenate([np.full(len(s["label"]), i) for i, s in enumerate(sessions)]),
        label=np.concatenate([s["label"] for s in sessions]),
        points=np.concatenate([s["points"] for s in sessions]),
        visible=np.concatenate([s["visible"] for s in sessions]),
        torso=np.concatenate([s["torso"] for s in sessions]),
    )
    return fs, np.concatenate([s["est"] for s in sessions]), np.concatenate([s["ang"] for s in sessions])


def figures(sessions: list[dict]) -> dict:
    """The reported figures of a set of sessions: perception from their postures vs truth,
    events and claw opens from their pooled scores."""
    fs, est, ang = frame_set(sessions)
    p = score(fs, est, ang)
    total = OnlineScore()
    for s in sessions:
        total.add(s["score"])
    o = total.summary()
    return {
        "n_frames": len(fs),
        "head_err_median_m": p["head_err_median_m"],
        "hand_err_median_m": p["hand_err_median_m"],
        "hand_err_p95_m": p["hand_err_p95_m"],
        "hand_miss_rate": p["hand_miss_rate"],
        "lr_swap_rate": p["lr_swap_rate"],
        "event_precision": o["event_precision"],
        "event_recall": o["event_recall"],
        "event_f1": o["event_f1"],
        "n_true_gestures": o["n_true_gestures"],
        "n_events": o["n_events"],
        "wrong_opens": o["wrong_opens"],
        "correct_opens": o["correct_opens"],
        "takes": o["takes"],
        "takes_opened": o["claw_open_rate"] if o["takes"] else None,
        "open_latency_median_ms": _finite(o["open_latency_median_ms"]),
        "open_latency_p95_ms": _finite(o["open_latency_p95_ms"]),
    }


def scenario_entry(sc, workers, sessions: list[dict]) -> dict:
    """One scenario's dict: what it is, its figures over all its sessions, per worker, floors."""
    cam = sc.cell.camera
    entry = {
        "what": sc.what,
        "camera": {
            "position_m": list(cam.position_m),
            "tilt_deg": cam.tilt_deg,
            "yaw_deg": cam.yaw_deg,
            "roll_deg": cam.roll_deg,
            "resolution": [cam.width, cam.height],
        },
        "bench_top_m": sc.cell.bench.top_height_m,
        "stature_m": sc.stature_m,
        **figures(sessions),
        "per_worker": {},
    }
    for s in sessions:
        w = workers[s["worker_index"]]
        f = figures([s])
        entry["per_worker"][w.worker_id] = {
            "sex": w.sex,
            "stature_m": round(w.stature_m, 4),
            "session_seed": s["session_seed"],
            **{k: f[k] for k in ("hand_err_median_m", "hand_err_p95_m", "lr_swap_rate", "event_f1")},
            **{k: f[k] for k in ("wrong_opens", "takes", "takes_opened")},
        }
    entry["floors_met"] = {k: _met(entry[k], op, v) for k, (op, v) in FLOORS.items()}
    entry["meets_floors"] = all(entry["floors_met"].values())
    return entry


def _fmt(v, unit=""):
    if v is None:
        return "–"
    if unit == "cm":
        return f"{100 * v:.1f}"
    if unit == "%":
        return f"{100 * v:.1f} %"
    if unit == "ms":
        return f"{v:.0f}"
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def markdown(res: dict) -> str:
    m = res["meta"]
    floors = ", ".join(f"`{k}` {op} {v:g}" for k, (op, v) in FLOORS.items())
    lines = [
        "## Generalisation",
        "",
        f"Produced by `python tools/bench_generalization.py --jobs {m['jobs']}` on {m['date']} ({m['machine']}, "
        f"{m['seconds']:.0f} s). The model `{m['model']}` (trained on `{m['model_dataset']}`, none of these "
        "workers) and the whole "
        f"agent with a config describing each cell's true geometry; {m['n_workers']} new workers "
        f"(`make_workers({m['n_workers']}, seed={m['workers_seed']})`, sessions {m['session_seed_base']}+) x "
        f"{m['n_cycles']} cycles per scenario; claw opens judged by the scene (`docs/virtual-cell.md`, "
        "Generalisation scenarios). Hand errors in cm over every frame where the hand is visible; events "
        f"matched within 300 ms. Floors, every scenario: {floors}. "
        f"{res['scenarios_meeting_floors']} of {res['n_scenarios']} scenarios meet them all.",
        "",
        "| scenario | hand med | hand p95 | hand miss | L/R swaps | precision | recall | F1 | wrong opens "
        "| takes opened | open latency p95 ms | floors |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in res["scenarios"].items():
        failed = [k for k, ok in s["floors_met"].items() if not ok]
        lines.append(
            f"| {name} | {_fmt(s['hand_err_median_m'], 'cm')} | {_fmt(s['hand_err_p95_m'], 'cm')} | "
            f"{_fmt(s['hand_miss_rate'], '%')} | {_fmt(s['lr_swap_rate'], '%')} | {_fmt(s['event_precision'])} | "
            f"{_fmt(s['event_recall'])} | {_fmt(s['event_f1'])} | {s['wrong_opens']} | "
            f"{_fmt(s['takes_opened'], '%')} of {s['takes']} | {_fmt(s['open_latency_p95_ms'], 'ms')} | "
            f"{'met' if not failed else 'NOT met: ' + ', '.join(failed)} |"
        )
    lines.append("")
    return "\n".join(lines)


def measure(
    names: list[str], n_workers: int, n_cycles: int, jobs: int = 1, model_dir: Path | None = None
) -> tuple[dict, list[dict]]:
    """Run the scenarios ``names`` with the model in ``model_dir`` (default: the bundled one);
    returns the benchmark's result and the sessions it ran."""
    from agent import models_dir
    from agent.recognition.model_files import load_model
    from agent.sim.scenarios import (
        SESSION_SEED_BASE,
        WORKERS_SEED,
        generalization_scenarios,
        scenario_workers,
        session_seed,
    )

    chosen = [s for s in generalization_scenarios(load_config()) if s.name in names]
    model_dir = model_dir if model_dir is not None else models_dir() / "default"
    model = load_model(model_dir)
    t_start = time.perf_counter()
    tasks = [(s.name, i, n_workers, n_cycles, str(model_dir)) for s in chosen for i in range(n_workers)]
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            done = list(pool.map(_scenario_task, tasks))
    else:
        done = [_scenario_task(t) for t in tasks]
    scenarios = {}
    for sc in chosen:
        workers = scenario_workers(n_workers, sc.stature_m)
        sessions = [d for d in done if d["scenario"] == sc.name]
        for d in sessions:
            d["session_seed"] = session_seed(d["worker_index"])
        scenarios[sc.name] = scenario_entry(sc, workers, sessions)
    res = {
        "n_scenarios": len(scenarios),
        "scenarios_meeting_floors": sum(s["meets_floors"] for s in scenarios.values()),
        "floors": {k: f"{op} {v:g}" for k, (op, v) in FLOORS.items()},
        "scenarios": scenarios,
        "meta": {
            "date": time.strftime("%Y-%m-%d"),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}",
            "model": model.path.name,
            "model_dataset": model.provenance.dataset_id,
            "spotter": DEFAULT_SPOTTER,
            "workers_seed": WORKERS_SEED,
            "session_seed_base": SESSION_SEED_BASE,
            "n_workers": n_workers,
            "n_cycles": n_cycles,
            "jobs": jobs,
            "seconds": round(time.perf_counter() - t_start, 1),
        },
    }
    return res, done


def write(res: dict, json_path: Path | None, md_path: Path | None) -> None:
    """The JSON file and the benchmarks.md section of ``res``."""
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(res, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    if md_path is not None:
        write_section(md_path, "generalization", markdown(res))


def main(argv=None) -> int:
    from agent.sim.scenarios import N_WORKERS, generalization_scenarios

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the default cell, 1 worker, 1 cycle")
    ap.add_argument("--scenarios", nargs="+", default=None, help="only these scenarios (names)")
    ap.add_argument("--workers", type=int, default=None, help=f"workers per scenario (default {N_WORKERS})")
    ap.add_argument("--cycles", type=int, default=None, help=f"cycles per session (default {N_CYCLES})")
    ap.add_argument("--jobs", type=int, default=1, help="processes (the machine is shared: 2 at most)")
    ap.add_argument("--model", type=Path, default=None, help="model directory (default: models/default)")
    ap.add_argument("--json", type=Path, default=None, help="default docs/benchmarks/generalization.json")
    ap.add_argument("--md", type=Path, default=None, help="default docs/benchmarks.md")
    args = ap.parse_args(argv)

    quick = args.quick
    known = [s.name for s in generalization_scenarios(load_config())]
    names = args.scenarios or (["default"] if quick else known)
    unknown = sorted(set(names) - set(known))
    if unknown:
        ap.error(f"unknown scenario(s) {', '.join(unknown)}; known: {', '.join(known)}")
    for opt in ("workers", "cycles", "jobs"):
        if getattr(args, opt) is not None and getattr(args, opt) < 1:
            ap.error(f"--{opt} must be >= 1, got {getattr(args, opt)}")
    res, _ = measure(
        names,
        args.workers or (1 if quick else N_WORKERS),
        args.cycles or (1 if quick else N_CYCLES),
        args.jobs,
        args.model,
    )
    res["meta"]["quick"] = quick
    for name, s in res["scenarios"].items():
        print(
            f"{name:15s} hand p95 {_fmt(s['hand_err_p95_m'], 'cm'):>5} cm  F1 {s['event_f1']:.3f}  "
            f"wrong opens {s['wrong_opens']}  takes opened {_fmt(s['takes_opened'], '%')}  "
            f"{'met' if s['meets_floors'] else 'NOT met'}"
        )
    default_json = REPO / "docs/benchmarks/generalization.json"
    write(
        res,
        args.json if args.json is not None else (None if quick else default_json),
        args.md if args.md is not None else (None if quick else REPO / "docs/benchmarks.md"),
    )
    print(f"done in {res['meta']['seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
