"""Fitting on sessions: the classifier, its out-of-fold scores, the configuration choice, the
fusion rules, the null-rejection thresholds and the segmental spotter; :func:`train_model`
assembles them into a classifier and its manifest extras.

The late-fusion parameters and the spotter's null-rejection thresholds are learned on
cross-validated scores of the training workers, never on the worker under test."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np

from agent.feature_stream import check_feature_set
from agent.fusion import GradedBayesLateFusion, NaiveBayesLateFusion, PaperLateFusion
from agent.online.evaluate import OnlineScore, match_events
from agent.recognition.classifier import SequenceClassifier
from agent.recognition.hmm import fit_hmm
from agent.recognition.model_extras import Extras
from agent.spotting.evaluation import boundary_bias, decode_symbols
from agent.spotting.fitting import (
    fit_gun_model,
    fit_motion_model,
    fit_segment_model,
    is_hold_gap,
    last_state_stay,
)
from agent.spotting.hand_motion import hand_motion_states
from agent.spotting.models import NULL_HOLD, null_hmm_to_manifest
from agent.spotting.segmental import COMMIT_LAG_FRAMES, SegmentalSpotter, spotter_from_manifest
from agent.training import dataset
from agent.training.configs import (
    CANDIDATES,
    FUSION_USE,
    GESTURES,
    N_RESTARTS,
    NULL_MARGIN,
    NULL_QUANTILE,
    SPOTTING_CANDIDATES,
    SPOTTING_F1_TIE,
    SPOTTING_NULL_STATES,
    SPOTTING_SELECTION_SEEDS,
)


def fit(segments, spec: dict, seed: int) -> SequenceClassifier:
    check_feature_set(spec["feature_set"])
    clf = SequenceClassifier(
        n_clusters=spec["n_clusters"],
        n_states=spec["n_states"],
        topology=spec["topology"],
        n_restarts=N_RESTARTS,
        standardize=spec["standardize"],
        seed=seed,
    )
    clf.fit([s[0] for s in segments], [s[1] for s in segments])
    return clf


def gesture_scores(clf: SequenceClassifier, segments):
    """Raw and per-frame log-likelihoods (n, 5) of G1..G5 for each segment."""
    raw = clf.log_likelihoods([s[0] for s in segments])
    cols = [int(np.nonzero(clf.classes_ == g)[0][0]) for g in GESTURES]
    raw = raw[:, cols]
    n = np.array([s[0].shape[0] for s in segments], float)
    return raw, raw / n[:, None]


def _features(sessions, spec, cache):
    fs = spec["feature_set"]
    for s in sessions:
        key = (s.worker_id, fs)
        if key not in cache:
            cache[key] = dataset.session_features(s, fs)
    return {s.worker_id: cache[(s.worker_id, fs)] for s in sessions}


def _segments(sessions, X, with_null=True):
    return {s.worker_id: dataset.gesture_segments(s, X[s.worker_id], with_null) for s in sessions}


def _worker_groups(workers, n_groups: int) -> list:
    n_groups = min(n_groups, len(workers))
    return [workers[i::n_groups] for i in range(n_groups)]


def cross_val_scores(sessions, spec, seed, cache, n_groups: int = 3):
    """Out-of-fold gesture scores of every gesture segment of ``sessions`` (grouped by worker)."""
    key = ("cv", json.dumps(spec, sort_keys=True), tuple(s.worker_id for s in sessions), seed, n_groups)
    if key in cache:
        return cache[key]
    X = _features(sessions, spec, cache)
    segs = _segments(sessions, X)
    workers = [s.worker_id for s in sessions]
    groups = _worker_groups(workers, n_groups)
    rows = []
    for g in groups:
        # a single training worker cannot be split: its scores are then in-sample (smoke runs only)
        train = [x for w in workers if w not in g or len(workers) == 1 for x in segs[w]]
        clf = fit(train, spec, seed)
        for w in g:
            test = [x for x in segs[w] if x[1] != 0]
            raw, pf = gesture_scores(clf, test)
            for x, r, p in zip(test, raw, pf):
                rows.append((w, x[1], x[2], x[3], r, p, x[0].shape[0]))
    cache[key] = rows
    return rows


def select_best(sessions, seed, cache) -> tuple[dict, list]:
    """Pick the candidate with the best out-of-fold accuracy on ``sessions`` only.

    The chosen candidate's out-of-fold scores are kept in ``cache`` so the fusion and
    null-rejection thresholds reuse them instead of cross-validating again.
    """
    results = []
    for spec in CANDIDATES:
        rows = cross_val_scores(sessions, spec, seed, cache)
        acc = np.mean([GESTURES[int(np.argmax(r[4]))] == r[1] for r in rows])
        results.append((float(acc), spec))
    best = max(results, key=lambda r: r[0])
    return best[1], [{"spec": s, "inner_accuracy": a} for a, s in results]


def spotting_counts(sessions, train_ids, held_out, spec, seed, cache) -> dict:
    """Per worker of ``held_out``: (true gestures, events, matched) of the segmental spotter
    (decoder alone, gun included, no null rejection) trained on the workers ``train_ids`` of
    ``sessions``, over the worker's whole session. Depends on nothing but those workers."""
    by_id = {s.worker_id: s for s in sessions}
    used = [by_id[w] for w in by_id if w in train_ids or w in held_out]
    X = _features(used, spec, cache)
    segs = _segments([by_id[w] for w in by_id if w in train_ids], X)
    train = [by_id[w] for w in by_id if w in train_ids]  # the dataset's order, whoever asks
    clf = fit([x for s in train for x in segs[s.worker_id]], spec, seed)
    seg = segmental_spotting(train, clf, X, seed, cache)
    spotter = spotter_from_manifest(clf, seg, {}, float(train[0].fps))
    out = {}
    for w in held_out:
        s = by_id[w]
        ok = np.all(np.isfinite(X[w]), axis=1)
        gun, mo = _gun_states(s, cache), _motion_states(s, cache)
        ev = decode_symbols(spotter, clf.quantize([X[w][ok]])[0], s.t[ok], gun[ok], mo[ok])
        events = [(e.label, e.t_start, e.t_end) for e in ev]
        truth = [(int(l), a, b) for l, a, b in s.segments if int(l) != 0]
        out[w] = (len(truth), len(events), match_events(events, truth))
    return out


def pooled_scores(counts) -> dict:
    """Event F1 and counts pooled over (true, events, matched) triples."""
    score = OnlineScore()
    for c in counts:
        score.add(OnlineScore(*c))
    return {
        "event_f1": score.f1,
        "n_true": score.n_true,
        "n_events": score.n_events,
        "n_matched": score.n_matched,
    }


def spotting_scores(sessions, spec, seed, cache, n_groups: int = 3) -> dict:
    """Out-of-fold event counts of the segmental spotter on the whole sessions of ``sessions``,
    grouped by worker as :func:`cross_val_scores`."""
    workers = [s.worker_id for s in sessions]
    counts: list[tuple[int, int, int]] = []
    for g in _worker_groups(workers, n_groups):
        # a single training worker cannot be split: its scores are then in-sample (smoke runs only)
        train_ids = [w for w in workers if w not in g or len(workers) == 1]
        counts += spotting_counts(sessions, train_ids, g, spec, seed, cache).values()
    return pooled_scores(counts)


def spotting_seeds(seed: int) -> list[int]:
    """The seeds each spotting candidate is scored with, derived from the training seed."""
    return [seed + k for k in range(SPOTTING_SELECTION_SEEDS)]


def spotting_complexity(spec: dict) -> int:
    """Emission parameters per gesture HMM: the simpler candidate has fewer."""
    return int(spec["n_clusters"]) * int(spec["n_states"])


def choose_spotting(results: list[dict]) -> int:
    """The index of the chosen candidate among ``results`` (``spec``, mean ``inner_event_f1``
    over the seeds and its ``inner_event_f1_spread``): the simplest of those whose mean is within
    the noise of the best mean. The noise is :data:`SPOTTING_F1_TIE` or the seeds' spread of
    either candidate, whichever is larger; a lead smaller than that is no evidence for the
    candidate with more parameters."""
    f1 = [float(r["inner_event_f1"]) for r in results]
    best = int(np.argmax(f1))

    def ties(i: int) -> bool:
        spread = max(
            float(results[i]["inner_event_f1_spread"]), float(results[best]["inner_event_f1_spread"])
        )
        return f1[best] - f1[i] <= max(SPOTTING_F1_TIE, spread)

    within = [i for i in range(len(results)) if ties(i)]
    return min(within, key=lambda i: (spotting_complexity(results[i]["spec"]), -f1[i], i))


def select_for_spotting(sessions, seed, cache) -> tuple[dict, list]:
    """Pick the configuration the segmental spotter runs with, on ``sessions`` only.

    Each candidate is scored out of fold (as :func:`select_best` but on the unsegmented stream:
    the candidates tie at about 99 % on pre-cut gestures) once per seed of :func:`spotting_seeds`;
    :func:`choose_spotting` decides on the means. One seed's inner event F1 moves as much
    between K-means seeds as the candidates differ, so a choice on one seed flips with it."""
    scores = {
        # leave-one-worker-out inside too: trained on three or four workers, the richer models
        # are under-rated (w6's fold: 60 clusters and 10 states 0.903 against 40 and 6 0.906 with
        # three groups, 0.912 against 0.888 one worker out)
        (i, k): spotting_scores(sessions, spec, k, cache, n_groups=len(sessions))
        for i, spec in enumerate(SPOTTING_CANDIDATES)
        for k in spotting_seeds(seed)
    }
    return spotting_choice(scores, seed)


def spotting_choice(scores: dict, seed: int) -> tuple[dict, list]:
    """The chosen candidate and every candidate's record, from ``scores[(candidate index,
    seed)]`` (:func:`pooled_scores`) over :func:`spotting_seeds`."""
    results: list[dict[str, Any]] = []
    for i, spec in enumerate(SPOTTING_CANDIDATES):
        runs = [scores[(i, k)] for k in spotting_seeds(seed)]
        f1 = [float(r["event_f1"]) for r in runs]
        results.append(
            {
                "spec": spec,
                "inner_event_f1": float(np.mean(f1)),
                "inner_event_f1_spread": float(np.max(f1) - np.min(f1)),
                "inner_event_f1_seeds": f1,
                "seeds": spotting_seeds(seed),
                "n_true": int(runs[0]["n_true"]),
                "n_events": [int(r["n_events"]) for r in runs],
                "n_matched": [int(r["n_matched"]) for r in runs],
            }
        )
    chosen = choose_spotting(results)
    for i, r in enumerate(results):
        r["chosen"] = i == chosen
    return results[chosen]["spec"], results


def _gun_states(session, cache) -> np.ndarray:
    key = ("gun", session.worker_id)
    if key not in cache:
        cache[key] = dataset.session_gun_detector(session).states_at(session.t)
    return cache[key]


def _motion_states(session, cache) -> np.ndarray:
    key = ("motion", session.worker_id)
    if key not in cache:
        p = session.postures
        cache[key] = hand_motion_states(p["left_hand_m"], p["right_hand_m"], float(session.fps))
    return cache[key]


def gun_verdicts(session, spans, detector_cache) -> tuple[list[int], list[float]]:
    """Per span: the gun verdict (GunMotion value) and the share of the span the gun moved."""
    key = session.worker_id
    if key not in detector_cache:
        detector_cache[key] = dataset.session_gun_detector(session)
    det = detector_cache[key]
    found = [det.segment_verdict(a, b) for a, b in spans]
    return [int(v.verdict) for v in found], [float(v.moving_share) for v in found]


def learn_fusion(rows, sessions_by_id, detector_cache):
    labels = np.array([r[1] for r in rows])
    pf = np.stack([r[5] for r in rows])
    raw = np.stack([r[4] for r in rows])
    verdicts, shares = [], []
    for r in rows:
        v, sh = gun_verdicts(sessions_by_id[r[0]], [(r[2], r[3])], detector_cache)
        verdicts += v
        shares += sh
    paper = PaperLateFusion().fit(pf, labels, verdicts, raw)
    # the paper's Table II reads as if a rejected G4 fell back to the next-best gesture
    # (G3 gains 21 correct while its row loses 52 segments): that reading, fitted the same way
    runner_up = PaperLateFusion(reject_to="runner_up").fit(pf, labels, verdicts, raw)
    nb = NaiveBayesLateFusion().fit(pf, labels, verdicts, raw)
    graded = GradedBayesLateFusion().fit(pf, labels, verdicts, raw, moving_share=shares)
    return paper, runner_up, nb, graded


def null_thresholds(rows) -> dict:
    out = {}
    for g in GESTURES:
        own = np.array([r[5][g - 1] for r in rows if r[1] == g])
        if own.size:
            out[str(g)] = float(np.quantile(own, NULL_QUANTILE) - NULL_MARGIN)
    return out


def segmental_spotting(sessions, clf, X, seed: int = 0, cache=None) -> dict:
    """The segmental spotter's durations (pooled and within one worker, for its online pace) and
    transitions, learned from the sessions' truth spans, and its boundary bias, measured by
    decoding the same sessions (``X``: features by worker)."""
    fps = float(sessions[0].fps)
    classes = [int(c) for c in clf.classes_] + [NULL_HOLD]
    model = fit_segment_model([(s.segments, float(s.t[-1])) for s in sessions], classes, fps)
    # the gestures' symbols (for the last states' stay) and the stream's fillers: ergodic, on the
    # same null pieces as the classifier's null model, one for the pauses after a take (a part
    # held near the work point) and one for the others
    by_class: dict[int, list] = {}
    pieces: dict[bool, list] = {False: [], True: []}
    for s in sessions:
        for x, label, a, _ in dataset.gesture_segments(s, X[s.worker_id], with_null=True):
            if label == 0:
                pieces[is_hold_gap(s.segments, a)].append(clf.quantize([x])[0])
            else:
                by_class.setdefault(int(label), []).append(clf.quantize([x])[0])
    stay = last_state_stay(clf.bank_, clf.classes_, by_class, clf.topology) + (0.0,)
    model = dataclasses.replace(model, last_state_stay=stay)
    # the gun's states as the detector decides them, an observation of the screwings
    cache = {} if cache is None else cache
    gun_states = {s.worker_id: _gun_states(s, cache) for s in sessions}
    gun = fit_gun_model([(s.segments, s.t, gun_states[s.worker_id]) for s in sessions])
    # the hands' speed, an observation of every segment
    motion_states = {s.worker_id: _motion_states(s, cache) for s in sessions}
    motion = fit_motion_model([(s.segments, s.t, motion_states[s.worker_id]) for s in sessions], classes)
    null_hmm, hold_hmm = (
        fit_hmm(
            pieces[h],
            min(SPOTTING_NULL_STATES, clf.bank_.n_states),
            clf.bank_.n_symbols,
            topology="ergodic",
            n_restarts=N_RESTARTS,
            seed=seed,
        ).hmm
        for h in (False, True)
    )
    spotter = SegmentalSpotter(
        clf.bank_,
        clf.classes_,
        model,
        {},
        fps,
        commit_lag_frames=COMMIT_LAG_FRAMES,
        topology=clf.topology,
        null_hmm=null_hmm,
        hold_hmm=hold_hmm,
        gun=gun,
        motion=motion,
    )
    per_session = []
    for s in sessions:
        x = X[s.worker_id]
        ok = np.all(np.isfinite(x), axis=1)
        ev = decode_symbols(
            spotter,
            clf.quantize([x[ok]])[0],
            s.t[ok],
            gun_states[s.worker_id][ok],
            motion_states[s.worker_id][ok],
        )
        per_session.append(boundary_bias(ev, s.segments))
    n = sum(b[2] for b in per_session)
    # per-session medians averaged, weighted by matched events
    start = float(sum(b[0] * b[2] for b in per_session) / max(n, 1))
    end = float(sum(b[1] * b[2] for b in per_session) / max(n, 1))
    return {
        **model.to_manifest(),
        "null_hmm": null_hmm_to_manifest(null_hmm),
        "hold_hmm": null_hmm_to_manifest(hold_hmm),
        "gun": gun.to_manifest(),
        "motion": motion.to_manifest(),
        "commit_lag_frames": COMMIT_LAG_FRAMES,
        "start_shift_s": round(float(np.clip(-start, -0.5, 0.5)), 4),
        "end_shift_s": round(float(np.clip(-end, -0.5, 0.5)), 4),
    }


def train_model(sessions, spec: dict, seed: int, cache=None):
    """Fit ``spec`` on every session: the classifier and the manifest extras the agent needs."""
    by_id = {s.worker_id: s for s in sessions}
    cache = {} if cache is None else cache
    X = _features(sessions, spec, cache)
    segs = _segments(sessions, X)
    all_segs = [x for s in sessions for x in segs[s.worker_id]]
    clf = fit(all_segs, spec, seed)
    rows = cross_val_scores(sessions, spec, seed, cache)
    paper_fusion, ru_fusion, nb_fusion, graded_fusion = learn_fusion(rows, by_id, {})
    mean_frames = {}
    for c in clf.classes_:
        lens = [x[0].shape[0] for x in all_segs if x[1] == int(c)]
        mean_frames[str(int(c))] = float(np.mean(lens))
    extras = {
        "features": {"name": spec["feature_set"], "fps": float(sessions[0].fps)},
        "spotting": {
            "mean_frames": mean_frames,
            "null_thresholds": null_thresholds(rows),
            "segmental": segmental_spotting(sessions, clf, X, seed, cache),
        },
        "fusion": {
            "paper": paper_fusion.to_manifest(),
            "paper_runner_up": ru_fusion.to_manifest(),
            "naive_bayes": nb_fusion.to_manifest(),
            "graded_bayes": graded_fusion.to_manifest(),
            "use": FUSION_USE,
        },
    }
    # through the schema the agent reads them with: a value it would refuse fails here, at
    # training, and the manifest gets the schema's own layout
    schema = Extras.from_manifest(
        extras,
        clf.classes_.tolist(),
        n_features=int(clf.n_features_in_),
        n_symbols=int(clf.bank_.n_symbols),
        n_states=int(clf.bank_.n_states),
    )
    return clf, schema.to_manifest()
