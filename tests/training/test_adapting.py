"""Per-worker adaptation of a trained model (tools/train_offline.py --adapt)."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from agent.recognition.model_files import ModelProvenance, check_model_dir, load_model, save_model
from agent.recognition.model_manifest import _sha256_file
from agent.training import dataset
from agent.training.adapting import AdaptationError, adapt_model, adaptation_segments, cycle_cut, cycle_ends
from agent.training.configs import SPOTTING_CANDIDATES
from agent.training.fitting import train_model

ROOT = Path(__file__).resolve().parents[2]


def _subset(data: Path, out: Path, workers) -> Path:
    m = yaml.safe_load((data / "dataset.yaml").read_text())
    m["recordings"] = [r for r in m["recordings"] if r["worker_id"] in workers]
    out.mkdir(parents=True)
    for r in m["recordings"]:
        (out / r["file"]).symlink_to(data / r["file"])
    (out / "dataset.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    return out


@pytest.fixture(scope="module")
def base(quick_dataset, cached, tmp_path_factory) -> Path:
    w1 = _subset(quick_dataset, tmp_path_factory.mktemp("w1") / "d", {"w1"})
    sessions = dataset.load_sessions(w1, jobs=1, progress=False)
    clf, extras = train_model(sessions, SPOTTING_CANDIDATES[0], 0)
    prov = ModelProvenance(
        *dataset.dataset_identity(w1), {"spec": SPOTTING_CANDIDATES[0]}, "test", "2026-01-01"
    )
    return save_model(tmp_path_factory.mktemp("base") / "m", clf, prov, extras=extras)


@pytest.fixture(scope="module")
def w2(quick_dataset, tmp_path_factory) -> Path:
    return _subset(quick_dataset, tmp_path_factory.mktemp("w2") / "d", {"w2"})


def test_cycles_end_with_boxing(quick_dataset, cached):
    s = dataset.load_sessions(quick_dataset, jobs=1, progress=False)[0]
    ends = cycle_ends(s.segments)
    assert len(ends) == 2 and cycle_cut(s, 0) == s.t[0] and cycle_cut(s, 1) == ends[0]
    with pytest.raises(AdaptationError, match="3 cycles asked for adaptation, the session has 2"):
        cycle_cut(s, 3)


def test_adapting_keeps_the_codebook_moves_the_emissions_and_records_provenance(base, w2, cached, tmp_path):
    out = adapt_model(base, w2, tmp_path / "w2", n_cycles=1, tau=20.0, jobs=1)
    check_model_dir(out)  # loads and validates, or raises
    za, zb = (np.load(Path(d) / "arrays.npz", allow_pickle=False) for d in (base, out))
    for k in ("scaler_mean", "scaler_scale", "cluster_centers", "startprob", "transmat"):
        assert np.array_equal(za[k], zb[k]), k
    assert not np.array_equal(za["emissionprob"], zb["emissionprob"])
    m = yaml.safe_load((out / "manifest.yaml").read_text())
    ad = m["provenance"]["training_config"]["adaptation"]
    assert ad["base_model_sha256"] == _sha256_file(base / "manifest.yaml")
    assert ad["worker"] == "w2" and ad["recordings"] == [{"file": "w2.garec", "cycles": 1}]
    assert ad["tau"] == 20.0 and ad["data"] == list(dataset.dataset_identity(w2))
    # the adapted durations moved towards w2's
    seg_a = load_model(base).extras["spotting"]["segmental"]
    seg_b = load_model(out).extras["spotting"]["segmental"]
    assert seg_a["log_mean"] != seg_b["log_mean"]
    # ... and so did its hand-speed model and the stream's pause filler, its transitions kept
    assert seg_a["motion"]["log_ratio"] != seg_b["motion"]["log_ratio"]
    assert seg_a["null_hmm"]["emissionprob"] != seg_b["null_hmm"]["emissionprob"]
    assert seg_a["null_hmm"]["transmat"] == seg_b["null_hmm"]["transmat"]


def test_adapting_on_one_cycle_fits_the_workers_next_cycle_better(base, w2, cached, tmp_path):
    out = adapt_model(base, w2, tmp_path / "w2", n_cycles=1, tau=20.0, jobs=1)
    s = dataset.load_sessions(w2, jobs=1, progress=False)[0]
    name = load_model(base).extras["features"]["name"]
    x = dataset.session_features(s, name)
    later = [p for p in dataset.gesture_segments(s, x, False) if p[2] >= cycle_cut(s, 1)]
    assert later and not [p for p in adaptation_segments(s, x, cycle_cut(s, 1)) if p[2] >= cycle_cut(s, 1)]

    def own(model_dir):
        clf = load_model(model_dir).classifier
        ll = clf.log_likelihoods([p[0] for p in later])
        cols = [int(np.flatnonzero(clf.classes_ == p[1])[0]) for p in later]
        return ll[np.arange(len(later)), cols].sum()

    assert own(out) > own(base)


def test_adapt_refuses_a_dataset_of_two_workers_with_one_line(
    base, quick_dataset, cached, tool, tmp_path, capsys
):
    rc = tool.main(
        ["--adapt", str(base), "--data", str(quick_dataset), "--out", str(tmp_path / "x"), "--jobs", "1"]
    )
    err = capsys.readouterr().err.strip()
    assert rc == 1 and err.count("\n") == 0
    assert "adaptation is to one worker, the dataset has w1, w2" in err
    assert not (tmp_path / "x").exists()
    shutil.rmtree(tmp_path, ignore_errors=True)


def _motion_session(pause_state: int, seed: int):
    """A session of 3-s gestures (class 3, fast) with 2-s pauses whose hands are in
    ``pause_state`` (0 still, 1 slow), a few frames of each pause in the other state."""
    rng = np.random.default_rng(seed)
    t = np.arange(900) / 15.0
    st = np.full(t.size, pause_state)
    segs = []
    for a in np.arange(2.0, 55.0, 5.0):
        segs.append((3, a, a + 3.0))
        st[int(round(a * 15)) : int(round((a + 3.0) * 15)) + 1] = 2
    st[rng.choice(t.size, 60, replace=False)] = 1 - pause_state if pause_state < 2 else 0
    return np.array(segs), t, st


def _base_motion_section():
    from agent.spotting.fitting import fit_motion_model

    mm = fit_motion_model(
        [_motion_session(0, 0)], [0, 3], 5, (0.03, 0.1), (0.2, 0.2), delay=0, per_hand=False
    )
    return {"classes": [0, 3], "motion": mm.to_manifest()}


def test_adapting_the_hand_speed_model_learns_a_worker_who_fidgets_in_pauses():
    from agent.training.adapting import adapt_motion

    seg = _base_motion_section()
    lr0 = np.array(seg["motion"]["log_ratio"])  # classes 0, 3 x lead, middle, tail x bins
    assert lr0[0, 1, 1] < 0  # the base workers rest in pauses
    worker = [_motion_session(1, 1)]  # this one's hands move slowly in every pause
    weak, strong = (np.array(adapt_motion(seg, worker, tau)["motion"]["log_ratio"]) for tau in (1.0, 1e4))
    # the pause's slow state is now likely for this worker, the more so the weaker the prior
    assert weak[0, 1, 1] > 0.5 > lr0[0, 1, 1] and weak[0, 1, 1] > strong[0, 1, 1]
    # the gestures still move: fast stays the gesture's state, not the pause's
    assert weak[1, 1, 2] > 0.5 and weak[0, 1, 2] < -1.0
    # an infinite prior weight, or nothing to count, keeps the model
    assert adapt_motion(seg, worker, float("inf")) is seg and adapt_motion(seg, [], 1.0) is seg
    assert seg["motion"]["log_ratio"] == lr0.tolist()  # the input is not modified


def test_adapting_the_hand_speed_model_on_the_base_workers_own_data_keeps_it():
    """A worker like the base ones (the same session): the adapted ratios stay near the base's."""
    from agent.training.adapting import adapt_motion

    seg = _base_motion_section()
    lr0 = np.array(seg["motion"]["log_ratio"])
    same = np.array(adapt_motion(seg, [_motion_session(0, 0)], 1.0)["motion"]["log_ratio"])
    # (within the base fit's add-one smoothing, which a near-ML update at tau = 1 drops)
    assert np.allclose(same, lr0, atol=0.2)
    with pytest.raises(ValueError, match="tau"):
        adapt_motion(seg, [_motion_session(0, 0)], -1.0)


class _Codebook:
    """Pieces whose features are their symbols already (one column)."""

    class bank_:
        n_symbols = 4

    @staticmethod
    def quantize(xs):
        return [np.asarray(x[:, 0], np.int64) for x in xs]


def _filler_section():
    from agent.recognition.hmm import DiscreteHMM
    from agent.spotting.models import null_hmm_to_manifest

    flat = DiscreteHMM(np.array([0.5, 0.5]), np.array([[0.9, 0.1], [0.2, 0.8]]), np.full((2, 4), 0.25))
    return {"null_hmm": null_hmm_to_manifest(flat), "hold_hmm": null_hmm_to_manifest(flat)}


def test_adapting_the_fillers_learns_the_workers_pauses_apart_after_a_take():
    from agent.training.adapting import adapt_fillers

    def piece(symbol, label, a, b):
        return (np.full((12, 1), float(symbol)), label, a, b)

    # a take (G1), the worker's hold (symbol 2), a join, a rest (symbol 3), a screwing
    pieces = [piece(0, 1, 0.0, 2.0), piece(2, 0, 2.0, 3.0), piece(1, 3, 3.0, 5.0), piece(3, 0, 5.0, 6.0)]
    pieces.append(piece(1, 4, 6.0, 9.0))
    seg = _filler_section()
    out = adapt_fillers(seg, _Codebook, pieces, tau=10.0)
    hold, null = (np.array(out[k]["emissionprob"]) for k in ("hold_hmm", "null_hmm"))
    assert np.all(hold[:, 2] > 0.4) and np.all(hold[:, 3] < 0.25)
    assert np.all(null[:, 3] > 0.4) and np.all(null[:, 2] < 0.25)
    for k in ("hold_hmm", "null_hmm"):
        assert out[k]["transmat"] == seg[k]["transmat"] and out[k]["startprob"] == seg[k]["startprob"]
    assert seg == _filler_section()  # the base model's section is not touched
    # no prior weight left, or no pause seen: nothing moves
    assert adapt_fillers(seg, _Codebook, pieces, tau=float("inf")) == seg
    assert adapt_fillers(seg, _Codebook, [p for p in pieces if p[1] > 0], tau=10.0) == seg
    # a stronger prior moves less
    held = np.array(adapt_fillers(seg, _Codebook, pieces, tau=100.0)["hold_hmm"]["emissionprob"])
    assert np.all(held[:, 2] > 0.25) and np.all(held[:, 2] < hold[:, 2])


def _duration_section():
    from agent.spotting.models import NULL_HOLD

    # log-normal durations (frames at 10 fps): null ~10, take 20, join 30, hold ~5
    return {
        "classes": [0, 1, 3, NULL_HOLD],
        "log_mean": [float(np.log(10)), float(np.log(20)), float(np.log(30)), float(np.log(5))],
        "log_std": [0.3, 0.1, 0.2, 0.3],
        "min_frames": [2, 10, 15, 1],
        "max_frames": [30, 40, 60, 12],
    }


def test_adapting_the_durations_learns_how_long_the_worker_holds_a_part_before_joining():
    from agent.spotting.models import NULL_HOLD
    from agent.training.adapting import adapt_segmental

    def piece(label, a, b):
        return (np.zeros((3, 1)), label, a, b)

    # two cycles of a take, a hold of 2.5 s (25 frames, five times the base's), a join, a rest
    pieces = []
    for t in (0.0, 10.0):
        pieces += [piece(0, t, t + 1.0), piece(1, t + 1.0, t + 3.0), piece(0, t + 3.0, t + 5.5)]
        pieces += [piece(3, t + 5.5, t + 8.5), piece(0, t + 8.5, t + 10.0)]
    seg = _duration_section()
    out = adapt_segmental(seg, pieces, 10.0, tau=1.0)
    mean = dict(zip(out["classes"], np.exp(out["log_mean"])))
    hi = dict(zip(out["classes"], out["max_frames"]))
    # the prior worth one hold of 5 frames, two of 25 seen: their geometric mean, weighted
    assert mean[NULL_HOLD] == pytest.approx((5 * 25 * 25) ** (1 / 3)) and hi[NULL_HOLD] >= 25
    assert abs(mean[1] - 20) < 0.5 and abs(mean[3] - 30) < 0.5  # gestures as long as the base's
    # the rests (1.0 s from the session's start, 2.5 s between cycles, 1.5 s at the end)
    assert mean[0] == pytest.approx((10 * 10 * 25 * 15) ** (1 / 4))
    assert seg == _duration_section()  # the base model's section is not touched
    same = adapt_segmental(seg, pieces, 10.0, tau=float("inf"))
    assert same["log_mean"] == seg["log_mean"] and same["log_std"] == seg["log_std"]
    # no take before a gap: no hold to learn from, the hold's law is kept
    no_take = [p for p in pieces if p[1] != 1]
    kept = adapt_segmental(seg, no_take, 10.0, tau=1.0)
    assert kept["log_mean"][3] == seg["log_mean"][3] and kept["log_mean"][0] != seg["log_mean"][0]


def test_bench_adapt_bundled_scores_a_model_on_people_it_never_saw(base, w2, cached, tmp_path, monkeypatch):
    import json

    monkeypatch.syspath_prepend(str(ROOT / "tools"))
    import bench_adapt_bundled

    out = tmp_path / "adaptation.json"
    out.write_text(json.dumps({"event_f1_unadapted": 0.5}))
    args = ["--data", str(w2), "--model", str(base), "--cycles", "1", "--no-markdown", "--out", str(out)]
    assert bench_adapt_bundled.main(args) == 0
    doc = json.loads(out.read_text())
    assert doc["event_f1_unadapted"] == 0.5
    r = doc["bundled_adapted"][dataset.dataset_identity(w2)[0]]
    session = dataset.load_sessions(w2, jobs=1, progress=False)[0]
    later = [g for g, a, _ in session.segments if g != 0 and a >= cycle_cut(session, 1)]
    assert r["workers"] == ["w2"] and r["n_scored"] == len(later) == 8
    w = r["per_worker"][0]
    for k, name in (("0", "unadapted"), ("1", "adapted_1_cycles")):
        assert w[k]["n"] == w[k]["n_true"] == len(later)
        assert r[f"accuracy_{name}"] == w[k]["correct"] / len(later)
        assert 0 <= w[k]["n_matched"] <= min(w[k]["n_events"], len(later))
