"""The paper's 10-D posture features and the morphology-normalised variant."""

import math

import numpy as np
import pytest

from agent.features import N_FEATURES, NormalisedFeatures, paper_features, paper_features_batch
from agent.records import Posture


def _posture(head, left, right, angle):
    return Posture(0.0, True, np.array(head, float), np.array(left, float), np.array(right, float), angle)


def test_paper_vector_layout():
    p = _posture([0, -0.3, 1.7], [-0.2, 0.1, 1.0], [0.25, 0.15, 1.05], 0.1)
    f = paper_features(p)
    assert f.shape == (N_FEATURES,) == (10,)
    np.testing.assert_array_equal(f, [0, -0.3, 1.7, -0.2, 0.1, 1.0, 0.25, 0.15, 1.05, 0.1])
    assert paper_features_batch([p, p]).shape == (2, 10)
    assert paper_features_batch([]).shape == (0, 10)


def test_missing_parts_stay_nan():
    p = _posture([0, -0.3, 1.7], [np.nan] * 3, [0.25, 0.15, 1.05], math.nan)
    f = paper_features(p)
    assert np.all(np.isnan(f[3:6])) and math.isnan(f[9]) and np.all(np.isfinite(f[6:9]))
    g = NormalisedFeatures()(p)
    assert np.all(np.isnan(g[3:9])) and np.all(np.isfinite(g[0:3]))


def test_normalised_features_ignore_where_the_worker_stands_and_his_size():
    rng = np.random.default_rng(0)
    base = []
    for _ in range(50):
        a = rng.uniform(-0.4, 0.4)
        head = np.array([0.0, -0.3, 1.75]) + rng.normal(0, 0.02, 3)
        base.append((head, head + rng.normal(0, 0.3, 3), head + rng.normal(0, 0.3, 3), a))

    def run(shift, scale, turn):
        nf = NormalisedFeatures()
        out = []
        c, s = math.cos(turn), math.sin(turn)
        rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        for head, left, right, a in base:
            h = head * scale
            h[:2] += shift
            # hands scaled about the head, rotated with the torso
            lh = h + rot @ ((left - head) * scale)
            rh = h + rot @ ((right - head) * scale)
            out.append(nf(_posture(h, lh, rh, a + turn)))
        return np.array(out)

    ref = run(np.zeros(2), 1.0, 0.0)
    other = run(np.array([0.15, -0.1]), 0.9, 0.0)
    np.testing.assert_allclose(other[:, :9], ref[:, :9], atol=1e-9)
    turned = run(np.zeros(2), 1.0, 0.3)
    np.testing.assert_allclose(turned[:, 3:9], ref[:, 3:9], atol=1e-9)
    np.testing.assert_allclose(turned[:, 9], ref[:, 9] + 0.3, atol=1e-12)


def test_hands_in_the_torso_frame():
    nf = NormalisedFeatures()
    # worker turned 90 deg to his left: his right shoulder points to +y
    p = _posture([0, 0, 1.75], [0, -0.2, 1.75], [0, 0.2, 1.75], math.pi / 2)
    f = nf(p)
    np.testing.assert_allclose(f[3:6], [-0.2, 0, 0], atol=1e-12)
    np.testing.assert_allclose(f[6:9], [0.2, 0, 0], atol=1e-12)


def test_measured_from_the_claws_a_taller_worker_at_the_same_places_has_the_same_hands():
    # two workers, 1.60 and 2.00 m, hands at the same places at the bench
    left, right = [-0.2, 0.3, 0.97], [0.2, 0.35, 1.02]
    claws = [[-0.34, 0.46, 1.12], [0.34, 0.46, 1.12]]
    short, tall = ([0, -0.2, h] for h in (1.60, 2.00))
    n_short, n_tall = NormalisedFeatures(), NormalisedFeatures()
    c_short, c_tall = NormalisedFeatures(claws_m=claws), NormalisedFeatures(claws_m=claws)
    for _ in range(5):
        fs = [f(_posture(h, left, right, 0.0)) for f, h in ((n_short, short), (n_tall, tall))]
        cs = [f(_posture(h, left, right, 0.0)) for f, h in ((c_short, short), (c_tall, tall))]
    # from the head and scaled, the tall worker's hands are lower: out of the short one's range
    assert fs[1][5] < fs[0][5] - 0.1 and fs[1][8] < fs[0][8] - 0.1
    for c in cs:
        np.testing.assert_allclose(c[3:6], [0.14, -0.16, -0.15], atol=1e-12)
        np.testing.assert_allclose(c[6:9], [-0.14, -0.11, -0.10], atol=1e-12)
    np.testing.assert_array_equal(cs[1][[0, 1, 2, 9]], fs[1][[0, 1, 2, 9]])


def test_bad_input():
    with pytest.raises(ValueError, match="posture"):
        paper_features(np.zeros(10))
    with pytest.raises(ValueError, match="window"):
        NormalisedFeatures(window=0)
    with pytest.raises(ValueError, match="claws_m"):
        NormalisedFeatures(claws_m=[[0, 0, float("nan")], [0, 0, 1]])
    with pytest.raises(ValueError, match="claws_m"):
        NormalisedFeatures(claws_m=[0, 0, 1])
    assert np.all(np.isnan(NormalisedFeatures()(_posture([np.nan] * 3, [0, 0, 1], [0, 0, 1], 0.0))))
