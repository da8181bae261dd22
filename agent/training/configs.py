"""The configurations training chooses among, and the constants of what it learns.

``PAPER`` is the seed paper's (K = 15, 4 states, raw 10-D features); ``best`` is chosen among
``CANDIDATES`` by leave-one-worker-out cross-validation *inside* the training workers only."""

from __future__ import annotations

PAPER = {"feature_set": "paper", "n_clusters": 15, "n_states": 4, "topology": "ergodic", "standardize": False}
CANDIDATES = [
    {"feature_set": "paper", "n_clusters": 30, "n_states": 6, "topology": "ergodic", "standardize": True},
    {
        "feature_set": "normalised",
        "n_clusters": 30,
        "n_states": 6,
        "topology": "ergodic",
        "standardize": True,
    },
    {
        "feature_set": "normalised+velocity",
        "n_clusters": 40,
        "n_states": 6,
        "topology": "left-right",
        "standardize": True,
    },
    {
        "feature_set": "paper+velocity",
        "n_clusters": 40,
        "n_states": 6,
        "topology": "left-right",
        "standardize": True,
    },
    {
        "feature_set": "normalised",
        "n_clusters": 45,
        "n_states": 8,
        "topology": "left-right",
        "standardize": True,
    },
    {
        "feature_set": "normalised+velocity",
        "n_clusters": 60,
        "n_states": 10,
        "topology": "left-right",
        "standardize": True,
    },
    {
        "feature_set": "claws+velocity",
        "n_clusters": 40,
        "n_states": 6,
        "topology": "left-right",
        "standardize": True,
    },
    {
        "feature_set": "claws+velocity",
        "n_clusters": 60,
        "n_states": 10,
        "topology": "left-right",
        "standardize": True,
    },
]
N_RESTARTS = 2
#: the configurations the online spotter is chosen among (:func:`select_for_spotting`), simplest
#: first: left-right chains (a segment's boundaries are where its chain begins and ends) on
#: the hands measured from the claws with velocity (a gesture starts and ends where the hands
#: start and stop moving; measured from the cell's fixtures the hands' positions hold across
#: statures: docs/decisions/features-claw-offsets.md), at two sizes
SPOTTING_CANDIDATES = [CANDIDATES[6], CANDIDATES[7]]
#: K-means/HMM seeds each spotting candidate is scored with; the choice is on their mean
SPOTTING_SELECTION_SEEDS = 3
#: inner event F1 differences below this (or below the candidates' own spread over the seeds)
#: are noise: about 4 events of the ~870 of six training workers
SPOTTING_F1_TIE = 0.005
NULL_QUANTILE = 0.01  # null rejection: keep a span if it scores above this quantile of its class
#: ... minus this many nats per frame. The cross-validated scores are of workers the model has
#: seen five others of; the fastest worker's box puts score 0.2-0.6 nats below the 0.5 margin's
#: floor. With the gun in the spotter, 7 folds: event F1 0.910 at 0.5, 0.915 at 1.5, 0.912 with
#: no rejection at all (only w7 changes)
NULL_MARGIN = 1.5
#: states of its ergodic filler model (4: event F1 -0.05, 10: -0.04 on two folds), or the gesture
#: HMMs' if fewer: the stream decodes every model padded to the gestures' states
SPOTTING_NULL_STATES = 6
GESTURES = (1, 2, 3, 4, 5)
#: an assembly cycle ends with boxing (its first gesture may be either take: swapped cycles)
CYCLE_LAST_GESTURE = 5
#: the Dirichlet prior's weight (in frames' worth of symbol counts per state) of per-worker
#: adaptation; tools/bench_adaptation.py chooses it per fold among ADAPTATION_TAUS on the
#: training workers; this is the value for a new worker's model
ADAPTATION_TAU = 50.0
ADAPTATION_TAUS = (10.0, 50.0, 200.0)
#: the duration prior's weight in gestures' worth of the base model's durations (chosen beside
#: tau among ADAPTATION_DURATION_TAUS the same way)
ADAPTATION_DURATION_TAU = 5.0
ADAPTATION_DURATION_TAUS = (1.0, 5.0, 25.0)


# the rule the trained model's agent uses, and the one the benchmark's headline figures report
# (decided here, not by picking the best test accuracy among the rules)
FUSION_USE = "graded_bayes"
