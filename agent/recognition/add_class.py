"""A new gesture in a trained model without retraining the others.

:func:`add_gesture` grows a fitted :class:`SequenceClassifier` and its manifest extras by one
class learned from that class's labelled examples:

- its HMM, trained on the existing codebook (no K-means refit) with the classifier's own
  hyper-parameters (:func:`agent.recognition.adapt.add_class`); every existing HMM is kept, so
  the existing classes' log-likelihoods are unchanged bit for bit;
- the spotters' tables: its mean length, its null-rejection threshold (a low quantile of its
  examples' per-frame scores, out of fold by worker when there are several), and in the
  segmental spotter its log-normal duration, the last state's stay, its hand-speed row and its
  transitions (into it from each class, at the rate the examples' sessions show, the other
  transitions of that class scaled down to make room);
- the fusion rules are the assembly's (G1..G5) and stay as they are: an added gesture is
  outside the assembly, which ignores it (``docs/assembly.md``).

An added label is above :data:`agent.records.N_GESTURES` and at most
:data:`agent.records.MAX_LABEL` (``docs/recognition.md``, section "Adding a gesture").
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from agent.records import MAX_LABEL, N_GESTURES

from .adapt import add_class
from .classifier import SequenceClassifier


class AddClassError(ValueError):
    """Examples or a model a class cannot be added from (one line naming what is wrong)."""


@dataclass(frozen=True)
class NewGesture:
    """What a new class is learned from.

    examples : (n_i, D) feature sequences of the new gesture
    groups : the worker of each example (its null threshold is scored out of fold by worker)
    sessions : per session holding examples, ``(segments (n, 3) label/t_start/t_end, frame
        times (T,), hand-speed states (T,) or None)``: its durations' and transitions' context
    """

    examples: Sequence[np.ndarray]
    groups: Sequence[str]
    sessions: Sequence[tuple] = field(default_factory=list)


def check_new_label(label, classes) -> int:
    """The new class's label: an integer N_GESTURES < label <= MAX_LABEL not yet in ``classes``."""
    if isinstance(label, bool) or not isinstance(label, int | np.integer):
        raise AddClassError(f"the new class must be an integer label, got {label!r}")
    if not N_GESTURES < int(label) <= MAX_LABEL:
        raise AddClassError(
            f"the new class must be a label {N_GESTURES + 1}..{MAX_LABEL} "
            f"(G1..G{N_GESTURES} are the assembly's), got {label}"
        )
    if int(label) in [int(c) for c in classes]:
        raise AddClassError(f"G{label} is already a class of the model")
    return int(label)


def _null_threshold(clf: SequenceClassifier, new: NewGesture, label: int, seed: int) -> float:
    """NULL_QUANTILE of the examples' per-frame scores under the new HMM, less NULL_MARGIN;
    each worker's examples scored by an HMM trained without them when there are several."""
    from agent.training.configs import NULL_MARGIN, NULL_QUANTILE

    groups = np.asarray(new.groups)
    scores = []
    for g in np.unique(groups):
        out = groups == g
        train = [x for x, o in zip(new.examples, out) if not o] if (~out).any() else list(new.examples)
        fold = add_class(clf, train, label, seed=seed)
        col = int(np.flatnonzero(fold.classes_ == label)[0])
        test = [x for x, o in zip(new.examples, out) if o]
        ll = fold.log_likelihoods(test)[:, col]
        scores += list(ll / np.array([x.shape[0] for x in test], float))
    return float(np.quantile(scores, NULL_QUANTILE) - NULL_MARGIN)


def _extend_segmental(seg: dict, clf: SequenceClassifier, new: NewGesture, label: int, fps: float) -> dict:
    """The segmental spotter's tables with the new class inserted in the classifier's order."""
    from agent.spotting.fitting import fit_motion_model, fit_segment_model

    old = [int(c) for c in seg["classes"]]
    classes = [int(c) for c in clf.classes_] + [c for c in old if c not in clf.classes_.tolist()]
    pos = classes.index(label)
    out = copy.deepcopy(seg)
    out["classes"] = classes
    ctx = [(np.asarray(s, float), float(t[-1])) for s, t, _ in new.sessions]
    model = fit_segment_model(ctx, classes, fps)
    for key in ("log_mean", "log_std", "min_frames", "max_frames"):
        out[key] = list(seg[key])
        out[key].insert(pos, getattr(model, key)[pos])
    if "within_log_std" in seg:
        out["within_log_std"] = list(seg["within_log_std"])
        out["within_log_std"].insert(pos, model.within_log_std[pos])
    if "last_state_stay" in seg:
        col = int(np.flatnonzero(clf.classes_ == label)[0])
        stay = _last_stay(clf, col, clf.quantize(list(new.examples)))
        out["last_state_stay"] = list(seg["last_state_stay"])
        out["last_state_stay"].insert(pos, stay)
    base = np.asarray(seg["transitions"], float)
    fitted = np.asarray(model.transitions, float)
    m = len(classes)
    tr = np.zeros((m, m))
    keep = [i for i in range(m) if i != pos]
    into = fitted[keep, pos]
    tr[np.ix_(keep, keep)] = base * (1.0 - into)[:, None]
    tr[keep, pos] = into
    tr[pos, :] = fitted[pos, :]
    tr /= tr.sum(axis=1, keepdims=True)
    out["transitions"] = tr.tolist()
    if "motion" in seg:
        mo = seg["motion"]
        with_states = [(s, t, st) for s, t, st in new.sessions if st is not None]
        if not with_states:
            raise AddClassError("the model's spotter reads the hands' speed: the sessions need their states")
        fitted_m = fit_motion_model(
            with_states,
            classes,
            window_frames=mo["window_frames"],
            edges_m_s=mo["edges_m_s"],
            zone_frac=mo["zone_frac"],
            per_hand=mo.get("per_hand"),
            delay=mo.get("delay_frames"),
        )
        lr = [copy.deepcopy(r) for r in mo["log_ratio"]]
        lr.insert(pos, [list(z) for z in fitted_m.log_ratio[pos]])
        out["motion"] = {**copy.deepcopy(mo), "log_ratio": lr}
    return out


def _last_stay(clf: SequenceClassifier, col: int, symbols) -> float:
    """The last state's self-loop of HMM ``col`` in the stream (as agent.spotting.fitting's)."""
    from agent.recognition.hmm import pack_sequences
    from agent.recognition.hmm_kernels import accumulate_statistics
    from agent.spotting.fitting import LAST_STATE_MIN_DWELL

    if clf.topology != "left-right":
        return 0.0
    h = clf.bank_.hmms[col]
    packed, offsets = pack_sequences(symbols, h.n_symbols)
    k = h.n_states
    start, trans, obs = np.zeros(k), np.zeros((k, k)), np.zeros((k, h.n_symbols))
    accumulate_statistics(h.startprob, h.transmat, h.emissionprob, packed, offsets, start, trans, obs)
    return 1.0 - 1.0 / max(float(obs[k - 1].sum()) / len(symbols), LAST_STATE_MIN_DWELL)


def add_gesture(
    clf: SequenceClassifier, extras: dict, new: NewGesture, label: int, fps: float, *, seed: int = 0
) -> tuple[SequenceClassifier, dict]:
    """``clf`` and its manifest ``extras`` with class ``label`` learned from ``new``."""
    label = check_new_label(label, clf.classes_)
    if len(new.examples) < 2:
        raise AddClassError(f"G{label}: {len(new.examples)} example(s); a class needs at least 2")
    if len(new.groups) != len(new.examples):
        raise AddClassError("one worker per example is needed (groups and examples differ in length)")
    grown = add_class(clf, list(new.examples), label, seed=seed)
    out = copy.deepcopy(extras)
    sp = out.get("spotting", {})
    if "mean_frames" in sp:
        sp["mean_frames"][str(label)] = float(np.mean([x.shape[0] for x in new.examples]))
    if "null_thresholds" in sp:
        sp["null_thresholds"][str(label)] = _null_threshold(clf, new, label, seed)
    if sp.get("segmental"):
        if not new.sessions:
            raise AddClassError("the segmental spotter's tables need the examples' sessions")
        sp["segmental"] = _extend_segmental(sp["segmental"], grown, new, label, fps)
    if not all(math.isfinite(v) for v in sp.get("null_thresholds", {}).values()):
        raise AddClassError(f"G{label}: its examples score -inf under its own model")
    return grown, out
