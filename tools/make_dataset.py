#!/usr/bin/env python3
"""Write the workcell-7 benchmark: 7 virtual workers' sessions as recordings.

    python tools/make_dataset.py --out data/workcell-7            # the benchmark (about 1,000 gestures)
    python tools/make_dataset.py --out /tmp/wc-quick --quick      # 2 workers x 2 cycles, for CI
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

from agent.config import load_config
from agent.recording import record
from agent.sim import VirtualCell, workcell7
from agent.sim.realism import Realism, RealismError


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _one(args) -> dict:
    cfg, worker, n_cycles, seed, out, fps, resolution, realism = args
    if fps is not None:
        cfg = cfg.with_camera(dataclasses.replace(cfg.camera, fps=float(fps)))
    cell = VirtualCell(cfg, worker, n_cycles=n_cycles, seed=seed, resolution=resolution, realism=realism)
    path = Path(out) / f"{worker.worker_id}.garec"
    n = record(cell, path)
    counts = np.bincount([s.label for s in cell.segments], minlength=6)[1:]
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
        "--realism",
        default=None,
        metavar="LEVELS",
        help="what real cells add (agent/sim/realism.py): 'rough' (all at level 1) or "
        f"name=level,... with names {', '.join(Realism.names())} (default: none, the plain cell)",
    )
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    args = ap.parse_args(argv)
    try:
        realism = Realism.parse(args.realism) if args.realism is not None else Realism()
    except RealismError as exc:
        ap.error(str(exc))

    resolution = None
    if args.resolution:
        try:
            w, h = (int(x) for x in args.resolution.lower().split("x"))
        except ValueError:
            ap.error(f"--resolution must look like 640x480, got {args.resolution!r}")
        resolution = (w, h)
    resolution = resolution or cell.resolution
    cell = dataclasses.replace(cell, seed=args.seed)
    cfg = load_config(args.config)
    n_workers = cell.quick_workers if args.quick else cell.n_workers
    cycles = [cell.quick_cycles] * n_workers if args.quick else cell.cycles()
    workers = cell.workers()[:n_workers]
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = [
        (cfg, w, c, cell.session_seed(i), str(args.out), args.fps, resolution, realism)
        for i, (w, c) in enumerate(zip(workers, cycles))
    ]
    t0 = time.time()
    results = []
    try:
        from tqdm import tqdm
    except ImportError:  # the tools extra is optional for --quick in CI
        tqdm = None
    bar = tqdm(total=len(jobs), desc=f"{cell.name}: workers", unit="worker") if tqdm else None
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
        "dataset_id": cell.name
        + ("" if not realism.enabled else "-" + realism.label())
        + ("-quick" if args.quick else ""),
        "seed": args.seed,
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
    manifest["dataset_hash"] = hashlib.sha256("".join(r["sha256"] for r in results).encode()).hexdigest()
    manifest["generation_s"] = round(time.time() - t0, 1)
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
