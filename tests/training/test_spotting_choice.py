"""The spotting configuration's choice per fold: on the mean over seeds, the simpler candidate
within the noise, never on the held-out worker."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from agent.training import dataset, fitting
from agent.training.configs import SPOTTING_CANDIDATES, SPOTTING_F1_TIE, SPOTTING_SELECTION_SEEDS
from agent.training.fitting import choose_spotting, spotting_complexity, spotting_seeds
from agent.training.jackknife import fold_spotting_choice

SIMPLE, RICH = sorted(SPOTTING_CANDIDATES, key=spotting_complexity)


def _result(spec, f1, spread=0.0):
    return {"spec": spec, "inner_event_f1": f1, "inner_event_f1_spread": spread}


def test_the_candidates_differ_in_size_and_each_is_scored_with_several_seeds():
    assert spotting_complexity(SIMPLE) < spotting_complexity(RICH)
    assert SPOTTING_SELECTION_SEEDS >= 3
    assert len(set(spotting_seeds(7))) == SPOTTING_SELECTION_SEEDS
    assert spotting_seeds(7) == spotting_seeds(7) != spotting_seeds(8)


def test_within_the_noise_the_simpler_candidate_is_chosen_whatever_the_order():
    lead = 0.9 * SPOTTING_F1_TIE
    for results in (
        [_result(SIMPLE, 0.950), _result(RICH, 0.950 + lead)],
        [_result(RICH, 0.950 + lead), _result(SIMPLE, 0.950)],
    ):
        assert results[choose_spotting(results)]["spec"] == SIMPLE


def test_a_lead_beyond_the_noise_chooses_the_richer_candidate():
    results = [_result(SIMPLE, 0.950, 0.002), _result(RICH, 0.950 + 2 * SPOTTING_F1_TIE, 0.002)]
    assert results[choose_spotting(results)]["spec"] == RICH


def test_a_lead_inside_the_seeds_spread_is_noise():
    lead = 2 * SPOTTING_F1_TIE
    for spreads in ((1.5 * lead, 0.0), (0.0, 1.5 * lead)):
        results = [_result(SIMPLE, 0.950, spreads[0]), _result(RICH, 0.950 + lead, spreads[1])]
        assert results[choose_spotting(results)]["spec"] == SIMPLE


def test_a_simpler_candidate_clearly_behind_is_not_chosen():
    results = [_result(SIMPLE, 0.90, 0.001), _result(RICH, 0.95, 0.001)]
    assert results[choose_spotting(results)]["spec"] == RICH


def _fake_sessions(seed):
    rng = np.random.default_rng(seed)
    return [
        SimpleNamespace(worker_id=f"w{k}", postures={"right_hand_m": rng.normal(size=(50, 3))})
        for k in range(1, 5)
    ]


def _scores_of_the_data(sessions, spec, seed, cache, n_groups=3):
    """An inner F1 that moves with every posture of every session it is given."""
    total = sum(float(np.sum(s.postures["right_hand_m"])) for s in sessions)
    f1 = 0.9 + 0.05 * np.sin(total + seed + spec["n_clusters"])
    return {"event_f1": f1, "n_true": 100, "n_events": 100, "n_matched": int(100 * f1)}


def test_the_fold_choice_is_the_same_whatever_the_held_out_worker_did(monkeypatch):
    monkeypatch.setattr(fitting, "spotting_scores", _scores_of_the_data)
    sessions = _fake_sessions(0)
    ref = fold_spotting_choice(sessions, "w4", 0)
    held_out = [SimpleNamespace(worker_id=s.worker_id, postures=dict(s.postures)) for s in sessions]
    held_out[3].postures["right_hand_m"] = held_out[3].postures["right_hand_m"] + 1.0
    assert fold_spotting_choice(held_out, "w4", 0) == ref
    # the same perturbation of a training worker changes the inner scores: the check can fail
    trained = [SimpleNamespace(worker_id=s.worker_id, postures=dict(s.postures)) for s in sessions]
    trained[0].postures["right_hand_m"] = trained[0].postures["right_hand_m"] + 1.0
    assert fold_spotting_choice(trained, "w4", 0)["inner"] != ref["inner"]


@pytest.fixture(scope="module")
def quick_sessions(quick_dataset, perception_cache):
    mp = pytest.MonkeyPatch()
    mp.setattr(dataset, "CACHE_DIR", perception_cache)
    yield dataset.load_sessions(quick_dataset, jobs=1, progress=False)
    mp.undo()


def _scrambled(session, seed):
    """The session with every posture and the gun's samples replaced by noise."""
    rng = np.random.default_rng(seed)
    postures = {
        k: (v + rng.normal(0.0, 0.05, v.shape) if np.issubdtype(v.dtype, np.floating) else v)
        for k, v in session.postures.items()
    }
    segments = session.segments.copy()
    segments[:, 1:] += 0.3
    return dataclasses.replace(session, postures=postures, segments=segments)


@pytest.mark.slow
def test_the_real_choice_is_deterministic_and_blind_to_the_held_out_worker(quick_sessions):
    held_out = quick_sessions[-1].worker_id
    ref = fold_spotting_choice(quick_sessions, held_out, 3)
    assert [r["seeds"] for r in ref["inner"]] == [spotting_seeds(3)] * len(SPOTTING_CANDIDATES)
    assert sum(r["chosen"] for r in ref["inner"]) == 1
    assert next(r["spec"] for r in ref["inner"] if r["chosen"]) == ref["spec"]
    perturbed = [*quick_sessions[:-1], _scrambled(quick_sessions[-1], 0)]
    assert fold_spotting_choice(perturbed, held_out, 3) == ref


def _counts_of_the_data(sessions, train_ids, held_out, spec, seed, cache):
    """Counts that move with every posture of the training workers and of the one decoded."""
    by_id = {s.worker_id: s for s in sessions}
    base = sum(float(np.sum(by_id[w].postures["right_hand_m"])) for w in train_ids)
    out = {}
    for w in held_out:
        x = base + float(np.sum(by_id[w].postures["right_hand_m"])) + seed + spec["n_clusters"]
        out[w] = (100, 100, int(90 + 9 * np.sin(x)))
    return out


def test_the_pairs_shared_by_two_folds_give_each_folds_own_choice(monkeypatch):
    """spotting_specs trains each inner model once for the two folds that share it: the same
    choices and scores as choosing fold by fold."""
    from agent.training import jackknife

    monkeypatch.setattr(fitting, "spotting_counts", _counts_of_the_data)
    sessions = _fake_sessions(1)
    workers = [s.worker_id for s in sessions]
    counts = {}
    for i, k, pair in jackknife.spotting_pair_tasks(workers, 5):
        train = [w for w in workers if w not in pair]
        counts[(i, k, pair)] = _counts_of_the_data(sessions, train, pair, SPOTTING_CANDIDATES[i], k, {})
    assert len(counts) == len(SPOTTING_CANDIDATES) * SPOTTING_SELECTION_SEEDS * 6
    shared = jackknife.folds_from_pairs(workers, 5, counts)
    assert shared == [fold_spotting_choice(sessions, w, 5) for w in workers]


def test_the_pair_log_resumes_only_the_same_pairs_of_the_same_data(monkeypatch, tmp_path):
    from agent.training import jackknife

    monkeypatch.setattr(dataset, "CACHE_DIR", tmp_path / "cache")
    quick_dataset = tmp_path / "data"
    quick_dataset.mkdir()
    (quick_dataset / "dataset.yaml").write_text("dataset_id: d\ndataset_hash: '0123'\nrecordings: []\n")
    tasks = jackknife.spotting_pair_tasks(["w1", "w2", "w3"], 0)
    log = jackknife.PairLog(quick_dataset, "f" * 16)
    assert log.read(tasks) == {}
    log.write(tasks[0], {"w1": (10, 9, 8), "w2": (11, 12, 10)})
    with log.path.open("a") as f:
        f.write('{"key": "cut sho')  # an interrupted write
    assert log.read(tasks) == {tasks[0]: {"w1": (10, 9, 8), "w2": (11, 12, 10)}}
    assert log.read(jackknife.spotting_pair_tasks(["w1", "w2", "w3"], 1)) == {}  # other seeds
    assert jackknife.PairLog(quick_dataset, "e" * 16).path != log.path  # other perception
    (quick_dataset / "dataset.yaml").write_text("dataset_id: d\ndataset_hash: '4567'\nrecordings: []\n")
    assert jackknife.PairLog(quick_dataset, "f" * 16).path != log.path  # other recordings


def test_the_folds_counts_give_select_for_spottings_choice(monkeypatch):
    """The full model's choice from one task per (candidate, seed, held-out worker), as the
    pool computes it: the same choice and record as select_for_spotting's serial folds."""
    from agent.training import jackknife

    monkeypatch.setattr(fitting, "spotting_counts", _counts_of_the_data)
    sessions = _fake_sessions(2)
    workers = [s.worker_id for s in sessions]
    tasks = jackknife.spotting_fold_tasks(workers, 4)
    assert len(set(tasks)) == len(tasks) == len(SPOTTING_CANDIDATES) * SPOTTING_SELECTION_SEEDS * 4
    counts = {}
    for i, k, held_out in tasks:
        train = [w for w in workers if w not in held_out]
        counts[(i, k, held_out)] = _counts_of_the_data(
            sessions, train, held_out, SPOTTING_CANDIDATES[i], k, {}
        )
    assert jackknife.choice_from_folds(workers, 4, counts) == fitting.select_for_spotting(sessions, 4, {})


@pytest.mark.slow
def test_the_spotting_choice_is_the_same_bit_for_bit_on_one_process_or_two(
    quick_dataset, quick_sessions, perception_cache, monkeypatch
):
    import json

    from agent.training.jackknife import parallel_select_for_spotting

    # the pool's processes find the cache through the environment if they start afresh
    monkeypatch.setenv("GESTURE_AGENT_CACHE", str(perception_cache))
    one = parallel_select_for_spotting(quick_dataset, quick_sessions, 0, {}, jobs=1)
    two = parallel_select_for_spotting(quick_dataset, quick_sessions, 0, {}, jobs=2)
    assert json.dumps(two) == json.dumps(one)
    assert one[1][0]["n_true"] > 0  # the folds decoded gestures
