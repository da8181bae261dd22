"""agent.feature_stream: the one computation of features, at training and on the cell PC."""

from __future__ import annotations

import numpy as np
import pytest

from agent.feature_stream import (
    FEATURE_SETS,
    FeatureStream,
    check_feature_set,
    features_from_postures,
    n_features,
    posture_arrays,
    postures_from_arrays,
)
from agent.records import Posture


def _postures(n: int, seed: int, p_missing: float = 0.2) -> list[Posture]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        parts = rng.normal(0, 0.3, (3, 3)) + [0.0, 0.2, 1.4]
        found = rng.random(3) >= p_missing
        parts[~found] = np.nan
        angle = float(rng.normal(0, 0.2)) if rng.random() >= p_missing else float("nan")
        out.append(
            Posture(
                i / 15.0,
                True,
                parts[0],
                parts[1],
                parts[2],
                angle,
                bool(found[0]),
                bool(found[1]),
                bool(found[2]),
            )
        )
    return out


def _reference(postures, fps: float, k: int, velocity: bool) -> list:
    """Plain numpy: hold each part's last value; velocity over the last k frames that had a vector."""
    last = np.full(10, np.nan)
    hist = []
    out = []
    for p in postures:
        f = np.concatenate([p.head_m, p.left_hand_m, p.right_hand_m, [p.torso_angle_rad]])
        last = np.where(np.isfinite(f), f, last)
        if not np.all(np.isfinite(last)):
            out.append(None)
            continue
        x = last.copy()
        if not velocity:
            out.append(x)
            continue
        hist = (hist + [x])[-(k + 1) :]
        steps = max(len(hist) - 1, 1)
        out.append(np.concatenate([x, (x - hist[0]) * fps / steps]))
    return out


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("velocity", [False, True])
def test_the_stream_is_the_reference_computation(seed, velocity):
    ps = _postures(200, seed)
    fs = FeatureStream("paper+velocity" if velocity else "paper", fps=15.0, velocity_frames=2)
    got = [fs.push(p) for p in ps]
    ref = _reference(ps, 15.0, 2, velocity)
    assert [g is None for g in got] == [r is None for r in ref]
    for g, r in zip(got, ref):
        if r is not None:
            np.testing.assert_array_equal(g, r)


def test_no_vector_until_every_part_was_seen():
    ps = _postures(10, 1, p_missing=0.0)
    blind = Posture(0.0, False, np.full(3, np.nan), np.full(3, np.nan), np.full(3, np.nan), float("nan"))
    fs = FeatureStream("paper")
    assert fs.push(blind) is None
    assert fs.push(ps[0]) is not None
    fs.reset()
    assert fs.push(blind) is None


def test_the_batch_helper_equals_pushing_one_by_one():
    ps = _postures(120, 7)
    claws = ((-0.34, 0.46, 1.12), (0.34, 0.46, 1.12))
    for name in FEATURE_SETS:
        batch = features_from_postures(ps, name, 15.0, claws_m=claws)
        fs = FeatureStream(name, 15.0, claws_m=claws)
        assert batch.shape == (len(ps), n_features(name))
        for row, p in zip(batch, ps):
            x = fs.push(p)
            if x is None:
                assert np.all(np.isnan(row))
            else:
                np.testing.assert_array_equal(row, x)


def test_postures_round_trip_through_plain_arrays():
    ps = _postures(30, 3)
    back = postures_from_arrays(posture_arrays(ps))
    for a, b in zip(ps, back):
        assert a.t == b.t and a.present == b.present
        for key in ("head_m", "left_hand_m", "right_hand_m"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        assert (a.head_found, a.left_found, a.right_found, a.hands_merged) == (
            b.head_found,
            b.left_found,
            b.right_found,
            b.hands_merged,
        )


def test_an_unknown_feature_set_is_refused():
    with pytest.raises(ValueError, match="feature set must be one of"):
        check_feature_set("velocity")
    assert n_features("normalised") == 10 and n_features("normalised+velocity") == 20


def test_the_claws_sets_need_the_claws_and_measure_each_hand_from_its_own():
    ps = _postures(60, 5, p_missing=0.0)
    with pytest.raises(ValueError, match="claws_m"):
        FeatureStream("claws+velocity")
    claws = np.array([[-0.34, 0.46, 1.12], [0.34, 0.46, 1.12]])
    norm = features_from_postures(ps, "normalised", 15.0)
    got = features_from_postures(ps, "claws", 15.0, claws_m=claws)
    moved = features_from_postures(ps, "claws", 15.0, claws_m=claws + [0.05, -0.1, 0.2])
    left = np.array([p.left_hand_m for p in ps])
    right = np.array([p.right_hand_m for p in ps])
    np.testing.assert_allclose(got[:, 3:6], left - claws[0], atol=1e-12)
    np.testing.assert_allclose(got[:, 6:9], right - claws[1], atol=1e-12)
    np.testing.assert_allclose(moved[:, 3:9], got[:, 3:9] - np.tile([0.05, -0.1, 0.2], 2), atol=1e-12)
    # the head and the torso angle are the normalised set's
    np.testing.assert_array_equal(got[:, [0, 1, 2, 9]], norm[:, [0, 1, 2, 9]])
    assert n_features("claws") == 10 and n_features("claws+velocity") == 20
