"""numba forward filtering of a network of gesture HMMs and a null (filler) HMM (no I/O).

The network joins the per-class HMMs of a bank: inside model m the chain follows its own
transition matrix; each frame it leaves with probability ``exit_prob[m]`` and enters model m'
with weight ``entry[m, m']`` at m''s initial distribution. The forward variable is kept scaled
(sums to 1), so it is the filtered posterior over (model, state) and never underflows.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def network_step(startprobs, transmats, emissionprobs, exit_prob, entry, alpha, new_alpha, symbol, first):
    """Advance ``alpha`` (n_models, n_states) by one symbol into ``new_alpha``; returns log c_t.

    ``entry`` is (n_models, n_models), rows sum to 1. On the ``first`` frame the chain starts in
    any model with weight ``entry[0]`` (row 0 is used as the start distribution).
    """
    n_models, n_states = alpha.shape
    if first:
        for m in range(n_models):
            w = entry[0, m]
            for i in range(n_states):
                new_alpha[m, i] = w * startprobs[m, i]
    else:
        # mass leaving each model this frame
        enter = np.zeros(n_models)
        for m2 in range(n_models):
            mass = 0.0
            for j in range(n_states):
                mass += alpha[m2, j]
            x = mass * exit_prob[m2]
            for m in range(n_models):
                enter[m] += x * entry[m2, m]
        for m in range(n_models):
            stay = 1.0 - exit_prob[m]
            for i in range(n_states):
                acc = 0.0
                for j in range(n_states):
                    acc += alpha[m, j] * transmats[m, j, i]
                new_alpha[m, i] = stay * acc + enter[m] * startprobs[m, i]
    total = 0.0
    for m in range(n_models):
        for i in range(n_states):
            v = new_alpha[m, i] * emissionprobs[m, i, symbol]
            new_alpha[m, i] = v
            total += v
    if total <= 0.0:
        # every path impossible (cannot happen with floored emissions): restart uniformly
        for m in range(n_models):
            for i in range(n_states):
                new_alpha[m, i] = startprobs[m, i] / n_models
        return -np.inf
    inv = 1.0 / total
    for m in range(n_models):
        for i in range(n_states):
            new_alpha[m, i] *= inv
    return np.log(total)


@njit(cache=True)
def model_posterior(alpha, out):
    """Sum the (n_models, n_states) posterior over states into ``out`` (n_models,)."""
    n_models, n_states = alpha.shape
    for m in range(n_models):
        s = 0.0
        for i in range(n_states):
            s += alpha[m, i]
        out[m] = s
