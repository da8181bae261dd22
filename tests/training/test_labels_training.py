"""Training reads a recording's labels file when dataset.yaml names one: same model as the truth."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from agent.errors import InputError
from agent.labels import LabelsError, segments_for
from agent.recording import RecordingReader
from agent.training import dataset
from agent.training.model import train_full
from agent.training.relabel import labelled_copy, same_model, strip_truth


@pytest.fixture(scope="module")
def labelled(quick_dataset, tmp_path_factory) -> Path:
    return labelled_copy(quick_dataset, tmp_path_factory.mktemp("labelled") / "wc-quick")


def test_the_copy_has_no_truth_and_the_same_frames_and_imu(quick_dataset, labelled):
    with RecordingReader(quick_dataset / "w1.garec") as a, RecordingReader(labelled / "w1.garec") as b:
        assert b.segments is None and a.segments is not None
        assert len(a) == len(b)
        for k in (0, len(a) // 2, len(a) - 1):
            assert np.array_equal(a[k].frame.depth_mm, b[k].frame.depth_mm)
            assert b[k].truth is None
        assert np.array_equal(a.imu.host_t, b.imu.host_t) and np.array_equal(
            a.imu.accel_mps2, b.imu.accel_mps2
        )
    with pytest.raises(LabelsError, match="no ground-truth segments and no labels file"):
        segments_for(labelled / "w1.garec")


def test_sessions_read_the_labels_files(quick_dataset, labelled, cached):
    truth = dataset.load_sessions(quick_dataset, jobs=1, progress=False)
    labels = dataset.load_sessions(labelled, jobs=1, progress=False)
    for a, b in zip(truth, labels):
        assert a.segments.shape[0] > 0 and a.segments.tobytes() == b.segments.tobytes()
        assert a.truth and not b.truth  # the copy's sessions really came without truth


def test_a_labels_file_that_moves_a_gesture_moves_the_training_segments(labelled, cached, tmp_path):
    import shutil

    copy = tmp_path / "moved"
    shutil.copytree(labelled, copy)
    path = copy / "labels" / "w1.labels.yaml"
    doc = yaml.safe_load(path.read_text())
    doc["segments"][0]["end"] = doc["segments"][0]["end"] - 0.25
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    s = dataset.load_sessions(copy, jobs=1, progress=False)[0]
    assert s.segments[0, 2] == pytest.approx(doc["segments"][0]["end"])


def test_a_recording_with_neither_truth_nor_labels_is_refused(labelled, cached, tmp_path):
    import shutil

    copy = tmp_path / "bare"
    shutil.copytree(labelled, copy)
    m = yaml.safe_load((copy / "dataset.yaml").read_text())
    del m["recordings"][1]["labels"]
    (copy / "dataset.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    with pytest.raises(InputError, match=r"w2\.garec: no ground-truth segments and no labels file") as e:
        dataset.load_sessions(copy, jobs=1, progress=False)
    assert "\n" not in str(e.value)


def test_strip_truth_keeps_a_recording_readable(quick_dataset, tmp_path):
    strip_truth(quick_dataset / "w2.garec", tmp_path / "w2.garec")
    with RecordingReader(tmp_path / "w2.garec") as rec:
        assert rec.segments is None and rec.meta["worker_id"] == "w2"


def test_training_on_labels_gives_the_truths_model_bit_for_bit(quick_dataset, labelled, cached, tmp_path):
    a = train_full(quick_dataset, tmp_path / "truth", "best", seed=0, jobs=1)
    b = train_full(labelled, tmp_path / "labels", "best", seed=0, jobs=1)
    assert same_model(a, b) == []
    # and the comparison is not blind: one emission probability one ulp off is another model
    import shutil

    c = tmp_path / "ulp"
    shutil.copytree(b, c)
    with np.load(c / "arrays.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    e = arrays["emissionprob"]
    e.flat[0] = np.nextafter(e.flat[0], 1.0)
    np.savez(c / "arrays.npz", **arrays)
    assert same_model(a, c) == ["array emissionprob"]
