#!/usr/bin/env python3
"""Write the workcell-7 benchmark: 7 virtual workers' sessions as recordings.

    python tools/make_dataset.py --out data/workcell-7            # the benchmark (about 1,000 gestures)
    python tools/make_dataset.py --out /tmp/wc-quick --quick      # 2 workers x 2 cycles, for CI
    python tools/make_dataset.py --out data/workcell-dr-16 --randomised 16   # domain randomisation
    python tools/make_dataset.py --out data/inspection --inspection 0.6 --workers 5 --cycles 4
    python tools/make_dataset.py --out data/dev-4343 --seed 4343 --workers 4 --cycles 5   # new people
    python tools/make_dataset.py --out data/stature-2.00 --seed 2000 --workers 2 --stature 2.0  # tall people
    python tools/make_dataset.py --out data/camera-2.40 --seed 2400 --workers 2 --camera-height 2.4

``--randomised N``: N sessions of population workers, each in a cell of its own (camera pose,
bench, fixtures, depth noise drawn by ``agent.sim.population.WORKCELL_DR``); each session's cell
config goes beside its recording as ``<worker>.yaml`` and ``dataset.yaml`` names it, so training
perceives every session with its own cell's geometry. ``--cycles C`` gives each of those
sessions C cycles instead of the set's own (the dataset's id gains ``-cycles-C``).
    python tools/make_dataset.py --out data/workcell-7-rough --realism rough   # what real cells add

Each worker's session goes to ``<worker>.garec``; ``dataset.yaml`` lists the files with their
sha256, the gesture counts, the seed and the config, so a model can name exactly what it was
trained on. Same arguments -> identical bytes.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
import yaml

from agent.config import ConfigError, load_config
from agent.recording import record
from agent.sim import VirtualCell, workcell7
from agent.sim.realism import Realism, RealismError
from agent.sim.scenarios import camera_at_height
from agent.sim.script import INSPECTION
from agent.sim.workers import SCALED_STATURE_RANGE_M, scaled_to_stature


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _one(args) -> dict:
    cfg, worker, n_cycles, seed, out, fps, resolution, own_config, inspection, realism = args
    if fps is not None:
        cfg = cfg.with_camera(dataclasses.replace(cfg.camera, fps=float(fps)))
    cell = VirtualCell(
        cfg,
        worker,
        n_cycles=n_cycles,
        seed=seed,
        resolution=resolution,
        inspection_share=inspection,
        realism=realism,
    )
    path = Path(out) / f"{worker.worker_id}.garec"
    n = record(cell, path)
    n_labels = INSPECTION + 1 if inspection > 0 else 6
    counts = np.bincount([s.label for s in cell.segments], minlength=n_labels)[1:]
    extra = {}
    if own_config:
        # the session's true geometry, at the resolution it was rendered at
        cfg_path = path.with_suffix(".yaml")
        cfg_path.write_text(yaml.safe_dump(cell.cfg.to_dict(), sort_keys=False))
        extra = {"config": cfg_path.name, "config_sha256": sha256(cfg_path), "cell": _cell_summary(cell)}
    return {
        "file": path.name,
        "worker_id": worker.worker_id,
        "sex": worker.sex,
        "stature_m": round(worker.stature_m, 4),
        "n_cycles": n_cycles,
        "n_frames": n,
        "duration_s": round(cell.script.duration, 3),
        "variants": cell.script.variants,
        "gesture_counts": [int(c) for c in counts],
        "sha256": sha256(path),
        "seed": seed,
        **extra,
    }


def _cell_summary(cell) -> dict:
    """What the randomised cell of a session drew (for reading the dataset, not for training)."""
    from agent.sim.population import noise_factor

    c = cell.cfg.camera
    return {
        "camera_height_m": round(c.position_m[2], 4),
        "tilt_deg": round(c.tilt_deg, 3),
        "roll_deg": round(c.roll_deg, 3),
        "yaw_deg": round(c.yaw_deg, 3),
        "bench_top_m": round(cell.cfg.bench.top_height_m, 4),
        "noise_factor": round(noise_factor(cell.cfg, load_config()), 4),
        "imu_sensor": cell.imu.sensor,
    }


def environment() -> dict:
    """The versions of what the recordings' bytes were computed with."""
    import platform

    import numba

    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "machine": platform.machine(),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--out", required=True, type=Path, help="output directory")
    cell = workcell7()
    ap.add_argument("--seed", type=int, default=cell.seed, help="dataset seed (workers and sessions)")
    ap.add_argument(
        "--quick",
        action="store_true",
        help=f"{cell.quick_workers} workers x {cell.quick_cycles} cycles (seconds, for CI)",
    )
    ap.add_argument("--fps", type=float, default=None, help="camera frame rate (default: the config's, 15)")
    ap.add_argument("--resolution", default=None, help="WIDTHxHEIGHT, e.g. 640x480 (default: the config's)")
    ap.add_argument("--config", default=None, help="cell config (default: models/cell.yaml)")
    ap.add_argument(
        "--randomised",
        type=int,
        default=None,
        metavar="N",
        help="N population workers, each in a randomised cell (agent.sim.population.WORKCELL_DR)",
    )
    ap.add_argument(
        "--realism",
        default=None,
        metavar="LEVELS",
        help="what real cells add (agent/sim/realism.py): 'rough' (all at level 1) or "
        f"name=level,... with names {', '.join(Realism.names())} (default: none, the plain cell)",
    )
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument(
        "--inspection",
        type=float,
        default=0.0,
        metavar="SHARE",
        help=f"share of cycles with an inspection of the assembly (label {INSPECTION}, G{INSPECTION}; default 0: none)",
    )
    ap.add_argument("--workers", type=int, default=None, help="only the first N workers of the seed")
    ap.add_argument("--cycles", type=int, default=None, help="cycles per worker (default: the cell's share)")
    ap.add_argument(
        "--stature",
        type=float,
        default=None,
        metavar="M",
        help="every worker scaled to this stature in metres, proportions kept (default: as drawn)",
    )
    ap.add_argument(
        "--camera-height",
        type=float,
        default=None,
        metavar="M",
        help="the camera raised or lowered to this height above the floor in metres (default: the config's)",
    )
    args = ap.parse_args(argv)
    if args.randomised is not None and args.randomised < 1:
        ap.error(f"--randomised must be >= 1, got {args.randomised}")
    if not 0.0 <= args.inspection <= 1.0:
        ap.error(f"--inspection must be within 0..1, got {args.inspection}")
    for name in ("workers", "cycles"):
        v = getattr(args, name)
        if v is not None and v < 1:
            ap.error(f"--{name} must be >= 1, got {v}")
    try:
        realism = Realism.parse(args.realism) if args.realism is not None else Realism()
    except RealismError as exc:
        ap.error(str(exc))
    if args.stature is not None:
        lo, hi = SCALED_STATURE_RANGE_M
        if args.randomised is not None:
            ap.error("--randomised draws its own bodies: no --stature")
        if not lo <= args.stature <= hi:
            ap.error(f"--stature must be within {lo}..{hi} m, got {args.stature}")

    resolution = None
    if args.resolution:
        try:
            w, h = (int(x) for x in args.resolution.lower().split("x"))
        except ValueError:
            ap.error(f"--resolution must look like 640x480, got {args.resolution!r}")
        resolution = (w, h)
    resolution = resolution or cell.resolution
    # another seed is other people: the dataset says so in its id
    seed_tag = "" if args.seed == cell.seed else f"-seed{args.seed}"
    cell = dataclasses.replace(cell, seed=args.seed)
    cfg = load_config(args.config)
    if args.camera_height is not None:
        if args.randomised is not None:
            ap.error("--randomised draws its own camera poses: no --camera-height")
        try:
            cfg = camera_at_height(cfg, args.camera_height)
        except ConfigError as exc:
            ap.error(f"--camera-height {args.camera_height}: {exc}")
    args.out.mkdir(parents=True, exist_ok=True)
    realism_tag = "" if not realism.enabled else "-" + realism.label()
    if args.randomised is not None:
        from agent.sim.population import WORKCELL_DR as dr

        if args.inspection or args.workers is not None:
            ap.error("--randomised draws its own workers: no --inspection or --workers")
        if args.cycles is not None and args.quick:
            ap.error("--quick sets the cycles: no --cycles with --randomised --quick")
        n_workers = args.randomised
        n_cycles = dr.quick_cycles if args.quick else (args.cycles or dr.cycles_per_session)
        dataset_id = (
            f"{dr.name}-{n_workers}"
            + (f"-cycles-{args.cycles}" if args.cycles is not None else "")
            + realism_tag
            + ("-quick" if args.quick else "")
        )
        seed = dr.workers_seed
        jobs = [
            (
                dr.cell(cfg, i),
                w,
                n_cycles,
                dr.session_seed(i),
                str(args.out),
                args.fps,
                resolution,
                True,
                0.0,
                realism,
            )
            for i, w in enumerate(dr.workers(n_workers))
        ]
    else:
        n_workers = cell.quick_workers if args.quick else cell.n_workers
        cycles = [cell.quick_cycles] * n_workers if args.quick else cell.cycles()
        workers = cell.workers()[:n_workers]
        if args.stature is not None:
            workers = [scaled_to_stature(w, args.stature) for w in workers]
        if args.workers is not None:
            n_workers = min(args.workers, n_workers)
            workers, cycles = workers[:n_workers], cycles[:n_workers]
        if args.cycles is not None:
            cycles = [args.cycles] * n_workers
        dataset_id = (
            cell.name
            + seed_tag
            + realism_tag
            + ("-quick" if args.quick else "")
            + (f"-inspection-{args.inspection:g}" if args.inspection else "")
            + (f"-stature-{args.stature:.2f}" if args.stature is not None else "")
            + (f"-camera-{args.camera_height:.2f}" if args.camera_height is not None else "")
        )
        seed = args.seed
        jobs = [
            (
                cfg,
                w,
                c,
                cell.session_seed(i),
                str(args.out),
                args.fps,
                resolution,
                False,
                args.inspection,
                realism,
            )
            for i, (w, c) in enumerate(zip(workers, cycles))
        ]
    t0 = time.time()
    results = []
    try:
        from tqdm import tqdm
    except ImportError:  # the tools extra is optional for --quick in CI
        tqdm = None
    bar = tqdm(total=len(jobs), desc=f"{dataset_id}: workers", unit="worker") if tqdm else None
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = [pool.submit(_one, j) for j in jobs]
        for fut in as_completed(futures):
            results.append(fut.result())
            if bar:
                bar.update(1)
            else:
                print(f"  {results[-1]['file']}: {results[-1]['n_frames']} frames", flush=True)
    if bar:
        bar.close()
    results.sort(key=lambda r: r["worker_id"])
    totals = np.sum([r["gesture_counts"] for r in results], axis=0)
    manifest = {
        "dataset_id": dataset_id,
        "seed": seed,
        "n_workers": n_workers,
        "fps": args.fps or cfg.camera.fps,
        "resolution": list(resolution or (cfg.camera.width, cfg.camera.height)),
        "gesture_counts": {f"G{i + 1}": int(c) for i, c in enumerate(totals)},
        "n_gestures": int(totals.sum()),
        "n_frames": int(sum(r["n_frames"] for r in results)),
        "config": cfg.to_dict(),
        **({"realism": realism.to_dict()} if realism.enabled else {}),
        "command": "python tools/make_dataset.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "recordings": results,
    }
    if args.inspection:
        manifest["inspection_share"] = args.inspection
    if args.stature is not None:
        manifest["stature_m"] = args.stature
    # a session's own config is part of what it trains on
    manifest["dataset_hash"] = hashlib.sha256(
        "".join(r["sha256"] + r.get("config_sha256", "") for r in results).encode()
    ).hexdigest()
    manifest["generation_s"] = round(time.time() - t0, 1)
    # the recordings' bytes depend on these, not only on the arguments (docs/training.md)
    manifest["environment"] = environment()
    (args.out / "dataset.yaml").write_text(yaml.safe_dump(manifest, sort_keys=False))
    dt = time.time() - t0
    print(
        f"{manifest['dataset_id']}: {n_workers} workers, {manifest['n_gestures']} gestures "
        f"({', '.join(f'{k} {v}' for k, v in manifest['gesture_counts'].items())}), "
        f"{manifest['n_frames']} frames in {dt:.0f} s -> {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
