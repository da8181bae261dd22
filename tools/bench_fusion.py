#!/usr/bin/env python3
"""Screwgun IMU benchmark: Table II beside Table I, the gun motion detector against truth.

    python tools/bench_fusion.py --data data/workcell-7     # after tools/train_offline.py --jackknife

Reads the jackknife's per-fold results (docs/benchmarks/tables/jackknife.json: depth-only and
fused labels of every test segment, with fusion thresholds learned on the training workers only)
and measures, on every frame of every session: the detector's F1 against the virtual cell's
gun-in-hand truth, and on the frames the gun lies on the bench (a second after a put-down) the
share called still and the share called moving; then the detector on real IMU recordings
(tools/real_imu.py), labelled still and moving. It also replays
every fold with the IMU dead (every verdict unknown): accuracy must equal depth-only and every
decision must be flagged depth-only. Writes docs/benchmarks/fusion.json and a section of
docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from bench_report import write_section

from agent.fusion import fusion_from_manifest
from agent.fusion.motion import GunMotion
from agent.records import ImuBatch
from agent.training import configs, dataset
from agent.training.tables import KIND_OF_RULE, TITLES, table_markdown

ROOT = Path(__file__).resolve().parent.parent
RULE_NAMES = {
    "depth": "depth only (Table I)",
    "fused_paper": "paper's rule, rejected G4 = no gesture",
    "fused_runner_up": "paper's rule, rejected G4 = runner-up",
    "fused_nb": "naive Bayes (moved / still)",
    "fused_graded": "graded naive Bayes (still / brief / sustained motion)",
}


#: the detector must call a gun lying on the bench still within this time of the put-down
#: (before it the gun settles, rocking on its base, and the centred windows still see the hand)
STILL_WITHIN_S = 1.0


def lying_on_bench(t: np.ndarray, gun_moving: np.ndarray) -> np.ndarray:
    """(T,) bool: frames the gun lies on the bench, more than STILL_WITHIN_S after a put-down."""
    held = gun_moving.astype(bool)
    since_put = np.full(t.shape[0], np.inf)
    for k in np.flatnonzero(held[:-1] & ~held[1:]) + 1:
        later = t >= t[k]
        since_put[later] = np.minimum(since_put[later], t[later] - t[k])
    return ~held & (since_put >= STILL_WITHIN_S)


def session_sensor(session) -> str:
    from agent.recording import RecordingReader

    if isinstance(session, CellImuSession):
        return session.sensor
    with RecordingReader(session.path) as rec:
        return str(rec.meta.get("imu_sensor", "mpu6050"))


def motion_scores(sessions) -> dict:
    tp = fp = fn = 0
    rest_false = rest_n = unknown = n = 0
    lying_still = lying_false = lying_n = 0
    per_sensor: dict[str, list[int]] = {}
    for s in sessions:
        det = dataset.session_gun_detector(s)
        state = det.states_at(s.t)
        truth = s.truth["gun_moving"].astype(bool)
        pred = state == GunMotion.MOVING
        known = state != GunMotion.UNKNOWN
        unknown += int((~known).sum())
        n += len(state)
        tp += int((pred & truth).sum())
        fp += int((pred & ~truth).sum())
        fn += int((~pred & truth).sum())
        rest = ~truth
        rest_n += int(rest.sum())
        rest_false += int((pred & rest).sum())
        lying = lying_on_bench(s.t, truth)
        still = int(np.sum(lying & (state == GunMotion.STILL)))
        lying_still += still
        lying_false += int(np.sum(lying & pred))
        lying_n += int(lying.sum())
        acc = per_sensor.setdefault(session_sensor(s), [0, 0])
        acc[0] += still
        acc[1] += int(lying.sum())
    prec = tp / (tp + fp) if tp + fp else 0.0
    rec = tp / (tp + fn) if tp + fn else 0.0
    out = {
        "motion_f1": 2 * prec * rec / (prec + rec) if prec + rec else 0.0,
        "motion_precision": prec,
        "motion_recall": rec,
        "motion_false_rate_at_rest": lying_false / max(lying_n, 1),
        "motion_false_rate_not_held": rest_false / max(rest_n, 1),
        "motion_still_recall": lying_still / max(lying_n, 1),
        "motion_still_within_s": STILL_WITHIN_S,
        "motion_unknown_rate": unknown / max(n, 1),
        "n_frames": n,
    }
    for name, (k, m) in sorted(per_sensor.items()):
        out[f"motion_still_recall_{name}"] = k / max(m, 1)
    return out


@dataclass
class CellImuSession:
    """The IMU and gun truth of one dataset session, straight from the virtual cell."""

    worker_id: str
    t: np.ndarray  # (T,) frame times
    truth: dict
    imu: ImuBatch
    sensor: str
    #: workcell-7's sessions have no cell of their own (the detector runs with the config's)
    config: None = None


def cell_imu_sessions() -> list[CellImuSession]:
    """make_dataset's workers, cycles and seeds, IMU and gun truth only (the depth frames do
    not depend on the IMU, so nothing else of a session is needed for the detector figures)."""
    from agent.config import load_config
    from agent.sim import VirtualCell, workcell7

    cfg = load_config()
    cell7 = workcell7()
    workers, cycles = cell7.workers(), cell7.cycles()
    out = []
    for i, (w, c) in enumerate(zip(workers, cycles)):
        cell = VirtualCell(cfg, w, n_cycles=c, seed=cell7.session_seed(i))
        t = np.arange(cell.n_frames) / cell.fps
        held = np.array([cell.script.gun.held_at(x) for x in t])
        s = cell.imu
        imu = ImuBatch(s.board_t, s.host_t, s.counter, s.accel_mps2, s.gyro_rps)
        out.append(CellImuSession(w.worker_id, t, {"gun_moving": held}, imu, s.sensor))
    return out


def refuse_with(folds, sessions, configs=("paper", "best")) -> dict:
    """Each fold's learned rules fed the detector's verdicts on ``sessions`` (same workers)."""
    by_id = {s.worker_id: s for s in sessions}
    kinds = {
        "fused_paper": "fusion_paper",
        "fused_runner_up": "fusion_runner_up",
        "fused_nb": "fusion_nb",
        "fused_graded": "fusion_graded",
    }
    out = {}
    for cfgname in configs:
        right = dict.fromkeys(kinds, 0)
        total = 0
        for f in folds:
            r = f[cfgname]
            det = dataset.session_gun_detector(by_id[f["test_worker"]])
            found = [det.segment_verdict(a, b) for a, b in r["spans"]]
            verdicts = [int(v.verdict) for v in found]
            shares = [float(v.moving_share) for v in found]
            pf, raw, y = np.array(r["log_lik_per_frame"]), np.array(r["log_lik"]), np.array(r["y_true"])
            for kind, key in kinds.items():
                labels, _ = fusion_from_manifest(r[key]).predict(pf, verdicts, raw, moving_share=shares)
                right[kind] += int(np.sum(labels == y))
            total += len(y)
        for kind in kinds:
            out[f"lowo_accuracy_{kind}_{cfgname}_cell_imu"] = right[kind] / max(total, 1)
    return out


def real_recording_scores() -> dict:
    """The detector with the cell's settings on the real recordings of tools/real_imu.py."""
    import dataclasses

    import real_imu

    from agent.config import load_config

    cfg = load_config().gun_motion
    # a tool never put down: the rest test never passes, the bias comes from the steady hand
    no_rest = dataclasses.replace(cfg, bias_quiet_gyro_std_rps=1e-9)
    try:
        recordings = real_imu.load_recordings()
    except real_imu.RecordingsMissing as e:
        raise SystemExit(str(e)) from None
    per: dict[str, dict] = {}
    tot = np.zeros(6, np.int64)  # still: n, still, moving; moving: n, moving; still w/o rest: still
    for r in recordings:
        st, st_nr = real_imu.detector_on(r, cfg), real_imu.detector_on(r, no_rest)
        s, m = r.mask(r.still), r.mask(r.moving)
        row = np.array(
            [
                s.sum(),
                np.sum(s & (st == GunMotion.STILL)),
                np.sum(s & (st == GunMotion.MOVING)),
                m.sum(),
                np.sum(m & (st == GunMotion.MOVING)),
                np.sum(s & (st_nr == GunMotion.STILL)),
            ]
        )
        tot += row
        per[r.name] = {
            "sensor": r.sensor,
            "rate_hz": round(r.rate_hz, 2),
            "still_s": round(float(s.sum()) / r.rate_hz, 2),
            "moving_s": round(float(m.sum()) / r.rate_hz, 2),
            "still_recall": float(row[1] / row[0]) if row[0] else None,
            "still_recall_without_rest": float(row[5] / row[0]) if row[0] else None,
            "moving_recall": float(row[4] / row[3]) if row[3] else None,
        }
    return {
        "real_imu_source": f"{real_imu.DISTRIBUTION} test data (tools/real_imu.py)",
        "real_imu_still_recall": float(tot[1] / max(tot[0], 1)),
        "real_imu_still_called_moving": float(tot[2] / max(tot[0], 1)),
        "real_imu_moving_recall": float(tot[4] / max(tot[3], 1)),
        "real_imu_still_recall_without_rest": float(tot[5] / max(tot[0], 1)),
        "real_imu_recordings": per,
    }


def dead_imu(folds, config: str) -> dict:
    same = flagged = total = 0
    for f in folds:
        r = f[config]
        pf, raw = np.array(r["log_lik_per_frame"]), np.array(r["log_lik"])
        for key in ("fusion_paper", "fusion_runner_up", "fusion_nb", "fusion_graded"):
            fusion = fusion_from_manifest(r[key])
            # a dead IMU gives no verdict and no moving share
            labels, depth_only = fusion.predict(
                pf, [int(GunMotion.UNKNOWN)] * len(pf), raw, moving_share=[float("nan")] * len(pf)
            )
            same += int(np.sum(labels == np.array(r["y_depth"])))
            flagged += int(np.sum(depth_only))
            total += len(pf)
    return {
        "dead_imu_equals_depth_only": same == total,
        "dead_imu_all_flagged": flagged == total,
        "dead_imu_segments": total,
    }


def g4_scores(m: np.ndarray) -> tuple[float, float]:
    tp = m[3, 3]
    return float(tp / max(m[3].sum(), 1)), float(tp / max(m[:, 3].sum(), 1))


def remaining_errors(folds, config: str, kind: str) -> dict:
    """The segments ``kind`` still gets wrong, counted by (true, fused, gun verdict), most first."""
    names = {
        int(GunMotion.UNKNOWN): "unknown",
        int(GunMotion.STILL): "still",
        int(GunMotion.MOVING): "moving",
    }
    counts: dict[str, int] = {}
    for f in folds:
        r = f[config]
        for t, p, g in zip(r["y_true"], r["y_" + kind], r["gun_verdict"]):
            if t != p:
                key = f"G{t}->{f'G{p}' if p else 'none'} gun {names[int(g)]}"
                counts[key] = counts.get(key, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--data", type=Path, default=ROOT / "data" / "workcell-7")
    ap.add_argument(
        "--jackknife", type=Path, default=ROOT / "docs" / "benchmarks" / "tables" / "jackknife.json"
    )
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks" / "fusion.json")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--motion-source",
        choices=("dataset", "cell"),
        default="dataset",
        help="detector figures on the dataset's sessions, or on the virtual cell's IMU of the same "
        "sessions (no rendering, no perception); with `cell` the jackknife's rules are also fed the "
        "cell's verdicts (the *_cell_imu keys)",
    )
    args = ap.parse_args(argv)
    if not args.jackknife.exists():
        raise SystemExit(f"{args.jackknife}: run tools/train_offline.py --jackknife first")
    jk = json.loads(args.jackknife.read_text())
    tables = jk["tables"]
    result = {"dataset": jk["dataset"], "jackknife_minutes": jk["minutes"]}
    for cfgname in ("paper", "best"):
        for kind in TITLES:
            key = f"{cfgname}/{kind}"
            if key not in tables:
                continue
            m = np.array(tables[key]["confusion"])
            result[f"lowo_accuracy_{kind}_{cfgname}"] = tables[key]["accuracy"]
            r, p = g4_scores(m)
            result[f"g4_recall_{kind}_{cfgname}"], result[f"g4_precision_{kind}_{cfgname}"] = r, p
    # the headline keys. `paper`: the paper's configuration with the paper's rule, in the
    # reading its Table II implies (a rejected G4 falls back to the runner-up); the literal
    # reading (rejected = no gesture, counted as an error) is reported beside it.
    result["lowo_accuracy_fused_paper"] = result.get("lowo_accuracy_fused_runner_up_paper")
    result["lowo_accuracy_fused_paper_literal"] = result.get("lowo_accuracy_fused_paper_paper")
    # `best`: the rule the trained model uses (configs.FUSION_USE), fixed before the
    # jackknife; taking the rule with the best test accuracy would choose it on the test workers
    best_kind = KIND_OF_RULE[configs.FUSION_USE]
    result["lowo_accuracy_fused_best"] = result.get(f"lowo_accuracy_{best_kind}_best")
    result["best_fusion_rule"] = best_kind
    result["g4_recall"] = result.get(f"g4_recall_{best_kind}_best")
    result["g4_precision"] = result.get(f"g4_precision_{best_kind}_best")
    if all("best" in f and "y_" + best_kind in f["best"] for f in jk["folds"]):
        result["remaining_errors_best"] = remaining_errors(jk["folds"], "best", best_kind)
    if args.motion_source == "cell":
        sessions = cell_imu_sessions()
        result["motion_source"] = "virtual cell IMU of the dataset's sessions (tools/make_dataset.py seeds)"
        result.update(refuse_with(jk["folds"], sessions))
    else:
        sessions = dataset.load_sessions(args.data, jobs=args.jobs)
        result["motion_source"] = "dataset sessions"
    result.update(motion_scores(sessions))
    result.update(real_recording_scores())
    for cfgname in ("paper", "best"):
        if all(cfgname in f for f in jk["folds"]):
            result.update({f"{k}_{cfgname}": v for k, v in dead_imu(jk["folds"], cfgname).items()})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, default=float))
    write_markdown(result, jk, ROOT / "docs" / "benchmarks.md")
    print(json.dumps(result, indent=1, default=float))
    return 0


def write_markdown(result: dict, jk: dict, path: Path) -> None:
    lines = [
        "## Recognition, leave-one-worker-out (Tables I and II)",
        "",
        f"Dataset {jk['dataset'][0]} ({jk['dataset'][1][:12]}...), {len(jk['workers'])} workers; train on six, test on the "
        f"seventh, all folds summed, as in the paper. Every number of a fold (model choice for `best`, fusion "
        f"thresholds) was learned on its six training workers only. Produced by `python tools/train_offline.py "
        f"--jackknife` ({jk['minutes']:.1f} min) and `python tools/bench_fusion.py`. A `none` column counts "
        f"segments the fusion rejected; they count as errors (the paper's Table II leaves them out).",
        "",
    ]
    titles = TITLES
    lines += [
        "| rule | `paper` accuracy | G4 recall | G4 precision | `best` accuracy | G4 recall | G4 precision |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind in titles:
        cells = []
        for cfgname in ("paper", "best"):
            acc = result.get(f"lowo_accuracy_{kind}_{cfgname}")
            cells += (
                ["-"] * 3
                if acc is None
                else [
                    f"{100 * acc:.2f} %",
                    f"{100 * result[f'g4_recall_{kind}_{cfgname}']:.1f} %",
                    f"{100 * result[f'g4_precision_{kind}_{cfgname}']:.1f} %",
                ]
            )
        lines.append(f"| {RULE_NAMES.get(kind, kind)} | " + " | ".join(cells) + " |")
    best_kind = result.get("best_fusion_rule")
    lines += [
        "",
        f"Headline (`lowo_accuracy_fused_best`, `g4_recall`, `g4_precision`): {RULE_NAMES.get(best_kind, best_kind)}, "
        f"the rule the trained model uses (`agent.training.configs.FUSION_USE`), fixed before the jackknife, not picked "
        f"by its test accuracy.",
    ]
    if result.get("remaining_errors_best"):
        lines += [
            "Its remaining errors on `best` (true -> fused, gun verdict): "
            + ", ".join(f"{k} x{v}" for k, v in result["remaining_errors_best"].items())
            + "."
        ]
    lines.append("")
    for cfgname in ("paper", "best"):
        for kind in titles:
            key = f"{cfgname}/{kind}"
            if key in jk["tables"]:
                m = np.array(jk["tables"][key]["confusion"])
                lines += [table_markdown(m, f"{titles[kind]}, `{cfgname}` configuration"), ""]
    chosen = {json.dumps(s, sort_keys=True) for s in jk.get("chosen_best", [])}
    lines += [
        f"`paper`: {json.dumps(configs.PAPER)}. `best` chose per fold: " + "; ".join(sorted(chosen)),
        "",
        f"Gun motion detector on every frame (hand tremor, put-down settle and two gun models in the cell): "
        f"F1 {result['motion_f1']:.3f} against the gun-in-hand truth; of the frames the gun lies on the bench "
        f"(more than {result['motion_still_within_s']:g} s after a put-down) "
        f"{100 * result['motion_still_recall']:.2f} % called still (`motion_still_recall`; "
        + ", ".join(
            f"{k.removeprefix('motion_still_recall_')} {100 * v:.2f} %"
            for k, v in result.items()
            if k.startswith("motion_still_recall_")
        )
        + f") and {100 * result['motion_false_rate_at_rest']:.2f} % called moving "
        f"(`motion_false_rate_at_rest`; {100 * result['motion_false_rate_not_held']:.2f} % of all frames out of "
        f"the hand, the settle included), 'unknown' {100 * result['motion_unknown_rate']:.2f} %. With the IMU "
        f"dead for whole sessions the fused labels equal depth-only: "
        f"{result.get('dead_imu_equals_depth_only_best')}, every decision flagged depth-only: "
        f"{result.get('dead_imu_all_flagged_best')}.",
        "",
        f"Detector figures from: {result['motion_source']}.",
    ]
    if "lowo_accuracy_fused_graded_best_cell_imu" in result:
        lines += [
            "",
            "The jackknife's rules as learned, fed the detector's verdicts on the cell's IMU (keys `*_cell_imu`), "
            "beside the table above: "
            + "; ".join(
                f"{RULE_NAMES[k]} `{c}` {100 * result[f'lowo_accuracy_{k}_{c}_cell_imu']:.2f} % "
                f"(table: {100 * result[f'lowo_accuracy_{k}_{c}']:.2f} %)"
                for c in ("paper", "best")
                for k in ("fused_runner_up", "fused_graded")
                if f"lowo_accuracy_{k}_{c}" in result
            )
            + ".",
        ]
    lines += [
        "",
        f"Real IMU recordings ({result['real_imu_source']}), the cell's detector settings: of the samples "
        f"labelled still {100 * result['real_imu_still_recall']:.1f} % called still and "
        f"{100 * result['real_imu_still_called_moving']:.1f} % moving; with the rest test disabled (a tool "
        f"never put down, the bias from the steady hand only) {100 * result['real_imu_still_recall_without_rest']:.1f} "
        f"% still; of the samples labelled moving {100 * result['real_imu_moving_recall']:.1f} % called moving.",
        "",
        "| recording | sensor | rate | still (s) | still recall | without rest test | moving (s) | moving recall |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def pct(v):
        return "-" if v is None else f"{100 * v:.1f} %"

    for name, r in result["real_imu_recordings"].items():
        lines.append(
            f"| {name} | {r['sensor']} | {r['rate_hz']:g} Hz | {r['still_s']:g} | {pct(r['still_recall'])} | "
            f"{pct(r['still_recall_without_rest'])} | {r['moving_s']:g} | {pct(r['moving_recall'])} |"
        )
    write_section(path, "tables", "\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
