"""A gesture added to a trained model (tools/train_offline.py --add-class): the other classes
untouched, the manifest grown and checked, the assembly and the interlock ignoring it."""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from agent.assembly import AssemblyMachine
from agent.recognition.model_files import (
    ModelFileError,
    ModelProvenance,
    check_model_dir,
    load_model,
    save_model,
)
from agent.recognition.model_manifest import _sha256_file
from agent.spotting.interface import belief_over_labels, prior_index
from agent.training import dataset
from agent.training.adapting import AdaptationError, add_gesture_model
from agent.training.configs import SPOTTING_CANDIDATES
from agent.training.fitting import train_model

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def base(quick_dataset, cached, tmp_path_factory) -> Path:
    """A five-class model of the quick dataset (no inspection in it)."""
    sessions = dataset.load_sessions(quick_dataset, jobs=1, progress=False)
    clf, extras = train_model(sessions, SPOTTING_CANDIDATES[0], 0)
    prov = ModelProvenance(
        *dataset.dataset_identity(quick_dataset), {"spec": SPOTTING_CANDIDATES[0]}, "test", "2026-01-01"
    )
    return save_model(tmp_path_factory.mktemp("base") / "m", clf, prov, extras=extras)


@pytest.fixture(scope="module")
def grown(base, inspection_dataset, cached, tmp_path_factory) -> Path:
    return add_gesture_model(base, inspection_dataset, tmp_path_factory.mktemp("grown") / "m", "G6", jobs=1)


def test_existing_classes_bit_identical(base, grown, inspection_dataset, cached):
    a, b = load_model(base), load_model(grown)
    ca, cb = a.classifier, b.classifier
    assert ca.classes_.tolist() == [0, 1, 2, 3, 4, 5] and cb.classes_.tolist() == [0, 1, 2, 3, 4, 5, 6]
    assert np.array_equal(ca.kmeans_.cluster_centers_, cb.kmeans_.cluster_centers_)
    assert np.array_equal(ca.scaler_mean_, cb.scaler_mean_) and np.array_equal(
        ca.scaler_scale_, cb.scaler_scale_
    )
    for i in range(6):
        for key in ("startprob", "transmat", "emissionprob"):
            assert np.array_equal(getattr(ca.hmms_[i], key), getattr(cb.hmms_[i], key)), (i, key)
    # the existing columns of the scores, bit for bit, on the inspection data's segments
    s = dataset.load_sessions(inspection_dataset, jobs=1, progress=False)[0]
    x = dataset.session_features(s, a.extras["features"]["name"])
    segs = [p[0] for p in dataset.gesture_segments(s, x, True)]
    assert np.array_equal(ca.log_likelihoods(segs), cb.log_likelihoods(segs)[:, :6])
    # what the spotters and the fusion read of the existing classes is as it was
    ea, eb = a.extras, b.extras
    assert ea["fusion"] == eb["fusion"] and ea["features"] == eb["features"]
    for key in ("mean_frames", "null_thresholds"):
        assert {k: v for k, v in eb["spotting"][key].items() if k != "6"} == ea["spotting"][key]
    sa, sb = ea["spotting"]["segmental"], eb["spotting"]["segmental"]
    assert sb["classes"] == [0, 1, 2, 3, 4, 5, 6, -1]
    keep = [0, 1, 2, 3, 4, 5, 7]
    for key in ("log_mean", "log_std", "min_frames", "max_frames", "last_state_stay"):
        assert [sb[key][i] for i in keep] == sa[key], key
    assert sb["null_hmm"] == sa["null_hmm"] and sb["hold_hmm"] == sa["hold_hmm"] and sb["gun"] == sa["gun"]
    tr = np.asarray(sb["transitions"])
    assert np.allclose(tr.sum(axis=1), 1.0) and tr[3, 6] > tr[1, 6]  # an inspection follows a join


def test_new_class_recognised_on_its_examples(grown, inspection_dataset, cached):
    m = load_model(grown)
    clf = m.classifier
    hits = n = 0
    for s in dataset.load_sessions(inspection_dataset, jobs=1, progress=False):
        x = dataset.session_features(s, m.extras["features"]["name"])
        segs = dataset.gesture_segments(s, x, False)
        ll = clf.log_likelihoods([p[0] for p in segs])[:, 1:]
        pred = np.argmax(ll, axis=1) + 1
        y = np.array([p[1] for p in segs])
        hits += int((pred[y == 6] == 6).sum())
        n += int((y == 6).sum())
    assert n == 4 and hits >= 3


def test_manifest_and_provenance(base, grown, inspection_dataset):
    man = yaml.safe_load((grown / "manifest.yaml").read_text())
    assert man["classes"] == [0, 1, 2, 3, 4, 5, 6]
    added = man["provenance"]["training_config"]["added_classes"]
    assert len(added) == 1 and added[0]["label"] == 6 and added[0]["name"] == "G6"
    assert added[0]["base_model_sha256"] == _sha256_file(base / "manifest.yaml")
    assert added[0]["data"] == list(dataset.dataset_identity(inspection_dataset))
    assert added[0]["n_examples"] == 4 and added[0]["workers"] == ["w1", "w2"]
    assert (
        man["provenance"]["dataset_id"]
        == yaml.safe_load((base / "manifest.yaml").read_text())["provenance"]["dataset_id"]
    )
    assert "7 classes [0, 1, 2, 3, 4, 5, 6]" in check_model_dir(grown)


@pytest.mark.parametrize("model", ["base", "grown"])
def test_tampered_model_refused(model, request, tmp_path):
    src = request.getfixturevalue(model)
    for what in ("arrays", "manifest"):
        copy = tmp_path / f"{what}"
        shutil.copytree(src, copy)
        if what == "arrays":
            raw = bytearray((copy / "arrays.npz").read_bytes())
            raw[len(raw) // 2] ^= 0xFF
            (copy / "arrays.npz").write_bytes(bytes(raw))
            needle = "arrays"
        else:
            m = yaml.safe_load((copy / "manifest.yaml").read_text())
            m["extras"]["spotting"]["segmental"]["classes"] = m["extras"]["spotting"]["segmental"]["classes"][
                :-2
            ] + [-1]
            (copy / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
            needle = "extras.spotting.segmental"
        with pytest.raises(ModelFileError) as info:
            load_model(copy)
        msg = str(info.value)
        assert "\n" not in msg and needle in msg, msg


def test_classes_out_of_range_refused(grown, tmp_path):
    copy = tmp_path / "m"
    shutil.copytree(grown, copy)
    m = yaml.safe_load((copy / "manifest.yaml").read_text())
    m["classes"] = [0, 1, 2, 3, 4, 5, 9]
    (copy / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    with pytest.raises(ModelFileError, match="classes"):
        load_model(copy)


def test_cli_add_class_and_its_refusals(base, grown, inspection_dataset, quick_dataset, cached, tmp_path):
    def run(*args):
        return subprocess.run(
            [sys.executable, "tools/train_offline.py", *map(str, args), "--jobs", "1"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=900,
            env={**__import__("os").environ, "GESTURE_AGENT_CACHE": str(dataset.CACHE_DIR)},
        )

    for name, data, needle in (
        ("G3", inspection_dataset, "G1..G5 are the assembly's"),
        ("G9", inspection_dataset, "label 6..8"),
        ("inspection", inspection_dataset, "a gesture is named G6..G8"),
        ("G6", quick_dataset, "0 labelled G6 example(s)"),
    ):
        r = run("--add-class", name, "--model", base, "--data", data, "--out", tmp_path / name)
        assert r.returncode == 1, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], r.stderr
        assert not (tmp_path / name).exists()
    r = run("--add-class", "G6", "--model", grown, "--data", inspection_dataset, "--out", tmp_path / "again")
    assert r.returncode == 1 and "G6 is already a class of the model" in r.stderr


def test_add_class_error_is_input_error():
    from agent.errors import InputError

    assert issubclass(AdaptationError, InputError)


def test_assembly_ignores_the_added_gesture():
    cycle = [
        (1, 1.0),
        (2, 3.0),
        (3, 5.0),
        (6, 7.0),
        (4, 9.0),
        (2, 11.0),
        (3, 13.0),
        (6, 14.0),
        (4, 15.0),
        (5, 17.0),
    ]
    with_six, without = AssemblyMachine(reload_s=2.5), AssemblyMachine(reload_s=2.5)
    ev6, ev = [], []
    for label, t in cycle:
        before = (with_six.state, with_six.expected_next())
        ev6 += with_six.on_gesture(label, t, t - 0.5)
        if label == 6:
            assert (with_six.state, with_six.expected_next()) == before
            ev += without.on_gesture(0, t, t - 0.5)
        else:
            ev += without.on_gesture(label, t, t - 0.5)
    kinds = [e.kind for e in ev6]
    assert kinds == [e.kind for e in ev] and "anomaly" not in kinds and kinds.count("cycle_complete") == 1
    with pytest.raises(ValueError, match="label: must be an integer label 0..8"):
        AssemblyMachine(reload_s=2.5).on_gesture(9, 1.0)


def test_take_belief_never_names_the_added_gesture():
    # all of the spotter's belief on G6: the take hypothesis the interlock gets has no confidence
    classes = [0, 1, 2, 3, 4, 5, 6, -1]
    post = np.zeros(8)
    post[6] = 1.0
    belief = belief_over_labels(np.where(np.array(classes) == -1, 0, classes), post)
    assert belief.shape == (6,) and belief[0] == 1.0 and belief[1] == belief[2] == 0.0
    assert prior_index(classes).tolist() == [0, 1, 2, 3, 4, 5, 0, -1]


def test_agent_with_six_classes_opens_only_on_true_takes(grown, cfg_default):
    """The grown model in the running agent over a session with inspections: it runs, and every
    claw open has the hand at that claw by the scene's own geometry, none during an inspection."""
    from agent.board.link import BoardLink
    from agent.board.virtual_board import VirtualBoard
    from agent.online.demo import SimClock
    from agent.online.runtime import CellAgent
    from agent.sim import VirtualCell, workcell7

    cell = VirtualCell(cfg_default, workcell7().workers()[0], n_cycles=1, seed=23, inspection_share=1.0)
    assert any(s.label == 6 for s in cell.segments)
    clock = SimClock()
    vb = VirtualBoard(clock=clock)
    agent = CellAgent(cfg_default, load_model(grown), BoardLink(vb.serial(), cfg_default.board, clock=clock))
    truth_at = {}
    for k in range(cell.n_frames):
        it = cell.item(k)
        clock.t = it.frame.t
        truth_at[it.frame.t] = it.truth
        if len(it.imu):
            vb.feed_imu(it.imu.accel_mps2, it.imu.gyro_rps)
        agent.process(it)
    agent.finish(clock.t)
    assert agent.counters["frames"] == cell.n_frames
    for o in agent.claw_opens:
        tr = truth_at[o["t"]]
        assert tr.label != 6, o
        assert tr.hand_at_right_claw if o["claw"] == "right" else tr.hand_at_left_claw, o
    assert {g["label"] for g in agent.gestures} <= {1, 2, 3, 4, 5, 6}
