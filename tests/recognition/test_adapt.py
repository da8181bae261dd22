"""MAP adaptation and adding a class: against hmmlearn's forward-backward and the limits of tau."""

import itertools
import math

import numpy as np
import pytest
from hmmlearn.hmm import CategoricalHMM

from agent.recognition import DiscreteHMM, SequenceClassifier
from agent.recognition.adapt import (
    adapt_classifier,
    add_class,
    expected_counts,
    map_adapt_duration,
    map_adapt_emissions,
    map_adapt_gaussian,
    matched_emission_pseudocount,
)

from .synthetic import gesture_sequences
from .test_hmm import CASES, random_hmm, sample

RTOL = 1e-9


def theirs(hmm):
    m = CategoricalHMM(hmm.n_states, n_features=hmm.n_symbols, init_params="", params="e", n_iter=1)
    m.startprob_ = hmm.startprob.copy()
    m.transmat_ = hmm.transmat.copy()
    m.emissionprob_ = hmm.emissionprob.copy()
    return m


def hmmlearn_emission_counts(hmm, seqs):
    m = theirs(hmm)
    X = np.concatenate(seqs)[:, None]
    ll, post = m.score_samples(X, [len(s) for s in seqs])
    counts = np.zeros((hmm.n_states, hmm.n_symbols))
    np.add.at(counts.T, X[:, 0], post)
    first = np.cumsum([0] + [len(s) for s in seqs[:-1]])
    return ll, counts, post[first].sum(axis=0)


@pytest.mark.parametrize("seed, n_states, n_symbols, topology, near_zero", CASES)
def test_expected_counts_equal_hmmlearn_posteriors(seed, n_states, n_symbols, topology, near_zero):
    rng = np.random.default_rng(100 + seed)
    hmm = random_hmm(rng, n_states, n_symbols, topology=topology, near_zero=near_zero)
    seqs = [sample(rng, hmm, n) for n in (1, 2, 9, 80, 600)]
    stats = expected_counts(hmm, seqs)
    ll, counts, start = hmmlearn_emission_counts(hmm, seqs)
    assert stats.log_likelihood == pytest.approx(ll, rel=RTOL)
    np.testing.assert_allclose(stats.emissions, counts, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(stats.start, start, rtol=1e-7, atol=1e-9)
    assert stats.emissions.sum() == pytest.approx(sum(len(s) for s in seqs), rel=1e-12)


def test_transition_counts_equal_brute_force():
    # every state path of a short sequence, weighted by its probability
    rng = np.random.default_rng(5)
    hmm = random_hmm(rng, 3, 4, near_zero=True)
    seq = np.array([0, 3, 3, 1, 2])
    stats = expected_counts(hmm, [seq])
    trans = np.zeros((3, 3))
    total = 0.0
    for path in itertools.product(range(3), repeat=len(seq)):
        p = hmm.startprob[path[0]] * hmm.emissionprob[path[0], seq[0]]
        for t in range(1, len(seq)):
            p *= hmm.transmat[path[t - 1], path[t]] * hmm.emissionprob[path[t], seq[t]]
        total += p
        for t in range(1, len(seq)):
            trans[path[t - 1], path[t]] += p
    np.testing.assert_allclose(stats.transitions, trans / total, rtol=1e-9, atol=1e-300)
    assert stats.log_likelihood == pytest.approx(math.log(total), rel=1e-12)


@pytest.mark.parametrize("seed, n_states, n_symbols, topology, near_zero", CASES)
def test_tau_zero_is_hmmlearns_ml_emission_update(seed, n_states, n_symbols, topology, near_zero):
    rng = np.random.default_rng(200 + seed)
    hmm = random_hmm(rng, n_states, n_symbols, topology=topology, near_zero=near_zero)
    seqs = [sample(rng, hmm, n) for n in (3, 50, 400)]
    ours = map_adapt_emissions(hmm, seqs, tau=0.0)
    m = theirs(hmm)
    m.fit(np.concatenate(seqs)[:, None], [len(s) for s in seqs])
    np.testing.assert_allclose(ours.emissionprob, m.emissionprob_, rtol=1e-7, atol=1e-12)
    assert np.array_equal(ours.transmat, hmm.transmat) and np.array_equal(ours.startprob, hmm.startprob)


def test_tau_limits_and_between():
    rng = np.random.default_rng(9)
    hmm = random_hmm(rng, 4, 10)
    other = random_hmm(rng, 4, 10)  # the new worker: another emission pattern
    seqs = [sample(rng, other, 200) for _ in range(3)]
    assert map_adapt_emissions(hmm, seqs, math.inf).emissionprob.tobytes() == hmm.emissionprob.tobytes()
    np.testing.assert_allclose(map_adapt_emissions(hmm, seqs, 1e12).emissionprob, hmm.emissionprob, rtol=1e-8)
    ml = map_adapt_emissions(hmm, seqs, 0.0).emissionprob
    np.testing.assert_allclose(map_adapt_emissions(hmm, seqs, 1e-12).emissionprob, ml, rtol=1e-8)
    mid = map_adapt_emissions(hmm, seqs, 50.0).emissionprob
    # a convex combination, row by row, of the prior and the ML estimate
    counts = expected_counts(hmm, seqs).emissions
    w = (counts.sum(1) / (counts.sum(1) + 50.0))[:, None]
    np.testing.assert_allclose(mid, w * ml + (1 - w) * hmm.emissionprob, rtol=1e-12)
    np.testing.assert_allclose(mid.sum(1), 1.0, rtol=1e-12)
    # more MAP-EM iterations never lower the MAP objective's data term much below one iteration
    lls = [
        DiscreteHMM(hmm.startprob, hmm.transmat, map_adapt_emissions(hmm, seqs, 5.0, n_iter=k).emissionprob)
        .log_likelihoods(seqs)
        .sum()
        for k in (1, 5)
    ]
    assert lls[1] >= lls[0] - 1e-9


def test_bad_inputs():
    hmm = random_hmm(np.random.default_rng(0), 2, 3)
    for tau in (-1.0, float("nan"), "1", True):
        with pytest.raises(ValueError, match="tau must be a number"):
            map_adapt_emissions(hmm, [np.array([0, 1])], tau)
    with pytest.raises(ValueError, match="symbol"):
        map_adapt_emissions(hmm, [np.array([0, 7])], 1.0)
    impossible = DiscreteHMM([1.0, 0.0], [[1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0, 0.0], [0.0, 0.5, 0.5]])
    with pytest.raises(ValueError, match="probability 0"):
        map_adapt_emissions(impossible, [np.array([0, 1])], 1.0)


def test_gaussian_duration_limits():
    rng = np.random.default_rng(4)
    x = rng.normal(3.0, 0.4, 12)
    g = map_adapt_gaussian(2.0, 0.2, x, math.inf)
    assert (g.mean, g.std) == (2.0, 0.2)
    g = map_adapt_gaussian(2.0, 0.2, x, 1e12)
    assert g.mean == pytest.approx(2.0, rel=1e-9) and g.std == pytest.approx(0.2, rel=1e-6)
    g = map_adapt_gaussian(2.0, 0.2, x, 0.0)
    assert g.mean == pytest.approx(x.mean(), rel=1e-14) and g.std == pytest.approx(x.std(), rel=1e-14)
    # between the limits: pulled from the prior towards the data
    a = map_adapt_gaussian(2.0, 0.2, x, 6.0)
    assert 2.0 < a.mean < x.mean()
    b = map_adapt_gaussian(2.0, 0.2, [], 6.0)
    assert (b.mean, b.std) == (2.0, 0.2)
    with pytest.raises(ValueError, match="at least one"):
        map_adapt_gaussian(2.0, 0.2, [], 0.0)
    with pytest.raises(ValueError, match="std must be > 0"):
        map_adapt_gaussian(2.0, 0.0, x, 1.0)
    with pytest.raises(ValueError, match="non-finite"):
        map_adapt_gaussian(2.0, 0.2, [1.0, float("nan")], 1.0)


def test_log_normal_duration():
    frames = np.array([20, 25, 30, 22])
    g = map_adapt_duration(math.log(40), 0.3, frames, 0.0)
    assert g.mean == pytest.approx(np.log(frames).mean(), rel=1e-14)
    with pytest.raises(ValueError, match="at least 1 frame"):
        map_adapt_duration(3.0, 0.3, [0, 5], 1.0)


def fitted(n_classes=4, seed=0):
    X, y = gesture_sequences(n_per_class=8, n_classes=n_classes, seed=seed)
    y = np.asarray(y)
    return SequenceClassifier(n_clusters=12, n_states=3, n_restarts=2, seed=1).fit(X, y), X, y


def test_adapt_classifier_keeps_codebook_and_unseen_classes():
    clf, X, y = fitted()
    keep = np.flatnonzero(y == clf.classes_[0])[:3]
    ad = adapt_classifier(clf, [X[i] for i in keep], y[keep], 2.0)
    assert np.array_equal(ad.kmeans_.cluster_centers_, clf.kmeans_.cluster_centers_)
    for c in range(1, len(clf.classes_)):
        assert ad.hmms_[c] is clf.hmms_[c]
    assert not np.array_equal(ad.hmms_[0].emissionprob, clf.hmms_[0].emissionprob)
    same = adapt_classifier(clf, [X[i] for i in keep], y[keep], math.inf)
    assert np.array_equal(same.log_likelihoods(X), clf.log_likelihoods(X))


def _levels(levels, rng):
    """A 1-D sequence holding each (value, n_frames) in turn, with a little noise."""
    x = np.concatenate([np.full(n, v, float) for v, n in levels])
    return (x + rng.normal(0.0, 0.02, x.shape))[:, None]


def test_added_class_from_few_examples_does_not_take_frames_nobody_saw():
    # class 1 is learned from 30 examples, the added class 7 from 3 sharing its start; the
    # test sequence is a class-1 repetition ending in a symbol neither saw (class 9's)
    rng = np.random.default_rng(0)
    X = [_levels([(0, 10), (1, 10)], rng) for _ in range(30)]
    X += [_levels([(4, 10), (5, 10)], rng) for _ in range(30)] + [_levels([(3, 20)], rng) for _ in range(2)]
    y = np.array([1] * 30 + [2] * 30 + [9] * 2)
    base = SequenceClassifier(n_clusters=6, n_states=2, topology="left-right", n_restarts=1, seed=0).fit(X, y)
    new = [_levels([(0, 10), (4, 10)], rng) for _ in range(3)]
    grown = add_class(base, new, 7, seed=0)
    floors = np.concatenate([h.emissionprob.min(axis=1) for h in base.hmms_])
    added = grown.hmms_[grown.classes_.tolist().index(7)].emissionprob.min(axis=1)
    # one pseudocount for 3 examples as for 30 would give the added class a ten times higher floor
    assert np.all(added < 2.0 * np.median(floors)) and np.all(added > 0.5 * np.median(floors))
    assert matched_emission_pseudocount(base, base.quantize(new)) < 0.2 * base.emission_pseudocount
    assert grown.predict([_levels([(0, 14), (1, 3), (3, 9)], rng)])[0] != 7
    # and its own examples are still its
    assert (grown.predict(new) == 7).all()


def test_add_class_leaves_existing_scores_bit_identical():
    clf4, X, y = fitted(n_classes=5, seed=3)
    old = y != clf4.classes_[-1]
    new_label = int(clf4.classes_[-1])
    base = SequenceClassifier(n_clusters=12, n_states=3, n_restarts=2, seed=1).fit(
        [X[i] for i in np.flatnonzero(old)], y[old]
    )
    grown = add_class(base, [X[i] for i in np.flatnonzero(~old)], new_label, seed=2)
    assert grown.classes_.tolist() == sorted(base.classes_.tolist() + [new_label])
    ll_old, ll_new = base.log_likelihoods(X), grown.log_likelihoods(X)
    cols = [grown.classes_.tolist().index(c) for c in base.classes_.tolist()]
    assert ll_new[:, cols].tobytes() == ll_old.tobytes()
    # the new class is recognised on its own examples
    assert (grown.predict([X[i] for i in np.flatnonzero(~old)]) == new_label).mean() >= 0.75
    with pytest.raises(ValueError, match="already a class"):
        add_class(grown, X[:1], new_label)
    with pytest.raises(ValueError, match="integers"):
        add_class(base, X[:1], "G9")
