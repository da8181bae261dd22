"""scipy references for the fusion rules' fitted values (test-only)."""

import numpy as np
from scipy.optimize import minimize_scalar


def reference_depth_weight(pf, y, motion_log_lik) -> float:
    """The depth weight maximising the training conditional likelihood of labels ``y`` (1..5)
    given per-frame depth log-likelihoods ``pf`` (n, 5) and the gun's log-likelihoods (n, 5)."""

    def nll(wt):
        z = wt * pf + motion_log_lik
        zmax = z.max(1, keepdims=True)
        return -np.sum(z[np.arange(y.size), y - 1] - (zmax[:, 0] + np.log(np.exp(z - zmax).sum(1))))

    return float(minimize_scalar(nll, bounds=(0.0, 100.0), method="bounded", options={"xatol": 1e-10}).x)
