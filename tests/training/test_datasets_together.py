"""One model trained on several datasets together (tools/train_offline.py --data A --data B --out M):
each dataset's workers are their own, the manifest names every dataset, one --data is as before."""

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from agent.errors import InputError
from agent.recognition.model_files import load_model
from agent.training import dataset, fitting, jackknife, model
from agent.training.configs import SPOTTING_CANDIDATES

ROOT = Path(__file__).resolve().parents[2]
QUICK = "workcell-7-quick"
TWIN = "workcell-7-quick-twin"


@pytest.fixture(scope="module")
def twin(quick_dataset, tmp_path_factory) -> Path:
    """Another dataset whose one worker is also "w1" (the quick dataset's w1 recording)."""
    out = tmp_path_factory.mktemp("data") / "wc-twin"
    out.mkdir()
    m = yaml.safe_load((quick_dataset / "dataset.yaml").read_text())
    m.update(
        dataset_id=TWIN, dataset_hash=hashlib.sha256(b"twin").hexdigest(), recordings=m["recordings"][:1]
    )
    (out / "dataset.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    (out / "w1.garec").symlink_to(quick_dataset / "w1.garec")
    return out


def test_each_datasets_w1_is_a_worker_of_its_own(quick_dataset, twin, cached):
    one = dataset.load_datasets(quick_dataset, jobs=1, progress=False)
    assert [s.worker_id for s in one] == ["w1", "w2"]
    both = dataset.load_datasets([quick_dataset, twin], jobs=1, progress=False)
    assert [s.worker_id for s in both] == [f"{QUICK}/w1", f"{QUICK}/w2", f"{TWIN}/w1"]
    assert [s.path.parent for s in both] == [quick_dataset, quick_dataset, twin]
    assert np.array_equal(both[0].postures["right_hand_m"], both[2].postures["right_hand_m"], equal_nan=True)
    # every cache keyed by worker keeps them apart
    cache: dict = {}
    fitting._features(both, SPOTTING_CANDIDATES[0], cache)
    assert len(cache) == 3


def test_datasets_of_one_id_or_of_two_frame_rates_are_refused(quick_dataset, twin, cached, monkeypatch):
    with pytest.raises(
        InputError, match=rf"^{quick_dataset} and {quick_dataset} are both dataset '{QUICK}'$"
    ):
        dataset.load_datasets([quick_dataset, quick_dataset], jobs=1, progress=False)
    load = dataset.load_sessions

    def faster_twin(data_dir, *args, **kwargs):
        out = load(data_dir, *args, **kwargs)
        return [dataclasses.replace(s, fps=30.0) for s in out] if Path(data_dir) == twin else out

    monkeypatch.setattr(dataset, "load_sessions", faster_twin)
    with pytest.raises(InputError, match=r"^the datasets' frame rates differ \(15, 30 fps\)"):
        dataset.load_datasets([quick_dataset, twin], jobs=1, progress=False)


def test_a_pool_process_scores_the_same_workers_as_the_parent(quick_dataset, twin, cached, monkeypatch):
    monkeypatch.setattr(jackknife, "_PROCESS_SESSIONS", {})
    monkeypatch.setattr(jackknife, "_PROCESS_CACHE", {})
    sessions = dataset.load_datasets([quick_dataset, twin], jobs=1, progress=False)
    held_out = (f"{TWIN}/w1",)
    train = [s.worker_id for s in sessions if s.worker_id not in held_out]
    key, counts = jackknife.spotting_pair(((quick_dataset, twin), sessions[0].fingerprint, 0, 0, held_out))
    assert key == (0, 0, held_out)
    assert counts == fitting.spotting_counts(sessions, train, held_out, SPOTTING_CANDIDATES[0], 0, {})


def test_one_datasets_provenance_is_its_own(quick_dataset):
    assert model.data_provenance(quick_dataset) == (*dataset.dataset_identity(quick_dataset), {})
    assert model.data_provenance([quick_dataset]) == model.data_provenance(quick_dataset)


def test_the_model_of_two_datasets_trains_on_both_and_names_both(
    quick_dataset, twin, cached, tool, tmp_path, monkeypatch
):
    trained_on = []
    train_model = model.train_model

    def spy(sessions, *args, **kwargs):
        trained_on.extend(s.worker_id for s in sessions)
        return train_model(sessions, *args, **kwargs)

    monkeypatch.setattr(model, "train_model", spy)
    out = tmp_path / "union"
    # two processes: the spotting choice's folds reload the union in the pool's processes
    assert (
        tool.main(["--data", str(quick_dataset), "--data", str(twin), "--out", str(out), "--jobs", "2"]) == 0
    )
    assert trained_on == [f"{QUICK}/w1", f"{QUICK}/w2", f"{TWIN}/w1"]
    prov = load_model(out).provenance
    # the choice's folds decoded every worker of both: the quick dataset's 32 gestures, the twin's 16
    assert {r["n_true"] for r in prov.training_config["selection"]} == {48}
    ids = [dataset.dataset_identity(quick_dataset), dataset.dataset_identity(twin)]
    assert prov.dataset_id == f"{QUICK}+{TWIN}"
    assert prov.dataset_sha256 == hashlib.sha256(json.dumps([list(i) for i in ids]).encode()).hexdigest()
    assert prov.training_config["datasets"] == [
        {"dataset_id": name, "dataset_sha256": digest} for name, digest in ids
    ]


@pytest.mark.parametrize(
    "flags",
    [
        ["--jackknife"],
        ["--spotting-specs"],
        ["--adapt", "models/default"],
        ["--add-class", "G6", "--model", "m"],
    ],
)
def test_options_of_one_dataset_refuse_several(flags, quick_dataset, twin, tool, tmp_path, capsys):
    argv = ["--data", str(quick_dataset), "--data", str(twin), *flags, "--out", str(tmp_path / "x")]
    with pytest.raises(SystemExit) as e:
        tool.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2
    assert err[-1].endswith(f" error: {flags[0]} takes one --data, got 2: only --out trains on several")
    assert not (tmp_path / "x").exists()


def test_one_directory_twice_is_refused(quick_dataset, tool, tmp_path, capsys):
    with pytest.raises(SystemExit):
        tool.main(["--data", str(quick_dataset), "--data", str(quick_dataset), "--out", str(tmp_path / "x")])
    assert capsys.readouterr().err.strip().splitlines()[-1].endswith("--data: the same directory given twice")
