"""Workstation-side access to a dataset of recordings (workcell-7 or a real cell's).

Recordings -> perception (cached by recording hash and perception code) -> postures ->
features -> segments. Shared by the training code and the benchmark scripts.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from agent.config import CellConfig, ConfigError, config_from_dict, load_config
from agent.errors import InputError
from agent.feature_stream import claw_points, features_from_postures, posture_arrays, postures_from_arrays
from agent.labels import dataset_labels_path, segments_for
from agent.recording import RecordingReader
from agent.records import ImuBatch

ROOT = Path(__file__).resolve().parents[2]

CACHE_DIR = Path(os.environ.get("GESTURE_AGENT_CACHE", ROOT / "cache"))
NULL_MIN_S = 0.4  # gaps between gestures shorter than this are not null examples
NULL_MAX_S = 4.0  # longer gaps are cut into pieces of at most this


#: the cell config sections agent/perception reads
PERCEPTION_SECTIONS = ("camera", "bench", "box", "robot", "workspace", "perception")
#: the sections a session's own config (``config:`` of its ``dataset.yaml`` entry) brings: the
#: cell as it was built. Tunables (perception's included) stay the training config's, so that
#: retraining after a perception change perceives every session with the new code and values.
CELL_GEOMETRY_SECTIONS = ("camera", "bench", "box", "robot", "gun_rest_m", "workspace")


@dataclass
class Session:
    """One recording after perception."""

    worker_id: str
    path: Path
    fps: float
    t: np.ndarray  # (T,)
    postures: dict  # posture arrays (agent.feature_stream.posture_arrays)
    truth: dict  # per-frame truth arrays: label, points_m, visible, gun_moving, hand_at_*_claw
    segments: np.ndarray  # (n, 3): label, t_start, t_end
    imu: ImuBatch
    fingerprint: str = ""  # the perception cache it came from
    config: CellConfig | None = None  # its own cell's config, when the dataset gives it one
    claws_m: tuple | None = None  # the left and right claw points of the cell it was recorded in


def perception_fingerprint(cfg: CellConfig) -> str:
    """Changes whenever perception code or its config changes, so caches never go stale."""
    h = hashlib.sha256()
    for p in sorted((ROOT / "agent" / "perception").glob("*.py")):
        h.update(p.read_bytes())
    # only the config sections perception reads: tuning the interlock or the board does not
    # make every cached session stale
    d = cfg.to_dict()
    h.update(yaml.safe_dump({k: d[k] for k in PERCEPTION_SECTIONS}, sort_keys=True).encode())
    return h.hexdigest()[:16]


def session_fingerprint(fingerprint: str, cfg: CellConfig | None) -> str:
    """The cache key of a session perceived with its own cell config ``cfg`` under the dataset's
    ``fingerprint`` (``fingerprint`` itself for a session without one)."""
    if cfg is None:
        return fingerprint
    d = cfg.to_dict()
    h = hashlib.sha256(fingerprint.encode())
    h.update(yaml.safe_dump({k: d[k] for k in PERCEPTION_SECTIONS}, sort_keys=True).encode())
    return h.hexdigest()[:16]


def session_config(data_dir: Path, entry: dict, cfg: CellConfig) -> CellConfig | None:
    """The config a recording is perceived and trained with: ``cfg`` with the geometry of the
    recording's own cell config when its ``dataset.yaml`` entry names one (None: ``cfg`` as it is).

    The file is checked against the entry's ``config_sha256``; a missing, changed or invalid
    file is refused with one line (:class:`agent.config.ConfigError`).
    """
    name = entry.get("config")
    if name is None:
        return None
    path = Path(data_dir) / str(name)
    if Path(str(name)).name != str(name):
        raise ConfigError(f"{data_dir}/dataset.yaml: config {name!r} must be a file beside the recording")
    want = entry.get("config_sha256")
    if want is not None and path.is_file() and hashlib.sha256(path.read_bytes()).hexdigest() != want:
        raise ConfigError(f"{path}: differs from the config_sha256 of dataset.yaml")
    own = load_config(path)
    d = cfg.to_dict()
    mine = own.to_dict()
    d.update({k: mine[k] for k in CELL_GEOMETRY_SECTIONS})
    return config_from_dict(d)


def load_manifest(data_dir: Path) -> dict:
    path = Path(data_dir) / "dataset.yaml"
    if not path.exists():
        raise SystemExit(
            f"{data_dir}: no dataset.yaml (make one with tools/make_dataset.py --out {data_dir})"
        )
    return yaml.safe_load(path.read_text())


def _perceive(args) -> str:
    rec_path, sha, config_path, cache_path, own = args
    from agent.perception import Perceiver

    cfg = load_config(config_path) if own is None else config_from_dict(own)
    with RecordingReader(rec_path) as rec:
        cfg = cfg.with_camera(rec.camera_config)
        perceiver = Perceiver(cfg)
        postures: list = []
        truth: dict[str, list] = {
            k: []
            for k in (
                "label",
                "points_m",
                "visible",
                "gun_moving",
                "hand_at_right_claw",
                "hand_at_left_claw",
            )
        }
        for item in rec:
            postures.append(perceiver.process(item.frame))
            if item.truth is not None:
                for k in truth:
                    truth[k].append(getattr(item.truth, k))
        seg = rec.segments
        segments = (
            np.stack([seg["label"].astype(float), seg["t_start"], seg["t_end"]], axis=1)
            if seg is not None
            else np.zeros((0, 3))
        )
        imu = rec.imu
        arrays = {f"posture_{k}": v for k, v in posture_arrays(postures).items()}
        arrays.update({f"truth_{k}": np.array(v) for k, v in truth.items() if v})
        arrays.update(
            segments=segments,
            fps=np.array(rec.fps),
            imu_board_t=imu.board_t,
            imu_host_t=imu.host_t,
            imu_counter=imu.counter,
            imu_accel=imu.accel_mps2,
            imu_gyro=imu.gyro_rps,
        )
    tmp = cache_path.with_suffix(".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, cache_path)
    return str(cache_path)


def load_sessions(
    data_dir: Path, config_path=None, jobs: int = 2, progress=True, fingerprint: str | None = None
) -> list[Session]:
    """Every recording of the dataset after perception (computed once, then cached).

    ``fingerprint``: use the cache made under this perception fingerprint (worker processes
    get their parent's, so they never recompute perception if the code changed meanwhile).
    """
    data_dir = Path(data_dir)
    manifest = load_manifest(data_dir)
    cfg = load_config(config_path)
    # GESTURE_AGENT_PERCEPTION_FP pins an existing cache (development: compare recognisers on the
    # same perception while perception code is being changed)
    fp = fingerprint or os.environ.get("GESTURE_AGENT_PERCEPTION_FP") or perception_fingerprint(cfg)
    CACHE_DIR.mkdir(parents=True, exist_ok=True)
    todo, paths = [], []
    for r in manifest["recordings"]:
        own = session_config(data_dir, r, cfg)
        cache = CACHE_DIR / f"postures-{r['sha256'][:16]}-{session_fingerprint(fp, own)}.npz"
        paths.append((r, cache, own))
        if not cache.exists():
            todo.append(
                (
                    str(data_dir / r["file"]),
                    r["sha256"],
                    config_path,
                    cache,
                    None if own is None else own.to_dict(),
                )
            )
    if todo:
        bar = None
        if progress:
            try:
                from tqdm import tqdm

                bar = tqdm(total=len(todo), desc="perception", unit="recording")
            except ImportError:
                pass
        with ProcessPoolExecutor(max_workers=max(1, min(jobs, len(todo)))) as pool:
            for _ in pool.map(_perceive, todo):
                if bar:
                    bar.update(1)
        if bar:
            bar.close()
    sessions = []
    for r, cache, own in paths:
        if not cache.exists():
            raise SystemExit(f"{cache}: perception cache missing (fingerprint {fp})")
        with np.load(cache, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
        post = {k[len("posture_") :]: v for k, v in a.items() if k.startswith("posture_")}
        truth = {k[len("truth_") :]: v for k, v in a.items() if k.startswith("truth_")}
        imu = ImuBatch(a["imu_board_t"], a["imu_host_t"], a["imu_counter"], a["imu_accel"], a["imu_gyro"])
        sessions.append(
            Session(
                r["worker_id"],
                data_dir / r["file"],
                float(a["fps"]),
                post["t"],
                post,
                truth,
                training_segments(data_dir, r, a["segments"], bool(truth)),
                imu,
                fp,
                own,
                claw_points(own or cfg),
            )
        )
    return sessions


def as_dirs(data_dirs: Path | str | Sequence[Path | str]) -> tuple[Path, ...]:
    """One dataset directory or several, as a tuple of paths."""
    if isinstance(data_dirs, (str, Path)):
        return (Path(data_dirs),)
    return tuple(Path(d) for d in data_dirs)


def load_datasets(
    data_dirs: Path | str | Sequence[Path | str],
    config_path=None,
    jobs: int = 2,
    progress=True,
    fingerprint: str | None = None,
) -> list[Session]:
    """The sessions of every dataset of ``data_dirs`` (one directory or several), in order.

    One dataset's are :func:`load_sessions`'s. With several, each worker id is qualified by its
    dataset's id (``workcell-7/w1``): two datasets' ``w1`` are two workers to every fold and
    cache. Datasets with the same id, or frame rates that differ (a model's features and
    durations are per frame), are refused with one line (:class:`agent.errors.InputError`).
    """
    dirs = as_dirs(data_dirs)
    if len(dirs) == 1:
        return load_sessions(dirs[0], config_path, jobs, progress, fingerprint)
    ids = [dataset_identity(d)[0] for d in dirs]
    for k, name in enumerate(ids):
        if name in ids[:k]:
            raise InputError(f"{dirs[ids.index(name)]} and {dirs[k]} are both dataset {name!r}")
    sessions = []
    for d, name in zip(dirs, ids):
        for s in load_sessions(d, config_path, jobs, progress, fingerprint):
            sessions.append(dataclasses.replace(s, worker_id=f"{name}/{s.worker_id}"))
    rates = sorted({s.fps for s in sessions})
    if len(rates) > 1:
        raise InputError(
            f"the datasets' frame rates differ ({', '.join(f'{r:g}' for r in rates)} fps): "
            "a model is trained at one rate"
        )
    return sessions


def training_segments(data_dir: Path, entry: dict, cached: np.ndarray, has_truth: bool) -> np.ndarray:
    """The segments a recording trains on: its labels file's when ``dataset.yaml`` names one
    (checked against the recording), else its ground truth as perception cached it.

    A recording with neither is refused (:class:`agent.labels.LabelsError`, one line).
    """
    labels = dataset_labels_path(data_dir, entry)
    rec_path = Path(data_dir) / entry["file"]
    if labels is not None:
        return segments_for(rec_path, labels)
    if len(cached) == 0 and not has_truth:
        # an empty cached array is either truth without gestures or no truth at all: ask the file
        return segments_for(rec_path, None)
    return cached


def session_gun_detector(session: Session, cfg: CellConfig | None = None):
    """The gun motion detector run over a whole session, keeping every decision for queries.

    The live agent keeps the last ``gun_motion.history_s`` (300 s) of decisions, plenty for a
    gesture that just ended; offline we ask about any segment of a session, so keep them all.
    """
    from agent.fusion import GunMotionDetector

    cfg = cfg or session.config or load_config()
    span = float(session.imu.host_t[-1] - session.imu.host_t[0]) if len(session.imu) else 0.0
    motion = dataclasses.replace(cfg.gun_motion, history_s=max(cfg.gun_motion.history_s, span + 60.0))
    det = GunMotionDetector(cfg.imu, motion)
    det.push(session.imu)
    det.close()
    return det


def dataset_identity(data_dir: Path) -> tuple[str, str]:
    m = load_manifest(data_dir)
    return m["dataset_id"], m["dataset_hash"]


def session_features(session: Session, feature_set: str) -> np.ndarray:
    return features_from_postures(
        postures_from_arrays(session.postures), feature_set, session.fps, session.claws_m
    )


def gesture_segments(session: Session, X: np.ndarray, with_null: bool = True):
    """[(X_seg (n, D), label, t_start, t_end)] for the session's gestures (and null gaps)."""
    out = []
    t = session.t
    spans = [(int(l), a, b) for l, a, b in session.segments]
    if with_null:
        edges = [t[0]] + [x for _, a, b in spans for x in (a, b)] + [t[-1]]
        for a, b in zip(edges[0::2], edges[1::2]):
            n_pieces = int(np.ceil((b - a) / NULL_MAX_S)) if b - a >= NULL_MIN_S else 0
            for k in range(n_pieces):
                lo = a + (b - a) * k / n_pieces
                hi = a + (b - a) * (k + 1) / n_pieces
                spans.append((0, lo, hi))
    for label, a, b in spans:
        m = (t >= a) & (t < b)
        xs = X[m]
        xs = xs[np.all(np.isfinite(xs), axis=1)]
        if xs.shape[0] >= 3:
            out.append((xs, label, float(a), float(b)))
    out.sort(key=lambda s: s[2])
    return out
