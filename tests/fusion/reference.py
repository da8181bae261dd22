"""Shared by the fusion rules' tests: hand-made likelihoods, scipy references."""

import numpy as np
from scipy.optimize import minimize_scalar

from agent.fusion import GunMotion

U, S, M = GunMotion.UNKNOWN, GunMotion.STILL, GunMotion.MOVING


def ll(**kw):
    """A (5,) per-frame log-likelihood vector, -6 everywhere except the named gestures."""
    v = np.full(5, -6.0)
    for name, x in kw.items():
        v[int(name[1]) - 1] = x
    return v


def reference_depth_weight(pf, y, motion_log_lik) -> float:
    """The depth weight maximising the training conditional likelihood of labels ``y`` (1..5)
    given per-frame depth log-likelihoods ``pf`` (n, 5) and the gun's log-likelihoods (n, 5)."""

    def nll(wt):
        z = wt * pf + motion_log_lik
        zmax = z.max(1, keepdims=True)
        return -np.sum(z[np.arange(y.size), y - 1] - (zmax[:, 0] + np.log(np.exp(z - zmax).sum(1))))

    return float(minimize_scalar(nll, bounds=(0.0, 100.0), method="bounded", options={"xatol": 1e-10}).x)
