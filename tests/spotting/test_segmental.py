"""The segmental spotter: the kernels against brute force, online decoding, its models and fits."""

import dataclasses
import itertools
import math

import numpy as np
import pytest

from agent.recognition.hmm import DiscreteHMM, HMMBank
from agent.spotting import fitting
from agent.spotting.evaluation import boundary_bias, decode_symbols
from agent.spotting.fitting import (
    _class_pieces,
    fit_gun_model,
    fit_motion_model,
    fit_segment_model,
    is_hold_gap,
    last_state_stay,
)
from agent.spotting.interface import GestureEvent
from agent.spotting.models import (
    DURATION_MIN_LOG_STD,
    NULL_HOLD,
    GunModel,
    MotionModel,
    SegmentModel,
    null_hmm_from_manifest,
    null_hmm_to_manifest,
)
from agent.spotting.segmental import SegmentalSpotter
from agent.spotting.segmental_pace import PACE_PRIOR_EVENTS


def _random_bank(rng, n_models, n_states, n_symbols, zeros=False):
    hmms = []
    for _ in range(n_models):
        sp = rng.dirichlet(np.ones(n_states))
        tm = rng.dirichlet(np.ones(n_states), size=n_states)
        em = rng.dirichlet(np.ones(n_symbols), size=n_states)
        if zeros:  # adversarial: impossible transitions and symbols
            tm = tm * (rng.random(tm.shape) > 0.4) + 1e-300 * 0
            tm[np.arange(n_states), np.arange(n_states)] += 0.05
            tm /= tm.sum(axis=1, keepdims=True)
            em = em * (rng.random(em.shape) > 0.3)
            em[:, 0] += 0.05
            em /= em.sum(axis=1, keepdims=True)
        hmms.append(DiscreteHMM(sp, tm, em))
    return HMMBank(hmms)


def _segment_model(rng, n_models, d_max, zero_transitions=False):
    tr = rng.dirichlet(np.ones(n_models), size=n_models)
    if zero_transitions:
        tr[0, 1] = 0.0
        tr /= tr.sum(axis=1, keepdims=True)
    mean = rng.uniform(0.3, 1.2, n_models)
    return SegmentModel(
        tuple(range(n_models)),
        tuple(mean),
        tuple(rng.uniform(0.3, 0.8, n_models)),
        tuple([1] * n_models),
        tuple([d_max] * n_models),
        tuple(map(tuple, tr)),
    )


def _brute(bank, sm, x, prior, d_max, extra=None):
    """Best and summed scores of all segmentations of x, and the belief of the last frame.

    ``extra(m, first, last, finished)``: a further score of a segment (finished: it ends at
    ``last``; else it goes on, the last segment of a belief)."""
    m_n = bank.n_models
    lpmf, lsurv = sm.duration_tables(d_max)
    tr = np.asarray(sm.transitions)
    n = len(x)

    def seg_ll(m, a, b):
        return bank.hmms[m].log_likelihood(x[a : b + 1])

    def log(v):
        return math.log(v) if v > 0 else -math.inf

    best, total, best_open = -math.inf, -math.inf, -math.inf
    belief = np.full(m_n, -math.inf)

    def rec(pos, prev, score):
        nonlocal best, total, best_open
        for d in range(1, d_max + 1):
            if pos + d > n:
                break
            for m in range(m_n):
                enter = -math.log(m_n) if prev is None else log(tr[prev, m])
                if enter == -math.inf:
                    continue
                ll = seg_ll(m, pos, pos + d - 1)
                done = ll + (extra(m, pos, pos + d - 1, True) if extra else 0.0)
                if pos + d == n:  # the last segment: ended (pmf) or going on (survival)
                    going = ll + (extra(m, pos, pos + d - 1, False) if extra else 0.0)
                    s_end = score + enter + done + lpmf[m, d] + prior[m]
                    best = max(best, s_end)
                    total = np.logaddexp(total, s_end)
                    belief[m] = np.logaddexp(belief[m], score + enter + going + lsurv[m, d] + prior[m])
                    best_open = max(best_open, score + enter + going + lsurv[m, d] + prior[m])
                else:
                    rec(pos + d, m, score + enter + done + lpmf[m, d] + prior[m])

    rec(0, None, 0.0)
    b = np.exp(belief - belief.max())
    return best, total, best_open, b / b.sum()


def _assert_equal_to_brute(sp, n, best, total, best_open, belief):
    row = (n - 1) % sp.ring
    assert sp.lattice.best[row].max() == pytest.approx(best, abs=1e-9)
    assert np.logaddexp.reduce(sp.lattice.summed[row]) == pytest.approx(total, abs=1e-9)
    np.testing.assert_allclose(sp.lattice.belief, belief, atol=1e-9)
    assert sp.lattice.open_best.max() == pytest.approx(best_open, abs=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_kernels_equal_brute_force_over_every_segmentation(seed):
    rng = np.random.default_rng(seed)
    m_n, s_n, k_n, d_max, n = 3, 3, 4, 4, 7
    adversarial = seed % 2 == 1
    bank = _random_bank(rng, m_n, s_n, k_n, zeros=adversarial)
    sm = _segment_model(rng, m_n, d_max, zero_transitions=adversarial)
    x = rng.integers(0, k_n, n)
    prior = np.log(rng.dirichlet(np.ones(m_n)))
    sp = SegmentalSpotter(bank, list(range(m_n)), sm, {}, 15.0, commit_lag_frames=1000, topology="ergodic")
    for k in range(n):
        step_prior = np.zeros(6)
        step_prior[:m_n] = prior
        sp.step(int(x[k]), k / 15.0, step_prior)
    best, total, best_open, belief = _brute(bank, sm, x, prior, d_max)
    _assert_equal_to_brute(sp, n, best, total, best_open, belief)


def _clean_bank(n_states=2):
    """Class c emits symbol c with probability 0.9: what a perfect front end would give."""
    hmms = []
    for c in range(3):
        em = np.full((n_states, 3), 0.05)
        em[:, c] = 0.9
        tm = np.array([[0.8, 0.2], [0.0, 1.0]]) if n_states == 2 else np.eye(n_states)
        sp = np.zeros(n_states)
        sp[0] = 1.0
        hmms.append(DiscreteHMM(sp, tm, em))
    return HMMBank(hmms)


def _clean_model():
    # null ~ 6 frames, gestures 1 and 2 ~ 20 frames; a gesture never follows a gesture directly
    tr = np.array([[0.1, 0.45, 0.45], [0.98, 0.01, 0.01], [0.98, 0.01, 0.01]])
    return SegmentModel(
        (0, 1, 2),
        (math.log(6), math.log(20), math.log(20)),
        (0.4, 0.15, 0.15),
        (1, 10, 10),
        (20, 40, 40),
        tuple(map(tuple, tr)),
    )


def _stream(spans, rng, flip=0.05):
    x = []
    for label, n in spans:
        seg = np.full(n, label)
        noise = rng.random(n) < flip
        seg[noise] = rng.integers(0, 3, int(noise.sum()))
        x += seg.tolist()
    return np.array(x)


def test_online_decoding_finds_each_gesture_and_its_boundaries():
    rng = np.random.default_rng(3)
    spans = [(0, 6), (1, 20), (0, 5), (2, 22), (0, 7), (1, 19), (0, 8)]
    x = _stream(spans, rng)
    fps = 15.0
    sp = SegmentalSpotter(_clean_bank(), [0, 1, 2], _clean_model(), {}, fps, commit_lag_frames=10)
    events = []
    for k, s in enumerate(x):
        events += sp.step(int(s), k / fps).events
    events += sp.flush()
    bounds, k = [], 0
    for label, n in spans:
        if label:
            bounds.append((label, k, k + n - 1))
        k += n
    assert [e.label for e in events] == [b[0] for b in bounds]
    for e, (_label, a, b) in zip(events, bounds):
        assert abs(e.t_start - (a / fps - 0.5 / fps)) <= 1.5 / fps
        assert abs(e.t_end - (b / fps + 0.5 / fps)) <= 1.5 / fps
        assert e.n_frames == pytest.approx(b - a + 1, abs=2)


def test_a_segment_is_committed_only_after_the_lag():
    rng = np.random.default_rng(4)
    x = _stream([(0, 6), (1, 20), (0, 30)], rng, flip=0.0)
    lag = 12
    sp = SegmentalSpotter(_clean_bank(), [0, 1, 2], _clean_model(), {}, 15.0, commit_lag_frames=lag)
    when = None
    for k, s in enumerate(x):
        if sp.step(int(s), k / 15.0).events:
            when = k
            break
    assert when is not None
    assert when >= 6 + 20 - 1 + lag  # the gesture's last frame + the lag


def test_belief_tracks_the_gesture_in_progress_with_no_lag():
    rng = np.random.default_rng(5)
    x = _stream([(0, 8), (1, 12)], rng, flip=0.0)  # cut while gesture 1 is going on
    sp = SegmentalSpotter(_clean_bank(), [0, 1, 2], _clean_model(), {}, 15.0, commit_lag_frames=15)
    beliefs = [sp.step(int(s), k / 15.0).posterior for k, s in enumerate(x)]
    assert beliefs[5][0] > 0.9  # null while the hands rest
    assert beliefs[-1][1] > 0.9  # gesture 1 believed before it ended
    assert all(abs(b.sum() - 1.0) < 1e-9 for b in beliefs)


def test_null_rejection_drops_a_segment_scoring_below_its_class_floor():
    rng = np.random.default_rng(6)
    x = _stream([(0, 6), (1, 20), (0, 20)], rng)
    events = {}
    for floor in (-5.0, -0.01):  # per-frame log-likelihood floors either side of the score
        sp = SegmentalSpotter(
            _clean_bank(), [0, 1, 2], _clean_model(), {1: floor}, 15.0, commit_lag_frames=10
        )
        ev = []
        for k, s in enumerate(x):
            ev += sp.step(int(s), k / 15.0).events
        events[floor] = ev + sp.flush()
    assert [e.label for e in events[-5.0]] == [1]
    assert events[-5.0][0].score > -5.0
    assert events[-0.01] == []


def test_the_assembly_prior_weights_but_never_forbids():
    """A strong prior against gesture 2 does not hide a clearly performed gesture 2."""
    rng = np.random.default_rng(7)
    x = _stream([(0, 6), (2, 20), (0, 20)], rng, flip=0.0)
    prior = np.log(np.array([1.0, 1.0, 0.1, 0.1, 0.1, 0.1]) / 2.4)
    sp = SegmentalSpotter(_clean_bank(), [0, 1, 2], _clean_model(), {}, 15.0, commit_lag_frames=10)
    ev = []
    for k, s in enumerate(x):
        ev += sp.step(int(s), k / 15.0, prior).events
    assert [e.label for e in ev + sp.flush()] == [2]


def test_a_long_run_keeps_decoding_and_reset_starts_over():
    rng = np.random.default_rng(8)
    spans = [(0, 6), (1, 20), (0, 6), (2, 20)] * 30
    x = _stream(spans, rng)
    sp = SegmentalSpotter(_clean_bank(), [0, 1, 2], _clean_model(), {}, 15.0, commit_lag_frames=10)
    n = 0
    for k, s in enumerate(x):
        n += len(sp.step(int(s), k / 15.0).events)
    n += len(sp.flush())
    assert n == 60
    sp.reset()
    assert sp.last_frame == -1 and sp.lo == 0 and sp.flush() == []


def test_fit_segment_model_learns_durations_and_transitions():
    fps = 15.0
    segs = []
    t = 1.0
    for _ in range(10):
        for label, d in ((1, 2.0), (2, 2.0), (3, 3.0)):
            segs.append((label, t, t + d))
            t += d + 0.4
    model = fit_segment_model([(np.array(segs), t + 1.0)], [0, 1, 2, 3], fps)
    assert math.exp(model.log_mean[1]) == pytest.approx(30.0, rel=0.01)
    assert math.exp(model.log_mean[3]) == pytest.approx(45.0, rel=0.01)
    tr = np.array(model.transitions)
    np.testing.assert_allclose(tr.sum(axis=1), 1.0)
    assert tr[1, 0] > 0.9  # a gesture ends into the null class
    assert tr[1, 2] < 1e-3  # ... never straight into the next gesture
    assert tr[0, 3] > 0.02  # every gesture stays possible after null (out-of-order ones too)
    back = SegmentModel.from_manifest(model.to_manifest())
    assert back == model


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d.pop("log_std"), "missing log_std"),
        (lambda d: d.update(transitions=[[1.0, 0.0], [0.5, 0.5]]), "transitions"),
        (lambda d: d.update(min_frames=[5, 5, 5], max_frames=[4, 40, 40]), "min_frames <= max_frames"),
        (lambda d: d.update(log_std=[0.1, -0.2, 0.1]), "log_std"),
        (lambda d: d.update(log_mean=[1.0]), "log_mean"),
        (lambda d: d.update(within_log_std=[0.0, -0.1, 0.1]), "within_log_std"),
        (lambda d: d.update(within_log_std=[0.0, 0.1]), "within_log_std"),
    ],
)
def test_a_bad_segmental_manifest_is_refused_naming_what_is_wrong(change, message):
    d = _clean_model().to_manifest()
    change(d)
    with pytest.raises(ValueError, match=message):
        SegmentModel.from_manifest(d)


def test_classes_must_match_and_include_null():
    with pytest.raises(ValueError, match="differ"):
        SegmentalSpotter(_clean_bank(), [0, 2, 1], _clean_model(), {}, 15.0)
    with pytest.raises(ValueError, match="null"):
        SegmentalSpotter(_clean_bank(), [3, 1, 2], _clean_model(), {}, 15.0)
    with pytest.raises(ValueError, match="commit_lag_frames"):
        SegmentalSpotter(_clean_bank(), [0, 1, 2], _clean_model(), {}, 15.0, commit_lag_frames=0)


def _event(label, a, b):
    return GestureEvent(label, a, b, -1.0, 1.0, np.zeros(3), 10)


def test_boundary_bias_is_the_median_offset_of_matching_events_only():
    segments = np.array([[1, 1.0, 3.0], [2, 4.0, 6.0], [1, 7.0, 9.0]])
    events = [
        _event(1, 1.2, 2.9),
        _event(2, 4.2, 5.9),
        _event(1, 7.2, 8.9),
        _event(2, 7.0, 9.0),  # wrong label: not a boundary measurement
        _event(1, 9.5, 12.0),
    ]  # overlaps nothing
    start, end, n = boundary_bias(events, segments)
    assert n == 3
    assert start == pytest.approx(0.2) and end == pytest.approx(-0.1)
    assert boundary_bias([], segments) == (0.0, 0.0, 0)


def test_learned_boundary_shifts_move_every_event():
    rng = np.random.default_rng(9)
    x = _stream([(0, 6), (1, 20), (0, 20)], rng, flip=0.0)
    times = np.arange(len(x)) / 15.0
    plain = decode_symbols(SegmentalSpotter(_clean_bank(), [0, 1, 2], _clean_model(), {}, 15.0), x, times)
    shifted = decode_symbols(
        SegmentalSpotter(
            _clean_bank(), [0, 1, 2], _clean_model(), {}, 15.0, start_shift_s=-0.1, end_shift_s=0.05
        ),
        x,
        times,
    )
    assert len(plain) == len(shifted) == 1
    assert shifted[0].t_start == pytest.approx(plain[0].t_start - 0.1)
    assert shifted[0].t_end == pytest.approx(plain[0].t_end + 0.05)
    with pytest.raises(ValueError, match="start_shift_s"):
        SegmentalSpotter(_clean_bank(), [0, 1, 2], _clean_model(), {}, 15.0, start_shift_s=float("nan"))


def test_last_state_stay_is_learned_from_the_frames_the_last_state_emits():
    """Two-state left-right gesture: 6 frames of symbol 1 then 4 of symbol 2, the last state
    absorbing as fitted on isolated gestures; in the stream it keeps itself with 1 - 1/4."""
    em = np.array([[0.05, 0.9, 0.05], [0.05, 0.05, 0.9]])
    gesture = DiscreteHMM(np.array([1.0, 0.0]), np.array([[5 / 6, 1 / 6], [0.0, 1.0]]), em)
    null = DiscreteHMM(np.array([1.0, 0.0]), np.array([[0.5, 0.5], [0.5, 0.5]]), np.full((2, 3), 1 / 3))
    bank = HMMBank([null, gesture])
    seqs = [np.array([1] * 6 + [2] * 4)] * 5
    stay = last_state_stay(bank, [0, 1], {1: seqs}, "left-right")
    assert stay[0] == 0.0  # the null class keeps its own
    assert stay[1] == pytest.approx(0.75, abs=0.03)
    assert last_state_stay(bank, [0, 1], {1: seqs}, "ergodic") == (0.0, 0.0)
    # the spotter's kernels use it; the bank (event scores) is untouched
    sm = SegmentModel(
        (0, 1), (math.log(5), math.log(10)), (0.4, 0.2), (1, 3), (20, 30), ((0.1, 0.9), (0.99, 0.01)), stay
    )
    sp = SegmentalSpotter(bank, [0, 1], sm, {}, 15.0)
    assert sp.hmms.transmats[1, 1, 1] == pytest.approx(stay[1])
    assert bank.transmats[1, 1, 1] == 1.0
    assert SegmentModel.from_manifest(sm.to_manifest()) == sm
    bad = sm.to_manifest()
    bad["last_state_stay"] = [0.0, 1.0]
    with pytest.raises(ValueError, match="last_state_stay"):
        SegmentModel.from_manifest(bad)


def test_the_stream_filler_replaces_the_banks_null_model_padded():
    bank = _clean_bank(n_states=2)
    filler = DiscreteHMM(np.array([1.0]), np.array([[1.0]]), np.array([[0.8, 0.1, 0.1]]))
    sp = SegmentalSpotter(bank, [0, 1, 2], _clean_model(), {}, 15.0, null_hmm=filler)
    np.testing.assert_allclose(sp.hmms.startprobs[0], [1.0, 0.0])
    np.testing.assert_allclose(sp.hmms.transmats[0], np.eye(2))
    np.testing.assert_allclose(sp.hmms.emissionprobs[0, 0], [0.8, 0.1, 0.1])
    np.testing.assert_allclose(sp.hmms.emissionprobs[1], bank.emissionprobs[1])  # gestures untouched
    # a null segment's score is the filler's likelihood
    x = np.array([0, 0, 1, 0])
    for k, s in enumerate(x):
        sp.step(int(s), k / 15.0)
    assert sp.scores.in_progress[3 % sp.ring, 0, 4] == pytest.approx(filler.log_likelihood(x))
    with pytest.raises(ValueError, match="null_hmm"):
        SegmentalSpotter(
            bank,
            [0, 1, 2],
            _clean_model(),
            {},
            15.0,
            null_hmm=DiscreteHMM(np.full(3, 1 / 3), np.full((3, 3), 1 / 3), np.full((3, 3), 1 / 3)),
        )


def test_a_tampered_filler_in_the_manifest_is_refused_naming_it():
    good = null_hmm_to_manifest(
        DiscreteHMM(np.array([0.5, 0.5]), np.full((2, 2), 0.5), np.full((2, 3), 1 / 3))
    )
    assert null_hmm_from_manifest(good, 3).n_states == 2
    bad_rows = dict(good, transmat=[[0.9, 0.3], [0.5, 0.5]])
    for d, n_symbols, msg in (
        (bad_rows, 3, "null_hmm"),
        (good, 4, "symbols"),
        ({"startprob": [1.0]}, 3, "needs"),
    ):
        with pytest.raises(ValueError, match=msg):
            null_hmm_from_manifest(d, n_symbols)


def test_pauses_after_a_take_train_a_filler_of_their_own():
    segs = np.array([[1, 1.0, 3.0], [3, 3.5, 6.0], [2, 6.4, 8.0], [3, 9.0, 11.0]])
    pieces = _class_pieces(segs, 12.0, 15.0, hold=True)
    assert [p[0] for p in pieces] == [0, 1, NULL_HOLD, 3, 0, 2, NULL_HOLD, 3, 0]
    assert [p[0] for p in _class_pieces(segs, 12.0, 15.0)].count(NULL_HOLD) == 0
    assert is_hold_gap(segs, 3.1) and is_hold_gap(segs, 8.5)
    assert not is_hold_gap(segs, 0.5) and not is_hold_gap(segs, 6.2)
    model = fit_segment_model([(segs, 12.0)] * 3, [0, 1, 2, 3, NULL_HOLD], 15.0)
    tr = np.array(model.transitions)
    assert tr[1, 4] > 0.9 and tr[2, 4] > 0.9  # a take ends into the hold
    assert tr[3, 0] > 0.9  # a join into the plain rest
    assert tr[4, 3] > 0.9  # the hold into the join


def test_the_hold_filler_is_no_gesture_to_the_rest_of_the_agent():
    """A pause after gesture 1 that the hold filler explains: no event, belief on none."""
    hold = DiscreteHMM(np.array([1.0]), np.array([[1.0]]), np.array([[0.05, 0.05, 0.9]]))
    bank = _clean_bank()
    tr = (
        np.array(
            [
                [0.1, 0.45, 0.45, 0.0],
                [0.01, 0.01, 0.01, 0.97],
                [0.98, 0.01, 0.01, 0.0],
                [0.05, 0.05, 0.9, 0.0],
            ]
        )
        + 1e-3
    )
    tr /= tr.sum(axis=1, keepdims=True)
    sm = SegmentModel(
        (0, 1, 2, NULL_HOLD),
        (math.log(6), math.log(20), math.log(20), math.log(8)),
        (0.4, 0.15, 0.15, 0.4),
        (1, 10, 10, 1),
        (20, 40, 40, 30),
        tuple(map(tuple, tr)),
    )
    sp = SegmentalSpotter(bank, [0, 1, 2], sm, {}, 15.0, commit_lag_frames=8, hold_hmm=hold)
    assert list(sp.classes) == [0, 1, 2, NULL_HOLD] and list(sp.labels) == [0, 1, 2, 0]
    x = np.array([0] * 6 + [1] * 20 + [2] * 8 + [2] * 20 + [0] * 12)
    steps = [sp.step(int(s), k / 15.0) for k, s in enumerate(x)]
    events = [e for st in steps for e in st.events] + sp.flush()
    assert [e.label for e in events] == [1, 2]
    assert all(st.posterior.shape == (6,) and abs(st.posterior.sum() - 1) < 1e-9 for st in steps)
    assert {st.label for st in steps} <= {0, 1, 2}


def test_the_hold_is_entered_only_after_a_take(monkeypatch):
    """The hold is the pause right after a take: learned transitions into it from anything else
    are at HOLD_ENTRY_FLOOR, so a pause after a join that the hold explains better than the
    null filler is still decoded as the null filler (it once took the pause before a screwing
    and the screwing's start); with the old floor the same stream goes to the hold."""
    fps = 15.0
    # sessions: take (1), pause, join (3), pause, ...: 20-frame gestures, 8-frame pauses
    spans, t = [], 8 / fps
    for k in range(8):
        spans.append([1 if k % 2 == 0 else 3, t, t + 20 / fps])
        t += 28 / fps
    segs = np.array(spans)
    classes = [0, 1, 3, NULL_HOLD]
    model = fit_segment_model([(segs, t)] * 3, classes, fps)
    tr = np.array(model.transitions)
    assert tr[1, 3] > 0.9  # a take into the hold
    assert tr[0, 3] <= fitting.HOLD_ENTRY_FLOOR and tr[2, 3] <= fitting.HOLD_ENTRY_FLOOR  # nothing else does
    assert (
        tr[3, 0] >= fitting.TRANSITION_FLOOR * 0.9 and tr[3, 2] > 0.9
    )  # the hold into the join, or the null

    def lr(symbol):  # a 2-state left-right gesture emitting ``symbol``
        em = np.full((2, 3), 0.05)
        em[:, symbol] = 0.9
        return DiscreteHMM(np.array([1.0, 0.0]), np.array([[0.8, 0.2], [0.0, 1.0]]), em)

    null = DiscreteHMM(np.array([1.0]), np.array([[1.0]]), np.array([[0.5, 0.25, 0.25]]))
    hold = DiscreteHMM(np.array([1.0]), np.array([[1.0]]), np.array([[0.95, 0.025, 0.025]]))
    bank = HMMBank([null, lr(1), lr(2)])
    x = np.array(([0] * 8 + [1] * 20 + [0] * 8 + [2] * 20) * 2 + [0] * 10)

    def fillers_after(m):
        sp = SegmentalSpotter(bank, [0, 1, 3], m, {}, fps, commit_lag_frames=10, hold_hmm=hold)
        path, record = [], sp._event

        def event(i, a, b):
            path.append(int(sp.classes[i]))
            return record(i, a, b)

        sp._event = event
        events = decode_symbols(sp, x, np.arange(len(x)) / fps)
        assert [e.label for e in events] == [1, 3, 1, 3]
        return {(a, b) for a, b in itertools.pairwise(path) if a > 0}

    assert fillers_after(model) == {(1, NULL_HOLD), (3, 0)}
    monkeypatch.setattr(fitting, "HOLD_ENTRY_FLOOR", fitting.TRANSITION_FLOOR)
    assert (3, NULL_HOLD) in fillers_after(fit_segment_model([(segs, t)] * 3, classes, fps))


def test_the_within_worker_spread_is_learned_apart_from_the_pace():
    """Two workers, one 30 % slower in everything: the pooled log-duration spread carries the
    pace, the within-worker one only each worker's own jitter; fillers are not paced."""
    rng = np.random.default_rng(0)
    sessions = []
    for pace in (1.0, 1.3):
        segs, t = [], 1.0
        for _ in range(12):
            for label, d in ((1, 2.0), (3, 3.0)):
                d = d * pace * math.exp(rng.normal(0.0, 0.02))
                segs.append((label, t, t + d))
                t += d + rng.uniform(0.3, 0.9)
        sessions.append((np.array(segs), t + 1.0))
    model = fit_segment_model(sessions, [0, 1, 3], 15.0)
    assert model.log_std[1] > 0.1  # log(1.3) / 2 between the workers
    assert model.within_log_std[1] == pytest.approx(0.02, abs=0.01)
    assert model.within_log_std[0] == 0.0
    assert SegmentModel.from_manifest(model.to_manifest()) == model


def test_paced_durations_shift_stretch_and_narrow_gestures_only():
    sm = dataclasses.replace(_clean_model(), within_log_std=(0.0, 0.03, 0.2))
    p = math.log(0.8)
    fast = sm.paced(p, 0)
    assert fast.log_mean[0] == sm.log_mean[0] and fast.log_std == sm.log_std  # no event yet: no narrowing
    assert fast.log_mean[1] == pytest.approx(sm.log_mean[1] + p)
    assert fast.min_frames[1] == 8 and fast.max_frames[1] == 40  # support stretched towards the pace
    after = sm.paced(p, 3)
    # narrowed to the within-worker spread, at least DURATION_MIN_LOG_STD, never widened
    assert after.log_std == (0.4, pytest.approx(DURATION_MIN_LOG_STD), 0.15)
    assert sm.paced(math.log(1.25), 1).max_frames[1] == 50


def test_online_pace_follows_a_fast_worker_and_reset_forgets_it():
    """Gestures 20 % shorter than the training mean: after a few committed takes the spotter's
    pace is their log-ratio (shrunk by the prior), its duration pmf peaks at the worker's
    length; reset() goes back to the average worker."""
    rng = np.random.default_rng(5)
    sm = dataclasses.replace(_clean_model(), within_log_std=(0.0, 0.03, 0.03))
    sp = SegmentalSpotter(_clean_bank(), [0, 1, 2], sm, {}, 15.0, commit_lag_frames=10)
    base_pmf = sp.durations.log_pmf.copy()
    spans = [(0, 6)] + [(c, n) for _ in range(3) for c, n in ((1, 16), (0, 6), (2, 16), (0, 6))]
    events = decode_symbols_keep(sp, _stream(spans, rng, flip=0.0))
    assert [e.label for e in events] == [1, 2] * 3
    n = len(sp.pace_ratios)
    assert n == 6
    assert sp.pace == pytest.approx(n / (n + PACE_PRIOR_EVENTS) * math.log(16 / 20), abs=0.03)
    assert int(np.argmax(sp.durations.log_pmf[1])) in (15, 16, 17) and int(np.argmax(base_pmf[1])) in (19, 20)
    sp.reset()
    assert sp.pace == 0.0 and not sp.pace_ratios
    np.testing.assert_array_equal(sp.durations.log_pmf, base_pmf)


def decode_symbols_keep(sp, x):
    """Every event of a stream, without resetting the spotter at the end (its pace stays)."""
    events = []
    for k, s in enumerate(x):
        events += sp.step(int(s), k / 15.0).events
    return events + sp.flush()


# --------------------------------------------------------------------------- the gun's states
def _gun_term(states, s, e, zone_len, lead, tail, lr, finished):
    """The screwing's gun log-ratio of frames s..e, written out zone by zone."""
    d = e - s + 1
    a = min(int(math.floor(lead * zone_len + 0.5)), d)
    b = min(int(math.floor(tail * zone_len + 0.5)), d - a) if finished else 0
    out = 0.0
    for k in range(s, e + 1):
        z = 0 if k < s + a else (2 if k > e - b else 1)
        if states[k] == 1:
            out += lr[z][0]
        elif states[k] == 0:
            out += lr[z][1]
    return out


_GUN = GunModel(0.2, 0.15, ((1.0, -0.1), (4.0, -3.0), (1.5, -0.2)))


@pytest.mark.parametrize("seed", range(4))
def test_the_gun_term_of_screwings_equals_brute_force_over_every_segmentation(seed):
    rng = np.random.default_rng(100 + seed)
    m_n, s_n, k_n, d_max, n = 3, 3, 4, 4, 7
    bank = _random_bank(rng, m_n, s_n, k_n, zeros=seed % 2 == 1)
    sm = dataclasses.replace(_segment_model(rng, m_n, d_max), classes=(0, 4, 2))  # class index 1 is G4
    x = rng.integers(0, k_n, n)
    states = rng.integers(-1, 2, n)  # unknown, still, moving
    prior = np.log(rng.dirichlet(np.ones(m_n)))
    sp = SegmentalSpotter(bank, [0, 4, 2], sm, {}, 15.0, commit_lag_frames=1000, topology="ergodic", gun=_GUN)
    for k in range(n):
        step_prior = np.zeros(6)
        step_prior[[0, 4, 2]] = prior
        sp.step(int(x[k]), k / 15.0, step_prior, gun_state=int(states[k]))
    expect = sp.durations.expected_frames[1]

    def gun(
        m, a, b, finished
    ):  # the screwing (class index 1) sizes a segment going on by its expected length
        if m != 1:
            return 0.0
        zone_len = (b - a + 1) if finished else max(b - a + 1, expect)
        return _gun_term(states, a, b, zone_len, _GUN.lead_frac, _GUN.tail_frac, _GUN.log_ratio, finished)

    best, total, best_open, belief = _brute(bank, sm, x, prior, d_max, extra=gun)
    _assert_equal_to_brute(sp, n, best, total, best_open, belief)


def _screw_bank():
    """Class index 1 (G4) and 2 emit the same symbols: only the gun tells them apart."""
    hmms = []
    for c in (0, 1, 1):
        em = np.full((1, 2), 0.1)
        em[0, c] = 0.9
        hmms.append(DiscreteHMM(np.ones(1), np.ones((1, 1)), em))
    return HMMBank(hmms)


def _screw_model():
    tr = np.array([[0.1, 0.45, 0.45], [0.98, 0.01, 0.01], [0.98, 0.01, 0.01]])
    return SegmentModel(
        (0, 4, 2),
        (math.log(8), math.log(30), math.log(30)),
        (0.4, 0.15, 0.15),
        (1, 15, 15),
        (30, 60, 60),
        tuple(map(tuple, tr)),
    )


def _screw_stream():
    """null 10, a screwing of 30 frames (gun moving from its 7th to its 26th), null 10, the other
    gesture 30 frames (gun still), null 20; the gun's states per frame."""
    x = np.array([0] * 10 + [1] * 30 + [0] * 10 + [1] * 30 + [0] * 20)
    gun = np.zeros(x.size, int)
    gun[10 + 6 : 10 + 26] = 1
    return x, gun


def test_the_gun_tells_a_screwing_from_a_gesture_that_looks_the_same():
    x, gun = _screw_stream()
    labels = {}
    for use in (False, True):
        sp = SegmentalSpotter(
            _screw_bank(),
            [0, 4, 2],
            _screw_model(),
            {},
            15.0,
            commit_lag_frames=10,
            topology="ergodic",
            gun=_GUN if use else None,
        )
        labels[use] = [
            (e.label, round(e.t_start * 15 + 0.5), round(e.t_end * 15 - 0.5))
            for e in decode_symbols(sp, x, np.arange(x.size) / 15.0, gun if use else None)
        ]
    assert [lab for lab, _, _ in labels[True]] == [4, 2]
    for (_, a, b), (a0, b0) in zip(labels[True], ((10, 39), (50, 79))):
        assert abs(a - a0) <= 1 and abs(b - b0) <= 1
    assert [lab for lab, _, _ in labels[False]] != [4, 2]  # depth alone cannot tell them apart


def test_gun_states_arriving_late_decode_like_states_known_at_once():
    x, gun = _screw_stream()
    x, gun = np.tile(x, 3), np.tile(gun, 3)
    t = np.arange(x.size) / 15.0
    known = SegmentalSpotter(
        _screw_bank(),
        [0, 4, 2],
        _screw_model(),
        {},
        15.0,
        commit_lag_frames=10,
        topology="ergodic",
        gun=_GUN,
        gun_wait_frames=30,
    )
    expected = decode_symbols(known, x, t, gun)
    late = SegmentalSpotter(
        _screw_bank(),
        [0, 4, 2],
        _screw_model(),
        {},
        15.0,
        commit_lag_frames=10,
        topology="ergodic",
        gun=_GUN,
        gun_wait_frames=30,
    )
    events = []
    for k in range(x.size):
        if k % 15 == 0 and k >= 20:  # every second, the states up to 1.3 s ago are decided
            decided = t[k] - 1.3
            late.observe_gun(lambda tt: gun[np.rint(np.asarray(tt) * 15).astype(int)], decided)
        events += late.step(int(x[k]), float(t[k])).events
    events += late.flush()
    assert [(e.label, e.t_start, e.t_end) for e in events] == [
        (e.label, e.t_start, e.t_end) for e in expected
    ]
    assert [e.label for e in expected] == [4, 2] * 3


def test_events_say_whether_the_decoder_had_the_guns_states_through_them():
    x, gun = _screw_stream()
    t = np.arange(x.size) / 15.0

    def spotter(with_gun=True):
        return SegmentalSpotter(
            _screw_bank(),
            [0, 4, 2],
            _screw_model(),
            {},
            15.0,
            commit_lag_frames=10,
            topology="ergodic",
            gun=_GUN if with_gun else None,
            gun_wait_frames=12,
        )

    decided = decode_symbols(spotter(), x, t, gun)
    assert [e.label for e in decided] == [4, 2] and all(e.gun_decoded for e in decided)
    # the detector ran but never knew (bias unknown): the decoder was depth-only
    unknown = decode_symbols(spotter(), x, t, np.full(x.size, -1))
    assert unknown and not any(e.gun_decoded for e in unknown)
    # states that never came (a dead IMU): committed after the wait, without them
    assert not any(e.gun_decoded for e in decode_symbols(spotter(), x, t))
    assert not any(e.gun_decoded for e in decode_symbols(spotter(with_gun=False), x, t))
    # states decided only up to the screwing's middle: its end was decoded without them
    sp = spotter()
    events = []
    for k in range(x.size):
        sp.observe_gun(lambda tt: gun[np.rint(np.asarray(tt) * 15).astype(int)], min(t[k], t[25]))
        events += sp.step(int(x[k]), float(t[k])).events
    events += sp.flush()
    assert events and not any(e.gun_decoded for e in events)


def test_a_segment_waits_for_the_gun_then_commits_without_it():
    x, _ = _screw_stream()
    lag, wait = 10, 12
    sp = SegmentalSpotter(
        _screw_bank(),
        [0, 4, 2],
        _screw_model(),
        {},
        15.0,
        commit_lag_frames=lag,
        topology="ergodic",
        gun=_GUN,
        gun_wait_frames=wait,
    )
    assert sp.ring >= sp.max_frames + lag + wait
    first = next(k for k in range(x.size) if sp.step(int(x[k]), k / 15.0).events)
    assert (
        first >= 39 + lag + wait
    )  # the gesture's last frame, the lag, the wait for the gun (which never came)
    sp2 = SegmentalSpotter(
        _screw_bank(),
        [0, 4, 2],
        _screw_model(),
        {},
        15.0,
        commit_lag_frames=lag,
        topology="ergodic",
        gun=_GUN,
        gun_wait_frames=wait,
    )
    first2 = None
    for k in range(x.size):
        sp2.observe_gun(lambda tt: np.zeros(len(tt), int), k / 15.0)  # every state decided at once
        if sp2.step(int(x[k]), k / 15.0).events:
            first2 = k
            break
    assert first2 is not None and 39 + lag <= first2 < 39 + lag + wait


def test_fit_gun_model_learns_where_a_screwing_runs_the_gun():
    t = np.arange(400) / 10.0
    st = np.zeros(t.size, int)
    st[[300, 301]] = 1  # a false alarm outside any screwing
    segs = []
    for a in (2.0, 10.0, 20.0):  # screwings of 4 s: the gun runs from 0.8 s to 3.4 s
        segs.append((4, a, a + 3.95))
        st[int(round((a + 0.8) * 10)) : int(round((a + 3.5) * 10))] = 1
    segs.append((3, 30.0, 32.0))
    g = fit_gun_model([(np.array(segs), t, st)])
    assert g.lead_frac == pytest.approx(0.2)
    assert g.tail_frac == pytest.approx(0.125)
    lr = np.array(g.log_ratio)
    assert lr[1, 0] > 3.0 and lr[1, 1] < -2.0  # the middle runs the gun
    assert lr[0, 1] > -0.5 and lr[2, 1] > -0.5  # the lead and the tail need not
    st[:] = 0
    with pytest.raises(ValueError, match="gun model"):
        fit_gun_model([(np.array(segs), t, st)])


@pytest.mark.parametrize(
    "change, message",
    [
        ({"lead_frac": 0.7}, "within \\[0, 0.5\\)"),
        ({"log_ratio": [[1.0, 0.0]]}, "3 x 2"),
        ({"log_ratio": [[1.0, 0.0], [float("nan"), 0.0], [1.0, 0.0]]}, "3 x 2"),
        ({"tail_frac": "x"}, "numbers"),
    ],
)
def test_a_bad_gun_model_in_the_manifest_is_refused_naming_it(change, message):
    good = _GUN.to_manifest()
    assert GunModel.from_manifest(good) == _GUN
    with pytest.raises(ValueError, match=message):
        GunModel.from_manifest({**good, **change})
    with pytest.raises(ValueError, match="spotting.segmental.gun"):
        GunModel.from_manifest({"lead_frac": 0.1})


# --------------------------------------------------------------------------- the hands' speed
def _motion_model(rng, m_n, n_bins=3, delay=0):
    lr = rng.normal(0.0, 1.5, (m_n, 3, n_bins))
    return MotionModel(
        5,
        tuple(0.05 * (1 + np.arange(n_bins - 1))),
        (0.25, 0.2),
        tuple(tuple(tuple(float(x) for x in row) for row in zone) for zone in lr),
        delay_frames=delay,
    )


@pytest.mark.parametrize("seed, delay", [(0, 0), (1, 0), (2, 2), (3, 2), (4, 1)])
def test_the_motion_term_of_every_class_equals_brute_force_over_every_segmentation(seed, delay):
    """With a delay, the state pushed at frame k is frame k - delay's: the last ``delay`` frames
    are still unknown, and every earlier one was re-decoded once its state came."""
    rng = np.random.default_rng(200 + seed)
    m_n, s_n, k_n, d_max, n = 3, 3, 4, 4, 7
    bank = _random_bank(rng, m_n, s_n, k_n, zeros=seed % 2 == 1)
    sm = dataclasses.replace(_segment_model(rng, m_n, d_max), classes=(0, 4, 2))
    mm = _motion_model(rng, m_n, delay=delay)
    x = rng.integers(0, k_n, n)
    pushed = rng.integers(-1, 3, n)  # -1: unknown (a hand not seen yet)
    motion = np.concatenate([pushed[delay:], np.full(delay, -1)])  # per frame
    gun = rng.integers(-1, 2, n)
    prior = np.log(rng.dirichlet(np.ones(m_n)))
    sp = SegmentalSpotter(
        bank, [0, 4, 2], sm, {}, 15.0, commit_lag_frames=1000, topology="ergodic", gun=_GUN, motion=mm
    )
    for k in range(n):
        step_prior = np.zeros(6)
        step_prior[[0, 4, 2]] = prior
        sp.step(int(x[k]), k / 15.0, step_prior, gun_state=int(gun[k]), motion_state=int(pushed[k]))
    expect = sp.durations.expected_frames.copy()
    lr = np.array(mm.log_ratio)

    def extra(m, a, b, finished):
        d = b - a + 1
        total = 0.0
        zone_len = d if finished else max(d, expect[m])
        lead = min(int(math.floor(mm.zone_frac[0] * zone_len + 0.5)), d)
        tail = min(int(math.floor(mm.zone_frac[1] * zone_len + 0.5)), d - lead) if finished else 0
        for k in range(a, b + 1):
            z = 0 if k < a + lead else (2 if k > b - tail else 1)
            if motion[k] >= 0:
                total += lr[m, z, motion[k]]
        if m == 1:  # the screwing also sees the gun
            total += (
                _gun_term(
                    gun,
                    a,
                    b,
                    zone_len if not finished else d,
                    _GUN.lead_frac,
                    _GUN.tail_frac,
                    _GUN.log_ratio,
                    finished,
                )
                if finished
                else _gun_term(
                    gun,
                    a,
                    b,
                    max(d, sp.durations.expected_frames[1]),
                    _GUN.lead_frac,
                    _GUN.tail_frac,
                    _GUN.log_ratio,
                    finished,
                )
            )
        return total

    best, total, best_open, belief = _brute(bank, sm, x, prior, d_max, extra=extra)
    _assert_equal_to_brute(sp, n, best, total, best_open, belief)


def test_fit_motion_model_learns_that_pauses_are_still_and_gestures_move():
    t = np.arange(600) / 15.0
    st = np.zeros(t.size, int)
    segs = []
    for a in (2.0, 12.0, 24.0):  # gestures of 3 s: fast in their first and last 0.6 s, slow between
        segs.append((3, a, a + 3.0))
        k0, k1 = int(round(a * 15)), int(round((a + 3.0) * 15))
        st[k0 : k1 + 1] = 1
        st[k0 : k0 + 9] = 2
        st[k1 - 8 : k1 + 1] = 2
    st[300:310] = -1
    mm = fit_motion_model(
        [(np.array(segs), t, st)], [0, 3], 5, (0.03, 0.1), (0.2, 0.2), delay=0, per_hand=False
    )
    lr = np.array(mm.log_ratio)  # classes 0, 3 x lead, middle, tail x bins
    assert lr.shape == (2, 3, 3)
    assert np.all(lr[0, :, 0] > 0.15) and np.all(lr[0, :, 2] < -2.0)  # the null class rests
    assert lr[1, 0, 2] > 1.0 and lr[1, 2, 2] > 1.0 and lr[1, 1, 1] > 1.0 and lr[1, 1, 2] < 0.0
    assert MotionModel.from_manifest(mm.to_manifest(), 2) == mm
    with pytest.raises(ValueError, match="hand-motion"):
        fit_motion_model([(np.array(segs), t, np.full(t.size, -1))], [0, 3])


def test_hand_motion_tells_a_pause_from_a_gesture_that_looks_the_same():
    """Class 1 emits the same symbol as the null class: only the hands' speed tells them apart."""
    hmms = [DiscreteHMM(np.ones(1), np.ones((1, 1)), np.array([[0.9, 0.1]])) for _ in range(2)]
    bank = HMMBank(hmms)
    tr = np.array([[0.1, 0.9], [0.98, 0.02]])
    sm = SegmentModel(
        (0, 1), (math.log(12), math.log(20)), (0.5, 0.3), (1, 8), (40, 40), tuple(map(tuple, tr))
    )
    lr = np.zeros((2, 3, 2))
    lr[0] = [[0.4, -2.0]] * 3  # a pause rests
    lr[1] = [[-2.0, 0.4]] * 3  # the gesture moves
    mm = MotionModel(5, (0.05,), (0.2, 0.2), tuple(tuple(tuple(r) for r in z) for z in lr))
    x = np.zeros(100, int)
    motion = np.zeros(100, int)
    motion[30:50] = 1
    motion[70:85] = 1
    sp = SegmentalSpotter(bank, [0, 1], sm, {}, 15.0, commit_lag_frames=10, topology="ergodic", motion=mm)
    ev = [
        (e.label, round(e.t_start * 15 + 0.5), round(e.t_end * 15 - 0.5))
        for e in decode_symbols(sp, x, np.arange(100) / 15.0, motion_states=motion)
    ]
    assert [e[0] for e in ev] == [1, 1]
    for (_, a, b), (a0, b0) in zip(ev, ((30, 49), (70, 84))):
        assert abs(a - a0) <= 1 and abs(b - b0) <= 1
    sp = SegmentalSpotter(bank, [0, 1], sm, {}, 15.0, commit_lag_frames=10, topology="ergodic", motion=mm)
    unknown = decode_symbols(sp, x, np.arange(100) / 15.0, motion_states=np.full(100, -1))
    assert [(e.label, round(e.t_start * 15 + 0.5)) for e in unknown] != [(1, 30), (1, 70)]


@pytest.mark.parametrize(
    "change, message",
    [
        ({"window_frames": 0}, "window_frames"),
        ({"window_frames": 2.5}, "window_frames"),
        ({"edges_m_s": [0.1, 0.05]}, "increasing"),
        ({"zone_frac": [0.6, 0.1]}, "zone_frac"),
        ({"log_ratio": [[[0.0, 0.0, 0.0]] * 3]}, "3 x 3 x 3"),
        ({"log_ratio": "x"}, "numbers"),
        ({"per_hand": "yes"}, "per_hand"),
        ({"per_hand": True}, "3 x 9"),  # a state per pair of bins: 9 of them
        ({"delay_frames": 6}, "delay_frames"),
        ({"delay_frames": -1}, "delay_frames"),
    ],
)
def test_a_bad_motion_model_in_the_manifest_is_refused_naming_it(change, message):
    good = _motion_model(np.random.default_rng(0), 3).to_manifest()
    assert MotionModel.from_manifest(good, 3).to_manifest() == good
    with pytest.raises(ValueError, match=message):
        MotionModel.from_manifest({**good, **change}, 3)
    with pytest.raises(ValueError, match="spotting.segmental.motion"):
        MotionModel.from_manifest({"window_frames": 5}, 3)
