"""Adapting a trained recogniser to a new worker, and adding a class, without retraining all.

- :func:`map_adapt_emissions`: MAP re-estimation of a discrete HMM's emissions from a few of
  the new worker's sequences. The prior on each state's emission row is a Dirichlet centred on
  the existing row with weight ``tau`` (``alpha_ik - 1 = tau * B0_ik``); the E-step is the
  forward-backward of :mod:`hmm_kernels`; the M-step is ``B_ik = (n_ik + tau B0_ik) /
  (n_i + tau)``. The codebook (symbols) and the transitions are kept.
- :func:`map_adapt_duration`: a class's Gaussian (of log durations: log-normal) duration model
  under its conjugate normal-inverse-gamma prior centred on the existing mean and variance,
  worth ``tau`` observations.
- :func:`add_class`: one more class in a fitted :class:`SequenceClassifier`, its HMM trained on
  the existing codebook with its emissions' floor matched to the existing classes'
  (:func:`matched_emission_pseudocount`); the other classes' models are untouched.

``tau -> inf`` leaves every model as it is; ``tau -> 0`` gives the maximum-likelihood estimate
from the new data alone (``docs/recognition.md``, section "Adaptation").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import hmm_kernels as hk
from ._checks import check_int
from .classifier import SequenceClassifier, _check_sequences
from .hmm import DiscreteHMM, fit_hmm, pack_sequences


@dataclass(frozen=True)
class ExpectedCounts:
    """Forward-backward statistics of sequences under one HMM (the E-step)."""

    start: np.ndarray  # (N,) posterior of the first frame, summed over sequences
    transitions: np.ndarray  # (N, N) expected transition counts
    emissions: np.ndarray  # (N, M) expected counts of each symbol in each state
    log_likelihood: float  # total forward log-likelihood


def _check_tau(tau) -> float:
    if isinstance(tau, bool) or not isinstance(tau, int | float | np.floating | np.integer):
        raise ValueError(f"tau must be a number >= 0, got {tau!r}")
    t = float(tau)
    if math.isnan(t) or t < 0:
        raise ValueError(f"tau must be a number >= 0 (inf keeps the prior), got {t}")
    return t


def expected_counts(hmm: DiscreteHMM, sequences) -> ExpectedCounts:
    """Expected start, transition and emission counts of ``sequences`` (lists of symbols)."""
    if not isinstance(hmm, DiscreteHMM):
        raise ValueError(f"hmm must be a DiscreteHMM, got {type(hmm).__name__}")
    symbols, offsets = pack_sequences(sequences, hmm.n_symbols)
    n, m = hmm.n_states, hmm.n_symbols
    start, trans, emit = np.zeros(n), np.zeros((n, n)), np.zeros((n, m))
    ll = hk.accumulate_statistics(
        hmm.startprob, hmm.transmat, hmm.emissionprob, symbols, offsets, start, trans, emit
    )
    if not np.isfinite(ll):
        raise ValueError("a sequence has probability 0 under the model: it cannot be adapted to")
    return ExpectedCounts(start, trans, emit, float(ll))


def map_emissions(prior: np.ndarray, counts: np.ndarray, tau: float) -> np.ndarray:
    """The M-step: ``(counts + tau * prior) / (row counts + tau)``; rows without counts or with
    ``tau = inf`` keep the prior's row exactly."""
    prior = np.asarray(prior, dtype=np.float64)
    counts = np.asarray(counts, dtype=np.float64)
    out = prior.copy()
    if math.isinf(tau):
        return out
    n = counts.sum(axis=1)
    rows = n + tau > 0
    out[rows] = (counts[rows] + tau * prior[rows]) / (n[rows] + tau)[:, None]
    return out


def map_adapt_emissions(hmm: DiscreteHMM, sequences, tau: float, *, n_iter: int = 1) -> DiscreteHMM:
    """MAP-EM of the emissions of ``hmm`` on the new worker's ``sequences`` (symbol arrays).

    Each iteration runs forward-backward under the current model and re-estimates the emissions
    with the Dirichlet prior centred on ``hmm``'s own (the prior does not move between
    iterations). ``tau = 0`` is the maximum-likelihood update: a symbol the new data never show
    in a state gets probability 0 there, so a model to be saved needs ``tau > 0``.
    """
    tau = _check_tau(tau)
    n_iter = check_int("n_iter", n_iter, low=1)
    prior = hmm.emissionprob
    current = hmm
    for _ in range(n_iter):
        stats = expected_counts(current, sequences)
        current = DiscreteHMM(hmm.startprob, hmm.transmat, map_emissions(prior, stats.emissions, tau))
        if math.isinf(tau):
            break
    return current


@dataclass(frozen=True)
class GaussianDuration:
    """A Gaussian duration model (of ``log`` frames for the spotter's log-normal)."""

    mean: float
    std: float


def map_adapt_gaussian(mean: float, std: float, x, tau: float) -> GaussianDuration:
    """Conjugate update of a Gaussian with the prior worth ``tau`` observations.

    Normal-inverse-gamma prior ``kappa0 = tau``, ``alpha0 = tau / 2 + 1``, ``beta0 = tau std^2 /
    2``; returned: the posterior mean of ``mu`` and of ``sigma^2``: ``mu = (tau mean + n xbar) /
    (tau + n)``, ``sigma^2 = (tau std^2 + S + tau n (xbar - mean)^2 / (tau + n)) / (tau + n)``
    with ``S`` the new data's scatter. ``tau = 0``: the sample mean and the ML (biased)
    variance; ``tau = inf``: the prior.
    """
    tau = _check_tau(tau)
    for name, v in (("mean", mean), ("std", std)):
        if not math.isfinite(float(v)):
            raise ValueError(f"{name} must be finite, got {v}")
    if not std > 0:
        raise ValueError(f"std must be > 0, got {std}")
    a = np.asarray(x, dtype=np.float64).ravel()
    if a.size and not np.isfinite(a).all():
        raise ValueError("the durations hold a non-finite value")
    n = a.size
    if math.isinf(tau) or n == 0:
        if n == 0 and tau == 0:
            raise ValueError("tau = 0 needs at least one duration")
        return GaussianDuration(float(mean), float(std))
    xbar = float(a.mean())
    scatter = float(((a - xbar) ** 2).sum())
    mu = (tau * mean + n * xbar) / (tau + n)
    var = (tau * std**2 + scatter + tau * n * (xbar - mean) ** 2 / (tau + n)) / (tau + n)
    return GaussianDuration(float(mu), float(math.sqrt(var)))


def map_adapt_duration(log_mean: float, log_std: float, frames, tau: float) -> GaussianDuration:
    """The spotter's log-normal duration of one class (``log_mean``, ``log_std`` of frames)
    adapted to the new worker's gesture lengths ``frames`` (>= 1 each)."""
    f = np.asarray(frames, dtype=np.float64).ravel()
    if f.size and not (np.isfinite(f).all() and (f >= 1).all()):
        raise ValueError("frames must be finite durations of at least 1 frame")
    return map_adapt_gaussian(log_mean, log_std, np.log(f), tau)


def adapt_classifier(clf: SequenceClassifier, X: Sequence, y, tau: float, *, n_iter: int = 1):
    """A copy of ``clf`` whose classes seen in ``(X, y)`` have MAP-adapted emissions.

    The scaler, codebook and transitions are kept; classes absent from ``y`` are untouched.
    """
    clf._fitted()
    labels = np.asarray(y)
    symbols = clf.quantize(X)
    known = clf.classes_.tolist()
    hmms = list(clf.hmms_)
    for label in np.unique(labels).tolist():
        if label not in known:
            raise ValueError(f"y has label {label!r}, not a class of the model ({known}); use add_class")
        c = known.index(label)
        seqs = [symbols[i] for i in np.flatnonzero(labels == label)]
        hmms[c] = map_adapt_emissions(hmms[c], seqs, tau, n_iter=n_iter)
    return SequenceClassifier.from_fitted(
        clf.get_params(),
        clf.classes_,
        clf.scaler_mean_,
        clf.scaler_scale_,
        clf.kmeans_.cluster_centers_,
        hmms,
    )


def matched_emission_pseudocount(clf: SequenceClassifier, symbols: Sequence) -> float:
    """The emission pseudocount that gives a class trained on ``symbols`` the existing classes'
    emission floor.

    A state's floor (the probability of a symbol it never saw) is ``c / (n + K c)`` for
    pseudocount ``c``, ``n`` frames in the state and ``K`` symbols, so with one pseudocount a
    class learned from fewer frames has a higher floor: it explains the frames no class saw
    better than the classes learned from more, and takes the new worker's unusual repetitions of
    them. The floor ``f`` is the median over the existing classes' states of their smallest
    emission; the new class, ``n`` its frames per state, gets ``c = f n / (1 - K f)``.
    """
    floors = np.concatenate([h.emissionprob.min(axis=1) for h in clf.hmms_])
    f = float(np.median(floors))
    k = clf.hmms_[0].n_symbols
    n = sum(len(s) for s in symbols) / clf.get_params()["n_states"]
    if not 0.0 < f * k < 1.0:
        return float(clf.get_params()["emission_pseudocount"])
    return f * n / (1.0 - k * f)


def add_class(clf: SequenceClassifier, X: Sequence, label, *, seed: int = 0) -> SequenceClassifier:
    """A copy of ``clf`` with one more class learned from its examples ``X``.

    The new class's HMM is trained with ``clf``'s hyper-parameters on the existing codebook
    (its frames are quantised by the existing scaler and centres), but for its emission
    pseudocount (:func:`matched_emission_pseudocount`); every existing class keeps its HMM, so
    its scores are unchanged.
    """
    clf._fitted()
    seqs = _check_sequences(X, clf.n_features_in_)
    classes = clf.classes_.tolist()
    if label in classes:
        raise ValueError(f"label {label!r} is already a class of the model ({classes})")
    if clf.classes_.dtype.kind == "U" and not isinstance(label, str):
        raise ValueError(f"the model's classes are strings; label must be one too, got {label!r}")
    if clf.classes_.dtype.kind in "iu" and not isinstance(label, int | np.integer):
        raise ValueError(f"the model's classes are integers; label must be one too, got {label!r}")
    p = clf.get_params()
    symbols = clf.quantize(seqs)
    res = fit_hmm(
        symbols,
        p["n_states"],
        p["n_clusters"],
        topology=p["topology"],
        n_restarts=p["n_restarts"],
        max_iter=p["max_iter"],
        tol=p["tol"],
        emission_pseudocount=matched_emission_pseudocount(clf, symbols),
        transition_pseudocount=p["transition_pseudocount"],
        seed=seed,
    )
    order = sorted(range(len(classes) + 1), key=lambda i: (classes + [label])[i])
    hmms = [(list(clf.hmms_) + [res.hmm])[i] for i in order]
    new_classes = np.array([(classes + [label])[i] for i in order])
    if new_classes.dtype.kind in "iu":
        new_classes = new_classes.astype(np.int64)
    return SequenceClassifier.from_fitted(
        p, new_classes, clf.scaler_mean_, clf.scaler_scale_, clf.kmeans_.cluster_centers_, hmms
    )
