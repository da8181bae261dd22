#!/usr/bin/env python3
"""Continuous benchmark: whole workcell-7 sessions through the online agent, leave-one-worker-out.

    python tools/bench_online.py --data data/workcell-7          # writes docs/benchmarks/online.json
    python tools/bench_online.py --data /tmp/wc-quick --quick    # seconds, a smoke run

For each worker: a model is trained on the six others (the configuration chosen for that fold on
those six by tools/train_offline.py --spotting-specs, the one that spots best; without that file
the `best` one of --jackknife; the paper's when --spec paper), then the agent
runs over the worker's unsegmented session with the virtual board on the session's clock.
Scored: gesture events (precision/recall/F1, start and end within 300 ms), claw opens (hand under
the claw when commanded / not / takes never opened), latency from the hand arriving under the claw
to the open command. Both spotting methods are compared. Speed, memory and start-up are measured
on the full agent (perception included) in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from bench_report import write_section

from agent.board.link import BoardLink
from agent.board.virtual_board import VirtualBoard
from agent.config import load_config
from agent.feature_stream import postures_from_arrays
from agent.online import DEFAULT_SPOTTER, SPOTTERS
from agent.online.demo import SimClock
from agent.online.evaluate import OnlineScore, score_run
from agent.online.runtime import CellAgent
from agent.recognition.model_files import LoadedModel, ModelProvenance
from agent.records import DepthFrame, SourceItem
from agent.training import configs, dataset
from agent.training.fitting import train_model

ROOT = Path(__file__).resolve().parent.parent


def replay_session(cfg, model, session, spotter: str) -> OnlineScore:
    """The agent over one cached session (perception replayed), claws on a virtual board."""
    clock = SimClock()
    board = VirtualBoard(clock=clock)
    link = BoardLink(board.serial(), cfg.board, clock=clock)
    # cached perception, no depth images: nothing for the geometry watch to check
    agent = CellAgent(cfg, model, link, spotter=spotter, geometry_watch=False)
    postures = postures_from_arrays(session.postures)
    imu = session.imu
    t = session.t
    empty = np.zeros((0, 0), np.uint16)
    t_prev = -np.inf
    for k, (tk, p) in enumerate(zip(t, postures)):
        clock.t = float(tk)
        agent.process(
            SourceItem(DepthFrame(k, float(tk), empty), imu.received_between(t_prev, float(tk))), posture=p
        )
        t_prev = float(tk)
    agent.finish(float(t[-1]))
    hand_at = {
        "right": session.truth["hand_at_right_claw"].astype(bool),
        "left": session.truth["hand_at_left_claw"].astype(bool),
    }
    return score_run(agent.gestures, agent.claw_opens, session.segments, t, hand_at)


def run_fold(args) -> dict:
    data_dir, test_worker, spec, seed = args
    cfg = load_config()
    sessions = dataset.load_sessions(data_dir, progress=False)
    train = [s for s in sessions if s.worker_id != test_worker]
    test = next(s for s in sessions if s.worker_id == test_worker)
    clf, extras = train_model(train, spec, seed)
    model = LoadedModel(clf, ModelProvenance("fold", "0" * 64), extras, Path(f"fold-{test_worker}"))
    out = {"test_worker": test_worker, "spec": spec}
    for sp in SPOTTERS:
        s = replay_session(cfg, model, test, sp)
        out[sp] = s.__dict__
    return out


def margin_check(sessions, cfg) -> dict:
    """How the interlock's position margin stands against perception: frames of every session
    where the perceived hand is inside the open radius while the true hand is not under the
    claw by the scene's own geometry (each one a wrong open if the rest agreed), at the configured margin and
    at half of it."""
    from agent.sim.scene import HAND_AT_CLAW_RADIUS_M

    r_true = HAND_AT_CLAW_RADIUS_M  # the scene's own "hand under the claw", not the config's
    r = cfg.interlock.interlock_radius_m
    margin = cfg.interlock.position_margin_m
    # the perceived distances of the frames whose true hand is outside the interlock radius
    seen = []
    for s in sessions:
        for claw, i, key in (
            (cfg.robot.right_claw_m, 2, "right_hand_m"),
            (cfg.robot.left_claw_m, 1, "left_hand_m"),
        ):
            d_true = np.linalg.norm(s.truth["points_m"][:, i] - np.asarray(claw), axis=1)
            d_seen = np.linalg.norm(s.postures[key] - np.asarray(claw), axis=1)
            seen.append(np.nan_to_num(d_seen, nan=np.inf)[d_true > r_true])
    seen = np.concatenate(seen)
    return {
        "position_margin_m": margin,
        "frames_inside_truly_outside": int(np.sum(seen <= r - margin)),
        "frames_inside_truly_outside_half_margin": int(np.sum(seen <= r - 0.5 * margin)),
    }


def _merge(folds, spotter) -> OnlineScore:
    total = OnlineScore()
    for f in folds:
        s = OnlineScore(**f[spotter])
        total.add(s)
    return total


def speed(model_dir: Path, n_frames: int = 240, repeats: int = 5) -> dict:
    """End-to-end agent frames/s on one core (frames rendered beforehand), per resolution.

    Each resolution runs ``repeats`` times with a fresh agent; the median run is reported (this
    machine's runs differ by up to 1.5x back to back), the slowest and fastest beside it. The
    geometry watch's cost: the same frames with the watch off, interleaved run by run, as the
    ratio of the two medians (``watch_cost_ratio_*``: frames/s with the watch over without).
    """
    from agent.online.runtime import CellAgent
    from agent.recognition.model_files import load_model
    from agent.sim import VirtualCell, workcell7

    cfg = load_config()
    model = load_model(model_dir)
    out = {}
    worker = workcell7().workers()[3]
    for w, h in ((320, 240), (640, 480)):
        cell = VirtualCell(cfg, worker, n_cycles=1, seed=99, resolution=(w, h))
        items = [cell.item(k) for k in range(0, min(n_frames, cell.n_frames))]
        runs, runs_off = [], []
        for _, watch in ((r, w) for r in range(repeats) for w in (True, False)):
            agent = CellAgent(cfg.with_camera(cell.camera_config), model, None, geometry_watch=watch)
            agent.process(items[0])
            t0, c0 = time.perf_counter(), time.process_time()
            per = []
            for it in items[1:]:
                a = time.perf_counter()
                agent.process(it)
                per.append(time.perf_counter() - a)
            total, cpu = time.perf_counter() - t0, time.process_time() - c0
            # frames per CPU second of this (single-threaded) process: what one core does,
            # even when other jobs share the machine; the wall-clock rate beside it
            (runs if watch else runs_off).append(
                ((len(items) - 1) / cpu, (len(items) - 1) / total, 1000 * float(np.median(per)))
            )
        runs.sort()
        runs_off.sort()
        mid = runs[len(runs) // 2]
        out[f"fps_{w}_watch_off"] = runs_off[len(runs_off) // 2][0]
        out[f"watch_cost_ratio_{w}"] = mid[0] / out[f"fps_{w}_watch_off"]
        out[f"fps_{w}"], out[f"fps_{w}_wall"], out[f"ms_per_frame_median_{w}"] = mid
        out[f"fps_{w}_range"] = [runs[0][0], runs[-1][0]]
    return out


STARTUP_CHILD = textwrap.dedent("""
    import sys, time
    t_start = float(sys.argv[1])
    from agent.config import load_config
    from agent.recognition.model_files import load_model
    from agent.online.runtime import CellAgent
    from agent.recording import RecordingReader
    cfg = load_config()
    rec = RecordingReader(sys.argv[3])
    agent = CellAgent(cfg.with_camera(rec.camera_config), load_model(sys.argv[2]), None)
    agent.process(rec[0])
    first = time.time() - t_start
    for k in range(1, min(len(rec), 600)):  # 40 s of work: the agent's steady state
        agent.process(rec[k])
    # VmHWM: this process's own peak (ru_maxrss would carry over the forking parent's)
    hwm = [line for line in open("/proc/self/status") if line.startswith("VmHWM")][0]
    print(first, int(hwm.split()[1]) / 1024.0)
""")


def startup_and_rss(model_dir: Path, recording: Path) -> dict:
    """Process start -> first processed frame (warm numba cache); peak RSS of the agent replaying
    a recording (warm cache: a cold run's numba compilation is not the agent's working set), and
    of the whole demo (virtual cell and virtual board included) beside it."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    runs = []
    for _ in range(3):  # the first run warms the cache
        t0 = time.time()
        r = subprocess.run(
            [sys.executable, "-c", STARTUP_CHILD, repr(t0), str(model_dir), str(recording)],
            capture_output=True,
            text=True,
            env=env,
            check=True,
        )
        runs.append([float(x) for x in r.stdout.split()])
    demo = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys, runpy; sys.argv = ['agent', '--fast', '--cycles', '1', "
            f"'--quiet', '--model', {str(model_dir)!r}]\ntry:\n    runpy.run_module('agent', run_name='__main__')\n"
            "except SystemExit:\n    pass\nprint(int([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1]) / 1024.0)",
        ],
        capture_output=True,
        text=True,
        env=env,
        check=True,
        cwd=ROOT,
    )
    return {
        "startup_s": min(r[0] for r in runs[1:]),
        "startup_cold_s": runs[0][0],
        "rss_mib": max(r[1] for r in runs[1:]),
        "rss_demo_mib": float(demo.stdout.split()[-1]),
    }


def _selection(inner: list) -> list:
    """A fold's candidates as the selection scored them on its training workers."""
    return [
        {
            "spec": _spec_name(c["spec"]),
            "inner_event_f1_mean": c["inner_event_f1"],
            "inner_event_f1_spread": c.get("inner_event_f1_spread"),
            "inner_event_f1_seeds": c.get("inner_event_f1_seeds"),
            "chosen": c.get("chosen"),
        }
        for c in inner
    ]


def _selection_lines(result: dict) -> list[str]:
    """How each fold's configuration was chosen, when the specs file recorded the seeds."""
    sel = result.get("selection") or {}
    if not sel or any(c["inner_event_f1_seeds"] is None for f in sel.values() for c in f):
        return []

    def cand(c) -> str:
        name = "/".join(c["spec"].split("/")[1:3])
        text = f"{name} {c['inner_event_f1_mean']:.3f} ({min(c['inner_event_f1_seeds']):.3f}-{max(c['inner_event_f1_seeds']):.3f})"
        return f"**{text}**" if c["chosen"] else text

    per_fold = "; ".join(f"{w} " + ", ".join(cand(c) for c in f) for w, f in sel.items())
    tested = ", ".join(f"{w} {f:.3f}" for w, f in result["fold_event_f1"].items())
    return [
        f"Each fold's configuration: {result['selection_rule']} (`docs/decisions/spotting-choice.md`). "
        f"Inner event F1, mean (seeds' range), clusters/states, the chosen in bold: {per_fold}. "
        f"Event F1 per held-out worker: {tested}.",
        "",
    ]


def _spec_name(spec: dict) -> str:
    return f"{spec['feature_set']}/{spec['n_clusters']}/{spec['n_states']}/{spec['topology']}"


def write_markdown(result: dict, path: Path) -> None:
    lines = [
        "## Online agent (continuous, leave-one-worker-out)",
        "",
        f"Command: `{result['command']}`; dataset {result['dataset'][0]} ({result['dataset'][1][:12]}...), "
        f"{result['n_folds']} folds; every session whole and unsegmented, the model never saw the worker. "
        f"Configurations: {result.get('spec_source', 'the jackknife')}: "
        + ", ".join(f"{w} {_spec_name(sp)}" for w, sp in result["specs"].items())
        + ".",
        "",
        *_selection_lines(result),
        "| spotter | event precision | event recall | event F1 | opens correct | wrong opens | takes opened | latency median / p95 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for sp in SPOTTERS:
        r = result["spotters"][sp]
        lines.append(
            f"| {sp} | {r['event_precision']:.3f} | {r['event_recall']:.3f} | {r['event_f1']:.3f} | "
            f"{r['correct_opens']} | {r['wrong_opens']} | {100 * r['claw_open_rate']:.1f} % ({r['takes'] - r['missed_opens']}/{r['takes']}) | "
            f"{r['open_latency_median_ms']:.0f} / {r['open_latency_p95_ms']:.0f} ms |"
        )
    lines += [
        "",
        f"End to end on one core (perception included, frames rendered beforehand): "
        f"{result['fps_320']:.0f} frames/s at 320x240 per CPU second (median of 5 runs, "
        f"{result['fps_320_range'][0]:.0f}-{result['fps_320_range'][1]:.0f}; {result['fps_320_wall']:.0f} by the wall clock, "
        f"{result['ms_per_frame_median_320']:.2f} ms median), {result['fps_640']:.0f} frames/s at 640x480 "
        f"({result['fps_640_wall']:.0f} wall, {result['ms_per_frame_median_640']:.2f} ms). "
        + (
            f"The geometry watch (a check every 0.5 s) leaves {100 * result['watch_cost_ratio_320']:.0f} % "
            f"(320x240) and {100 * result['watch_cost_ratio_640']:.0f} % (640x480) of the frames/s without it, "
            "same frames, runs interleaved. "
            if "watch_cost_ratio_320" in result
            else ""
        )
        + f"Peak RSS {result['rss_mib']:.0f} MiB replaying a recording ({result['rss_demo_mib']:.0f} MiB for the whole demo with the virtual cell); process start to first frame {result['startup_s']:.2f} s with a warm "
        f"numba cache ({result['startup_cold_s']:.1f} s cold). The paper: 12 frames/s in C++.",
        "",
        f"Interlock margin {100 * result['position_margin_m']:.1f} cm: frames of all sessions where the perceived hand is "
        f"inside the open radius while the true hand is outside the interlock radius: "
        f"{result['frames_inside_truly_outside']} (at half the margin: {result['frames_inside_truly_outside_half_margin']}).",
    ]
    write_section(path, "online", "\n".join(lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--data", type=Path, default=ROOT / "data" / "workcell-7")
    ap.add_argument(
        "--jackknife",
        type=Path,
        default=ROOT / "docs" / "benchmarks" / "tables" / "jackknife.json",
        help="the per-fold choices of tools/train_offline.py --jackknife",
    )
    ap.add_argument(
        "--spotting-specs",
        type=Path,
        default=ROOT / "docs" / "benchmarks" / "tables" / "spotting_specs.json",
        help="the per-fold choices of tools/train_offline.py --spotting-specs (preferred)",
    )
    ap.add_argument("--spec", choices=("best", "paper"), default="best")
    ap.add_argument(
        "--model", type=Path, default=ROOT / "models" / "default", help="model for the speed runs"
    )
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks" / "online.json")
    ap.add_argument(
        "--resources-only",
        action="store_true",
        help="re-measure start-up and memory only, keeping the other figures of --out",
    )
    ap.add_argument(
        "--speed-only",
        action="store_true",
        help="re-measure the frame loop's speed only (watch on and off), keeping the other figures of --out",
    )
    args = ap.parse_args(argv)
    if args.speed_only:
        result = json.loads(args.out.read_text())
        result.update(speed(args.model, 60 if args.quick else 240, 1 if args.quick else 5))
        args.out.write_text(json.dumps(result, indent=1, default=float))
        write_markdown(result, ROOT / "docs" / "benchmarks.md")
        print({k: v for k, v in result.items() if k.startswith(("fps_", "watch_", "ms_per"))})
        return 0
    sessions = dataset.load_sessions(args.data, jobs=args.jobs)
    if args.resources_only:
        result = json.loads(args.out.read_text())
        result.update(startup_and_rss(args.model, sessions[0].path))
        result.update(margin_check(sessions, load_config()))
        args.out.write_text(json.dumps(result, indent=1, default=float))
        write_markdown(result, ROOT / "docs" / "benchmarks.md")
        print({k: result[k] for k in ("startup_s", "startup_cold_s", "rss_mib", "rss_demo_mib")})
        return 0
    workers = [s.worker_id for s in sessions]
    chosen, source = {}, "paper"
    selection = {}
    if args.spec == "best" and args.spotting_specs.exists():
        spec_folds = json.loads(args.spotting_specs.read_text())["folds"]
        chosen = {f["test_worker"]: f["spec"] for f in spec_folds}
        selection = {f["test_worker"]: _selection(f["inner"]) for f in spec_folds}
        source = "train_offline.py --spotting-specs (chosen per fold on its training workers by event F1)"
    elif args.spec == "best" and args.jackknife.exists():
        jk = json.loads(args.jackknife.read_text())
        chosen = {f["test_worker"]: f["best"]["spec"] for f in jk["folds"] if "best" in f}
        source = "train_offline.py --jackknife (chosen per fold on its training workers by classification accuracy)"
    specs = {w: chosen.get(w, configs.PAPER) for w in workers}
    t0 = time.time()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        folds = list(pool.map(run_fold, [(args.data, w, specs[w], args.seed) for w in workers]))
    result = {
        "command": "python tools/bench_online.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "dataset": list(dataset.dataset_identity(args.data)),
        "n_folds": len(folds),
        "minutes": (time.time() - t0) / 60,
        "specs": specs,
        "spec_source": source,
        "spotters": {sp: _merge(folds, sp).summary() for sp in SPOTTERS},
        "fold_event_f1": {f["test_worker"]: OnlineScore(**f[DEFAULT_SPOTTER]).f1 for f in folds},
    }
    if selection:
        result["selection"] = selection
        result["selection_rule"] = (
            f"the simplest of {len(configs.SPOTTING_CANDIDATES)} candidates whose mean inner event F1 over "
            f"{configs.SPOTTING_SELECTION_SEEDS} seeds is within max({configs.SPOTTING_F1_TIE}, the seeds' spread) "
            "of the best mean"
        )
    # the headline is the agent's own method, not the one that did best on these test workers
    best = DEFAULT_SPOTTER
    result["spotter"] = best
    result.update(
        {
            k: result["spotters"][best][k]
            for k in (
                "event_f1",
                "event_precision",
                "event_recall",
                "wrong_opens",
                "claw_open_rate",
                "open_latency_p95_ms",
                "open_latency_median_ms",
            )
        }
    )
    result["wrong_opens"] = int(sum(result["spotters"][sp]["wrong_opens"] for sp in SPOTTERS))
    result.update(margin_check(sessions, load_config()))
    result.update(speed(args.model, 60 if args.quick else 240, 1 if args.quick else 5))
    result.update(startup_and_rss(args.model, sessions[0].path))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, default=float))
    if not args.quick:
        write_markdown(result, ROOT / "docs" / "benchmarks.md")
    print(json.dumps({k: v for k, v in result.items() if k not in ("specs",)}, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
