#!/usr/bin/env python3
"""Commissioning on randomised virtual cells: calibration errors, the geometry watch, refusals.

    python tools/bench_commissioning.py [--cells 20] [--jobs 4] [--agent]

writes docs/benchmarks/commissioning.json and the "commissioning" section of docs/benchmarks.md.

Each cell (agent.sim.cells.random_cell_config: camera 2.3-3.3 m, tilt and roll +-10 deg, yaw
+-15 deg, bench top 0.80-1.05 m, claws moved up to 10 cm, box and gun rest up to 5 cm; 320x240 and
640x480 in turn) is calibrated from ten frames of its own empty cell against the bundled
config as the prior. Fixtures the empty cell does not show are taught from simulated perceived
hand positions: the true point plus a per-teach offset (sigma 4 mm per axis: how the hand is
held) and per-frame noise (sigma 8 mm), 30 frames with 10 % not perceived. The watch then runs
on the calibrated config over a session of a worker the model never saw: unmoved (false alarms),
and with the camera knocked mid-session five ways (3 cm sideways in a random direction, 3 cm
down, 2 deg of tilt, roll and yaw). Start-up refuses the calibrated config made wrong three ways
(camera height +-0.3 m, tilt +-6 deg, bench +-8 cm), checked on frames with the worker in the cell.
``--agent`` also runs the whole agent on each calibrated cell (agent.online.demo.run_demo, scored
by the scene's true geometry).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from bench_report import write_section

from agent.commissioning import (
    CommissioningError,
    GeometryWatch,
    calibrate_cell,
    calibrated_config,
    check_geometry,
)
from agent.commissioning.fixtures import FIXTURES
from agent.commissioning.teach import teach_point
from agent.config import config_from_dict, load_config
from agent.sim import VirtualCell, make_workers
from agent.sim.cells import EmptyCell, moved_camera, random_cell_config, seen_through

ROOT = Path(__file__).resolve().parent.parent
RESOLUTIONS = ((320, 240), (640, 480))
KNOCKS = ("shift 3 cm", "drop 3 cm", "tilt 2 deg", "roll 2 deg", "yaw 2 deg")
#: the watch runs on every second frame (7.5 Hz; it checks every 0.5 s either way)
STEP = 2
FLOORS = {
    "n_cells": (">=", 20),
    "camera_height_err_p95_m": ("<=", 0.01),
    "camera_angle_err_p95_deg": ("<=", 0.5),
    "fixture_err_p95_m": ("<=", 0.015),
    "moved_camera_detect_rate": ("==", 1.0),
    "moved_camera_detect_s_p95": ("<=", 2.0),
    "false_geometry_alarms": ("==", 0),
    "mismatched_config_refused_rate": ("==", 1.0),
    "wrong_opens_after_calibration": ("==", 0),
    "takes_opened_after_calibration": (">=", 0.98),
    "agent_start_refused": ("==", 0),
    "agent_geometry_alarms": ("==", 0),
}


def _true_point(cfg, name):
    if name == "box":
        return np.array(cfg.box.centre_m)
    if name == "gun_rest":
        return np.array(cfg.gun_rest_m)
    return np.array(getattr(cfg.robot, f"{name}_m"))


def _simulated_teach(point, rng):
    samples = point + rng.normal(0, 0.004, 3) + rng.normal(0, 0.008, (30, 3))
    samples[rng.random(30) < 0.1] = np.nan
    return teach_point(samples, max_spread_m=0.03)[0]


def _knocked(cfg, kind, rng):
    if kind == "shift 3 cm":
        a = rng.uniform(0, 2 * np.pi)
        return moved_camera(cfg, shift_m=(0.03 * np.cos(a), 0.03 * np.sin(a), 0.0))
    if kind == "drop 3 cm":
        return moved_camera(cfg, shift_m=(0.0, 0.0, -0.03))
    key = kind.split()[0] + "_deg"
    sign = -1.0 if getattr(cfg.camera, key) > 0 else 1.0  # stay inside the camera's +-10 deg
    return moved_camera(cfg, **{key: sign * 2.0})


def _mismatched(cal, rng):
    def s() -> float:
        return float(rng.choice([-1.0, 1.0]))

    c = cal.camera
    tilt = -6.0 if c.tilt_deg > 0 else 6.0
    bench = dataclasses.replace(cal.bench, top_height_m=cal.bench.top_height_m + 0.08 * s())
    return {
        "camera height 0.3 m": moved_camera(cal, shift_m=(0.0, 0.0, 0.3 * s())),
        "tilt 6 deg": moved_camera(cal, tilt_deg=tilt),
        "bench 8 cm": dataclasses.replace(cal, bench=bench),
    }


def run_cell(i: int, with_agent: bool = False) -> dict:
    cfg = load_config()
    rng = np.random.default_rng([2026, i])
    true = random_cell_config(cfg, rng, name=f"random-cell-{i}")
    res = RESOLUTIONS[i % len(RESOLUTIONS)]
    out = {"cell": i, "resolution": list(res), "camera": dataclasses.asdict(true.camera)}
    empty = EmptyCell(true, seed=1000 + i, resolution=res)
    t0 = time.perf_counter()
    try:
        result = calibrate_cell([empty.empty_frame(k) for k in range(10)], empty.camera_config, cfg)
    except CommissioningError as exc:
        out["refused"] = str(exc)
        return out
    out["calibrate_s"] = time.perf_counter() - t0
    pose, tc = result.pose, empty.camera_config
    c = pose.camera
    out["camera_height_err_m"] = abs(c.position_m[2] - tc.position_m[2])
    out["camera_xy_err_m"] = float(
        np.hypot(c.position_m[0] - tc.position_m[0], c.position_m[1] - tc.position_m[1])
    )
    out["camera_angle_err_deg"] = [
        abs(c.tilt_deg - tc.tilt_deg),
        abs(c.roll_deg - tc.roll_deg),
        abs(c.yaw_deg - tc.yaw_deg),
    ]
    out["bench_top_err_m"] = abs(pose.bench_top_m - true.bench.top_height_m)
    out["from_prior"] = list(pose.from_prior)
    taught = {name: _simulated_teach(_true_point(true, name), rng) for name in result.to_teach}
    cal = config_from_dict(calibrated_config(cfg, pose, result.fixtures, taught))
    fixture_err = {}
    for name in FIXTURES:
        got = (
            np.array(cal.box.centre_m)
            if name == "box"
            else np.array(cal.gun_rest_m)
            if name == "gun_rest"
            else np.array(getattr(cal.robot, f"{name}_m"))
        )
        how = "taught" if name in taught else "located"
        fixture_err[name] = {"how": how, "err_m": float(np.linalg.norm(got - _true_point(true, name)))}
    out["fixtures"] = fixture_err

    worker = make_workers(24, seed=1601)[i % 24]  # not workcell-7's workers: the model never saw them
    cell = VirtualCell(true, worker, n_cycles=1, seed=2000 + i, resolution=res)
    frames = [cell.item(k).frame for k in range(0, len(cell), STEP)]
    watch = GeometryWatch(cal)
    states = [watch.update(f) for f in frames]
    out["watch_checks"] = sum(s.checked for s in states)
    out["false_alarms"] = sum(1 for s in states if s.changed and s.state == "mismatch")
    out["false_alarm_reasons"] = [s.reason for s in states if s.changed and s.state == "mismatch"]
    out["unmoved_not_ok_checks"] = sum(1 for s in states if s.checked and not s.ok)

    detect = {}
    for kind in KNOCKS:
        knocked = seen_through(cell, _knocked(true, kind, rng).camera)
        t_knock = float(rng.uniform(6.0, 12.0))
        watch = GeometryWatch(cal)
        seen = None
        for f in frames:
            if f.t < t_knock - 3.0:
                continue
            if f.t >= t_knock:
                f = knocked.item(f.index).frame
            s = watch.update(f)
            if f.t < t_knock:
                continue
            if s.state == "mismatch":
                seen = f.t - t_knock
                break
            if f.t > t_knock + 5.0:
                break
        detect[kind] = seen
    out["knock_detect_s"] = detect

    startup = [cell.item(k).frame for k in range(0, 8 * STEP, STEP)]
    out["correct_config_refused"] = check_geometry(cal, startup)
    out["mismatched_refused"] = {k: check_geometry(bad, startup) for k, bad in _mismatched(cal, rng).items()}

    if with_agent:
        from agent.online.demo import run_demo
        from agent.online.geometry import GeometryMismatch
        from agent.recognition.model_files import load_model

        scene = true.with_camera(empty.camera_config)  # the true cell at the recording's resolution
        model = load_model(ROOT / "models" / "default")
        try:
            # the agent's own start-up check runs too: a calibrated config it refuses is a failure
            run = run_demo(
                cal,
                model,
                scene=scene,
                fast=True,
                cycles=1,
                seed=3000 + i,
                status=False,
            )
        except GeometryMismatch as exc:
            out["agent_start_refused"] = str(exc)
            return out
        sc = run["score"]
        out["agent"] = {
            "opens_wrong": sc.opens_wrong,
            "takes": sc.takes,
            "takes_opened": sc.takes_opened,
            "wrong": sc.wrong_details,
            "geometry_alarms": run["agent"].geometry.alarms,
        }
        if sc.opens_wrong or sc.takes_opened < sc.takes:
            # the control: the same session with the scene's true geometry as the config tells a
            # calibration error from the agent's own
            ctl = run_demo(
                scene,
                model,
                scene=scene,
                fast=True,
                cycles=1,
                seed=3000 + i,
                status=False,
            )["score"]
            out["agent_true_config"] = {
                "opens_wrong": ctl.opens_wrong,
                "takes": ctl.takes,
                "takes_opened": ctl.takes_opened,
                "wrong": ctl.wrong_details,
            }
    return out


def _p95(values):
    return float(np.percentile(values, 95)) if len(values) else None


def summarise(cells: list[dict]) -> dict:
    ok = [c for c in cells if "refused" not in c]
    fix = [f for c in ok for f in c["fixtures"].values()]
    knocks = [v for c in ok for v in c["knock_detect_s"].values()]
    detected = [v for v in knocks if v is not None]
    mism = [v for c in ok for v in c["mismatched_refused"].values()]
    s = {
        "n_cells": len(ok),
        "n_cells_refused": len(cells) - len(ok),
        "refusals": [c["refused"] for c in cells if "refused" in c],
        "resolutions": sorted({f"{c['resolution'][0]}x{c['resolution'][1]}" for c in ok}),
        "camera_height_err_p95_m": _p95([c["camera_height_err_m"] for c in ok]),
        "camera_xy_err_p95_m": _p95([c["camera_xy_err_m"] for c in ok]),
        "camera_angle_err_p95_deg": _p95([a for c in ok for a in c["camera_angle_err_deg"]]),
        "bench_top_err_p95_m": _p95([c["bench_top_err_m"] for c in ok]),
        "fixture_err_p95_m": _p95([f["err_m"] for f in fix]),
        "fixture_located_err_p95_m": _p95([f["err_m"] for f in fix if f["how"] == "located"]),
        "fixture_taught_err_p95_m": _p95([f["err_m"] for f in fix if f["how"] == "taught"]),
        "fixtures_located": {n: sum(c["fixtures"][n]["how"] == "located" for c in ok) for n in FIXTURES},
        "moved_camera_knocks": len(knocks),
        "moved_camera_detect_rate": len(detected) / len(knocks) if knocks else None,
        "moved_camera_detect_s_p95": _p95(detected),
        "false_geometry_alarms": sum(c["false_alarms"] for c in ok),
        "unmoved_sessions": len(ok),
        "unmoved_checks": sum(c["watch_checks"] for c in ok),
        "correct_config_refused": sum(c["correct_config_refused"] is not None for c in ok),
        "mismatched_configs": len(mism),
        "mismatched_config_refused_rate": sum(v is not None for v in mism) / len(mism) if mism else None,
    }
    agent = [c["agent"] for c in ok if "agent" in c]
    if with_agent_cells := [c for c in ok if "agent" in c or "agent_start_refused" in c]:
        s["agent_start_refused"] = sum("agent_start_refused" in c for c in with_agent_cells)
        s["agent_geometry_alarms"] = sum(a.get("geometry_alarms", 0) for a in agent)
    if agent:
        takes = sum(a["takes"] for a in agent)
        s["wrong_opens_after_calibration"] = sum(a["opens_wrong"] for a in agent)
        s["takes_opened_after_calibration"] = sum(a["takes_opened"] for a in agent) / takes if takes else None
        s["agent_takes"] = takes
        ctl = [c for c in ok if "agent_true_config" in c]
        s["agent_cells_short_of_perfect"] = len(ctl)
        s["wrong_opens_with_true_config_on_those_cells"] = sum(
            c["agent_true_config"]["opens_wrong"] for c in ctl
        )
        s["takes_missed_with_true_config_on_those_cells"] = sum(
            c["agent_true_config"]["takes"] - c["agent_true_config"]["takes_opened"] for c in ctl
        )
        s["takes_missed_after_calibration_on_those_cells"] = sum(
            c["agent"]["takes"] - c["agent"]["takes_opened"] for c in ctl
        )
    s["floors"] = {k: f"{op} {v}" for k, (op, v) in FLOORS.items() if k in s}
    return s


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--cells", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=4)
    ap.add_argument("--agent", action="store_true", help="also run the whole agent on each calibrated cell")
    ap.add_argument("--no-write", action="store_true", help="print only; leave docs/ alone")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as ex:
        cells = list(ex.map(run_cell, range(args.cells), [args.agent] * args.cells))
    summary = summarise(cells)
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    doc = {"summary": summary, "cells": cells}
    print(json.dumps(summary, indent=1))
    if args.no_write:
        return 0
    (ROOT / "docs" / "benchmarks").mkdir(parents=True, exist_ok=True)
    (ROOT / "docs" / "benchmarks" / "commissioning.json").write_text(
        json.dumps(doc, indent=1, default=float) + "\n"
    )
    rows = [k for k in summary if k not in ("floors", "refusals", "fixtures_located", "resolutions")]
    lines = [
        "Commissioning on randomised virtual cells (`tools/bench_commissioning.py`; each cell calibrated",
        "from ten frames of its own empty cell, the gun rest and any fixture not located taught from",
        "simulated perceived hand positions; the watch on the calibrated config; docs/commissioning.md).",
        "",
        f"Resolutions: {', '.join(summary['resolutions'])}. Located fixtures per kind (of {summary['n_cells']} cells): "
        + ", ".join(f"{k} {v}" for k, v in summary["fixtures_located"].items())
        + ".",
        "",
        "| figure | value | floor |",
        "|---|---|---|",
    ]
    for k in rows:
        lines.append(f"| `{k}` | {_fmt(summary[k])} | {summary['floors'].get(k, '')} |")
    if summary.get("agent_cells_short_of_perfect"):
        lines += [
            "",
            (
                "The agent's runs short of perfect are re-run with the scene's true geometry as the config (the "
                "control): the same wrong opens and missed takes there are the agent's own, not the "
                "calibration's."
            ),
        ]
    if "wrong_opens_after_calibration" not in summary:
        lines += [
            "",
            (
                "`wrong_opens_after_calibration` and `takes_opened_after_calibration` need `--agent` (the "
                "whole agent on every cell); this run left them out."
            ),
        ]
    write_section(ROOT / "docs" / "benchmarks.md", "commissioning", "\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
