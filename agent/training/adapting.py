"""Adapting a trained model to one worker from a few of their labelled cycles; adding a gesture.

MAP re-estimation (:mod:`agent.recognition.adapt`) of every class's HMM emissions (the
stream's fillers' too), of the segmental spotter's log-normal durations (gestures' and
fillers') and of its hand-speed model (:func:`adapt_motion`); the scaler, the codebook, the
transitions and the fusion are kept. ``tools/train_offline.py --adapt MODEL --data DIR --out
OUT``.

:func:`add_gesture_model`: one more gesture (G6, ...) from its labelled examples
(:mod:`agent.recognition.add_class`). ``tools/train_offline.py --add-class G6 --model MODEL
--data DIR --out OUT``.
"""

from __future__ import annotations

import copy
import math
import sys
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from agent.errors import InputError
from agent.recognition.adapt import _check_tau, adapt_classifier, map_adapt_duration
from agent.recognition.add_class import NewGesture
from agent.recognition.classifier import SequenceClassifier
from agent.recognition.model_extras import Extras
from agent.records import MAX_LABEL, N_GESTURES
from agent.training import dataset
from agent.training.configs import ADAPTATION_DURATION_TAU, ADAPTATION_TAU, CYCLE_LAST_GESTURE


class AdaptationError(InputError):
    """Data a model cannot be adapted to (one line naming what is wrong)."""


def cycle_ends(segments: np.ndarray) -> np.ndarray:
    """End times of the session's assembly cycles: each ends with its last gesture (boxing)."""
    segs = np.asarray(segments, float)
    return np.sort(segs[segs[:, 0] == CYCLE_LAST_GESTURE, 2]) if len(segs) else np.zeros(0)


def cycle_cut(session: dataset.Session, n_cycles: int) -> float:
    """The time the session's first ``n_cycles`` cycles end (0 cycles: its start)."""
    ends = cycle_ends(session.segments)
    if n_cycles > len(ends):
        raise AdaptationError(
            f"{session.path.name}: {n_cycles} cycles asked for adaptation, the session has {len(ends)}"
        )
    return float(ends[n_cycles - 1]) if n_cycles > 0 else float(session.t[0])


def adaptation_segments(session: dataset.Session, X: np.ndarray, t_end: float) -> list:
    """The session's labelled pieces (gestures and null gaps) that end by ``t_end``."""
    return [x for x in dataset.gesture_segments(session, X, with_null=True) if x[3] <= t_end]


def adapt_segmental(seg: dict, pieces: list, fps: float, tau: float) -> dict:
    """The spotter's durations (MAP, log-normal), widened bounds: of the gesture classes seen in
    ``pieces``, and of the stream's fillers (null, and the hold after a take) on the gaps between
    those gestures, cut into pieces as at training
    (:func:`agent.spotting.fitting.filler_pieces`): how long a worker holds a part before
    joining it is theirs, and it tells the decoder where the join begins."""
    from agent.spotting.fitting import filler_pieces
    from agent.spotting.models import NULL_HOLD

    out = copy.deepcopy(seg)
    gestures = [(label, a, b) for _, label, a, b in pieces if label > 0]
    t_end = max((b for *_, b in pieces), default=0.0)
    fillers = filler_pieces(gestures, t_end, fps, hold=NULL_HOLD in out["classes"])
    for i, c in enumerate(out["classes"]):
        if c > 0:
            frames = [max(1.0, round((b - a) * fps)) for _, label, a, b in pieces if label == c]
        else:
            frames = [max(1.0, n) for label, n in fillers if label == c]
        if not frames:
            continue
        g = map_adapt_duration(out["log_mean"][i], out["log_std"][i], frames, tau)
        out["log_mean"][i], out["log_std"][i] = g.mean, max(g.std, 1e-3)
        lo = max(1, int(math.floor(math.exp(g.mean - 2 * g.std))))
        hi = int(math.ceil(math.exp(g.mean + 2 * g.std)))
        out["min_frames"][i] = min(int(out["min_frames"][i]), lo, int(min(frames)))
        out["max_frames"][i] = max(int(out["max_frames"][i]), hi, int(math.ceil(max(frames))))
    return out


def motion_recording(session: dataset.Session, states: np.ndarray, t_end: float) -> tuple:
    """``(segments, frame times, hand-speed states)`` of the session up to ``t_end``: what
    :func:`adapt_motion` counts (the states of :func:`agent.training.fitting._motion_states`)."""
    keep = session.t <= t_end
    segs = np.asarray(session.segments, float)
    return segs[segs[:, 2] <= t_end], session.t[keep], np.asarray(states)[keep]


def adapt_motion(seg: dict, recordings: list, tau: float) -> dict:
    """The spotter's hand-speed model (:class:`agent.spotting.models.MotionModel`) adapted on
    the worker's ``recordings`` [(segments, frame times, states)] (:func:`motion_recording`).

    The log-ratio is a zone's state distribution against all frames': both are taken as this
    worker's. All frames': the worker's (Laplace-smoothed, as at training). Each (class,
    zone)'s: MAP under a Dirichlet prior worth ``tau`` frames centred on the base model's ratio
    applied to the worker's frames (``P0(s | zone) ~ P_worker(s) exp(log_ratio / weight)``), so
    a worker who moves more overall keeps the base model's contrasts between classes.
    ``tau = inf`` keeps the base model's log-ratio as it is.
    """
    from agent.spotting.fitting import MOTION_RATE_MIN, MOTION_WEIGHT, motion_counts
    from agent.spotting.models import MotionModel

    tau = _check_tau(tau)
    if "motion" not in seg or not recordings or math.isinf(tau):
        return seg
    classes = [int(c) for c in seg["classes"]]
    mm = MotionModel.from_manifest(seg["motion"], len(classes))
    lr0 = np.asarray(mm.log_ratio, float)
    nb = lr0.shape[2]
    n, allf = motion_counts(recordings, classes, mm.zone_frac, mm.delay_frames, nb)
    if allf.sum() == 0:
        return seg
    worker = (allf + 1.0) / (allf.sum() + nb)
    prior = worker * np.exp(lr0 / MOTION_WEIGHT)
    prior /= prior.sum(axis=2, keepdims=True)
    post = (n + tau * prior) / (n.sum(axis=2, keepdims=True) + tau)
    post = np.maximum(post, MOTION_RATE_MIN)
    post /= post.sum(axis=2, keepdims=True)
    out = copy.deepcopy(seg)
    out["motion"]["log_ratio"] = (MOTION_WEIGHT * np.log(post / worker)).tolist()
    return out


def adapt_fillers(seg: dict, clf: SequenceClassifier, pieces: list, tau: float) -> dict:
    """The stream's filler HMMs (``null_hmm``, and ``hold_hmm`` of the pauses after a take)
    with their emissions MAP-adapted on the worker's pauses among ``pieces`` [(X, label, t0,
    t1)], as the gestures' are: the same ``tau``, the codebook and the transitions kept. A
    worker's rest pose is theirs as much as their gestures are, and the stream decodes pauses
    with these models, not with the classifier's null class."""
    from agent.recognition.adapt import map_adapt_emissions
    from agent.spotting.fitting import is_hold_gap
    from agent.spotting.models import null_hmm_from_manifest, null_hmm_to_manifest

    tau = _check_tau(tau)
    if math.isinf(tau):
        return seg
    gestures = np.array([(label, a, b) for _, label, a, b in pieces if label > 0], float).reshape(-1, 3)
    n_symbols = int(clf.bank_.n_symbols)
    out = seg
    for key, hold in (("null_hmm", False), ("hold_hmm", True)):
        if key not in seg:
            continue
        pauses = [x for x, label, a, _ in pieces if label == 0 and is_hold_gap(gestures, a) == hold]
        if not pauses:
            continue
        hmm = map_adapt_emissions(null_hmm_from_manifest(seg[key], n_symbols, key), clf.quantize(pauses), tau)
        if out is seg:
            out = copy.deepcopy(seg)
        out[key] = null_hmm_to_manifest(hmm)
    return out


def adapt_in_memory(
    clf: SequenceClassifier,
    extras: dict,
    pieces: list,
    fps: float,
    tau: float = ADAPTATION_TAU,
    duration_tau: float = ADAPTATION_DURATION_TAU,
    motion: list | None = None,
) -> tuple[SequenceClassifier, dict]:
    """The classifier and manifest extras adapted on ``pieces`` [(X, label, t0, t1)] and, for
    the spotter's hand-speed model, on ``motion`` [(segments, frame times, states)] of the
    same cycles (:func:`motion_recording`; None: that model is kept)."""
    if not pieces:
        return clf, extras
    known = set(clf.classes_.tolist())
    use = [p for p in pieces if p[1] in known]
    new = adapt_classifier(clf, [p[0] for p in use], [p[1] for p in use], tau)
    out = copy.deepcopy(extras)
    seg = out.get("spotting", {}).get("segmental")
    if seg:
        out["spotting"]["segmental"] = adapt_fillers(
            adapt_motion(adapt_segmental(seg, use, fps, duration_tau), motion or [], tau), clf, use, tau
        )
    return new, out


def adapt_model(
    base: Path,
    data_dir: Path,
    out: Path,
    *,
    n_cycles: int | None = None,
    tau: float = ADAPTATION_TAU,
    duration_tau: float = ADAPTATION_DURATION_TAU,
    jobs: int = 2,
) -> Path:
    """Adapt the model directory ``base`` to the one worker of ``data_dir``; write ``out``."""
    from agent.recognition.model_files import load_model
    from agent.recognition.model_manifest import MANIFEST_NAME, _sha256_file

    model = load_model(base)
    sessions = dataset.load_sessions(data_dir, jobs=jobs)
    workers = sorted({s.worker_id for s in sessions})
    if len(workers) != 1:
        raise AdaptationError(
            f"{data_dir}: adaptation is to one worker, the dataset has {', '.join(workers)}"
        )
    name = model.extras.get("features", {}).get("name")
    if not name:
        raise AdaptationError(f"{base}: the model names no feature set (extras.features.name)")
    from agent.training.fitting import _motion_states

    pieces, motion, used = [], [], []
    for s in sessions:
        k = len(cycle_ends(s.segments)) if n_cycles is None else n_cycles
        cut = cycle_cut(s, k)
        pieces += adaptation_segments(s, dataset.session_features(s, name), cut)
        motion.append(motion_recording(s, _motion_states(s, {}), cut))
        used.append({"file": s.path.name, "cycles": int(k)})
    if not any(p[1] != 0 for p in pieces):
        raise AdaptationError(f"{data_dir}: no labelled gesture in the cycles given for adaptation")
    clf, extras = adapt_in_memory(
        model.classifier, model.extras, pieces, sessions[0].fps, tau, duration_tau, motion
    )
    _check_extras(clf, extras)
    dataset_id, dataset_hash = dataset.dataset_identity(data_dir)
    p = model.provenance
    config = dict(p.training_config)
    config["adaptation"] = {
        "base_model_sha256": _sha256_file(Path(base) / MANIFEST_NAME),
        "base_dataset": [p.dataset_id, p.dataset_sha256],
        "data": [dataset_id, dataset_hash],
        "worker": workers[0],
        "recordings": used,
        "tau": float(tau),
        "duration_tau": float(duration_tau),
        "command": "python tools/train_offline.py " + " ".join(sys.argv[1:]),
    }
    return _save_derived(out, clf, p, config, extras)


def _save_derived(out: Path, clf, base_provenance, config: dict, extras) -> Path:
    """Save a model derived from a trained one (adapted, or grown by a gesture): it keeps the
    base model's dataset in its provenance, with the derivation's ``config`` and this commit."""
    from agent.recognition.model_files import ModelProvenance, save_model
    from agent.training.model import code_commit

    prov = ModelProvenance(
        base_provenance.dataset_id,
        base_provenance.dataset_sha256,
        config,
        code_commit(),
        datetime.now(UTC).replace(microsecond=0).isoformat(),
    )
    save_model(out, clf, prov, extras=extras, overwrite=True)
    return out


def gesture_label(name: str) -> int:
    """``G6`` (or ``6``) -> 6: a gesture to add, above the assembly's five."""
    from agent.recognition.add_class import AddClassError, check_new_label

    text = str(name).strip()
    digits = text[1:] if text[:1] in ("G", "g") else text
    if not digits.isdigit():
        raise AdaptationError(
            f"--add-class: a gesture is named G{N_GESTURES + 1}..G{MAX_LABEL}, got {name!r}"
        )
    try:
        return check_new_label(int(digits), ())
    except AddClassError as exc:
        raise AdaptationError(f"--add-class: {exc}") from None


def new_gesture(sessions: list, X: dict, label: int, cache: dict) -> NewGesture:
    """The examples of gesture ``label`` in ``sessions`` (features ``X`` by worker) and their sessions."""
    from agent.training.fitting import _motion_states

    examples, groups, context = [], [], []
    for s in sessions:
        found = [p[0] for p in dataset.gesture_segments(s, X[s.worker_id], False) if p[1] == label]
        if found:
            examples += found
            groups += [s.worker_id] * len(found)
            context.append((s.segments, s.t, _motion_states(s, cache)))
    return NewGesture(examples, groups, context)


def add_gesture_model(
    base: Path, data_dir: Path, out: Path, name: str, *, seed: int = 0, jobs: int = 2
) -> Path:
    """Add gesture ``name`` (G6, ...) to the model directory ``base`` from the labelled examples in
    ``data_dir``; write ``out``. The existing classes' HMMs, the codebook and the fusion are kept."""
    from agent.recognition.add_class import AddClassError, add_gesture
    from agent.recognition.model_files import load_model
    from agent.recognition.model_manifest import MANIFEST_NAME, _sha256_file

    label = gesture_label(name)
    model = load_model(base)
    if label in model.classifier.classes_.tolist():
        raise AdaptationError(f"{base}: G{label} is already a class of the model")
    feature_set = model.extras.get("features", {}).get("name")
    if not feature_set:
        raise AdaptationError(f"{base}: the model names no feature set (extras.features.name)")
    sessions = dataset.load_sessions(data_dir, jobs=jobs)
    X = {s.worker_id: dataset.session_features(s, feature_set) for s in sessions}
    new = new_gesture(sessions, X, label, {})
    if len(new.examples) < 2:
        raise AdaptationError(
            f"{data_dir}: {len(new.examples)} labelled G{label} example(s); at least 2 are needed"
        )
    try:
        clf, extras = add_gesture(
            model.classifier, model.extras, new, label, float(sessions[0].fps), seed=seed
        )
    except AddClassError as exc:
        raise AdaptationError(f"{data_dir}: {exc}") from None
    _check_extras(clf, extras)
    dataset_id, dataset_hash = dataset.dataset_identity(data_dir)
    p = model.provenance
    config = dict(p.training_config)
    config["added_classes"] = list(config.get("added_classes", [])) + [
        {
            "label": label,
            "name": f"G{label}",
            "base_model_sha256": _sha256_file(Path(base) / MANIFEST_NAME),
            "base_dataset": [p.dataset_id, p.dataset_sha256],
            "data": [dataset_id, dataset_hash],
            "n_examples": len(new.examples),
            "workers": sorted(set(new.groups)),
            "seed": int(seed),
            "command": "python tools/train_offline.py " + " ".join(sys.argv[1:]),
        }
    ]
    return _save_derived(out, clf, p, config, extras)


def _check_extras(clf, extras: dict) -> None:
    """The derived model's spotter tables validated against its classifier, as loading does."""
    Extras.from_manifest(
        extras,
        clf.classes_.tolist(),
        n_features=int(clf.n_features_in_),
        n_symbols=int(clf.bank_.n_symbols),
        n_states=int(clf.bank_.n_states),
    )
