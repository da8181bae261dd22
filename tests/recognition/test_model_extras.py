"""The manifest's ``extras`` schema: the bundled model round-trips through it, bad values are
refused with their key path, and any model directory ``check_model_dir`` accepts builds a
``CellAgent`` with every spotter and processes frames (a seeded mutation suite)."""

import copy
import dataclasses
import hashlib
import io
import time

import numpy as np
import pytest
import yaml

from agent import models_dir
from agent.config import load_config
from agent.fusion.motion import GunMotion
from agent.online import SPOTTERS
from agent.online.runtime import CellAgent
from agent.recognition.model_extras import Extras
from agent.recognition.model_files import ModelFileError, check_model_dir, load_model, validate_online_extras
from agent.sim import VirtualCell, workcell7

DEFAULT = models_dir() / "default"
DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
#: mutated model directories through check_model_dir, and mutated extras through its schema
N_FILE_MUTATIONS = 60
N_EXTRAS_MUTATIONS = 240


@pytest.fixture(scope="module")
def manifest():
    return yaml.safe_load((DEFAULT / "manifest.yaml").read_text())


@pytest.fixture(scope="module")
def arrays():
    with np.load(DEFAULT / "arrays.npz", allow_pickle=False) as npz:
        return {k: npz[k].copy() for k in npz.files}


@pytest.fixture(scope="module")
def model():
    return load_model(DEFAULT)


@pytest.fixture(scope="module")
def small_cfg():
    # a small camera: the agent's perception set-up costs with the pixel count, and these
    # tests exercise the model's tables, not perception
    cfg = load_config()
    return cfg.with_camera(cfg.camera.at_resolution(160, 120))


@pytest.fixture(scope="module")
def stream(small_cfg):
    """12 virtual-cell frames ending inside the worker's second take, with their postures."""
    from agent.perception import Perceiver

    cell = VirtualCell(small_cfg, workcell7().workers()[5], n_cycles=1, seed=41)
    perceiver = Perceiver(small_cfg)
    items = [cell.item(k) for k in range(60)]
    postures = [perceiver.process(it.frame) for it in items]
    return list(zip(items, postures))[48:60]


def _extras_of(model):
    clf = model.classifier
    return lambda extras: Extras.from_manifest(
        extras,
        clf.classes_.tolist(),
        n_features=clf.n_features_in_,
        n_symbols=clf.bank_.n_symbols,
        n_states=clf.bank_.n_states,
    )


def _write(path, manifest, arrays_bytes):
    path.mkdir(parents=True, exist_ok=True)
    (path / "arrays.npz").write_bytes(arrays_bytes)
    (path / "manifest.yaml").write_text(yaml.dump(manifest, Dumper=DUMPER, sort_keys=False), encoding="utf-8")


def _npz_bytes(arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _run(cfg, model, stream):
    """Every spotter over the frames, the stream's end, and the fusion rule on each verdict."""
    for spotter in SPOTTERS:
        agent = CellAgent(cfg, model, None, spotter=spotter)
        for item, posture in stream:
            report = agent.process(item, posture)
            assert report.dropped == ""
        agent.finish(stream[-1][0].frame.t + 0.5)
    ll = np.array([-3.0, -3.5, -4.0, -2.5, -5.0])
    for verdict in GunMotion:
        agent.fusion.apply(ll, verdict, ll * 30)
    return agent


# -- the bundled model ------------------------------------------------------------------------
def test_bundled_extras_round_trip_identically(model, manifest):
    ex = _extras_of(model)(manifest["extras"])
    back = ex.to_manifest()
    assert back == manifest["extras"]
    assert yaml.safe_dump(back, sort_keys=False) == yaml.safe_dump(manifest["extras"], sort_keys=False)
    assert ex.features.name == "normalised+velocity" and ex.features.fps == 15.0
    assert ex.fusion.use == "graded_bayes" and set(ex.fusion.rules) == {
        "paper",
        "paper_runner_up",
        "naive_bayes",
        "graded_bayes",
    }
    assert ex.spotting.segmental.commit_lag_frames == 15
    assert sorted(ex.spotting.mean_frames) == [0, 1, 2, 3, 4, 5]


def test_values_the_runtime_defaulted_keep_their_defaults(model, manifest, small_cfg, stream):
    from agent.spotting.interface import SpotterParams

    extras = copy.deepcopy(manifest["extras"])
    del (
        extras["features"]["fps"],
        extras["fusion"]["use"],
        extras["spotting"]["segmental"]["commit_lag_frames"],
    )
    del extras["spotting"]["null_thresholds"]["3"]
    ex = _extras_of(model)(extras)
    assert ex.features.fps is None and ex.fusion.use == "paper"
    assert ex.spotting.segmental.commit_lag_frames == 15
    assert ex.spotting.spotter_params() == SpotterParams()
    assert 3 not in ex.spotting.null_thresholds  # no threshold: class 3 is never rejected
    assert ex.to_manifest() == extras
    agent = _run(small_cfg, dataclasses.replace(model, extras=extras), stream)
    assert agent.fps == small_cfg.camera.fps and agent.fusion_kind == "paper"


# -- refusals, each with its key path -----------------------------------------------------------
def _set(d, path, value):
    for k in path[:-1]:
        d = d[k]
    if value is _DELETE:
        del d[path[-1]]
    else:
        d[path[-1]] = value


_DELETE = object()
SEG = ("spotting", "segmental")


@pytest.mark.parametrize(
    "path, value, needle",
    [
        (("spotting", "null_thresholds"), _DELETE, "extras.spotting.null_thresholds: missing"),
        (("spotting", "mean_frames", "3"), _DELETE, "extras.spotting.mean_frames: missing class 3"),
        (("spotting", "mean_frames", "9"), 20.0, "extras.spotting.mean_frames: unknown class 9"),
        (("spotting", "mean_frames", "2"), 0.5, "extras.spotting.mean_frames.2: is 0.5, must be >= 1.0"),
        (("spotting", "null_thresholds", "1"), float("nan"), "extras.spotting.null_thresholds.1: is NaN"),
        (
            ("spotting", "null_thresholds", "2"),
            0.5,
            "extras.spotting.null_thresholds.2: is 0.5, must be <= 0.0",
        ),
        (("spotting", "null_thresholds", "0"), -3.0, "extras.spotting.null_thresholds: unknown class 0"),
        (
            ("spotting", "params"),
            {"lag_frames": -1},
            "extras.spotting.params.lag_frames: is -1, must be within 0..100",
        ),
        (("spotting", "params"), {"bogus": 1}, "extras.spotting.params.bogus: unknown key"),
        (
            ("spotting", "params"),
            {"buffer_s": float("inf")},
            "extras.spotting.params.buffer_s: must be finite",
        ),
        (("features", "fps"), 0, "extras.features.fps: is 0.0, must be >= 1.0"),
        (("features", "fps"), "15", "extras.features.fps: must be a number, got '15'"),
        (
            ("features", "name"),
            "paper",
            "extras.features.name: 'paper' makes 10 features, the classifier takes 20",
        ),
        (("features", "name"), "depth", "extras.features.name: is 'depth', must be one of"),
        (("features",), _DELETE, "extras.features: missing"),
        (("fusion", "use"), "bayes", "extras.fusion.use: is 'bayes', must name one of the rules given"),
        (("fusion", "paper", "method"), "papr", "extras.fusion.paper.method: is 'papr', must be one of"),
        (
            ("fusion", "naive_bayes", "p_moving_given_gesture"),
            [0.5] * 4,
            "extras.fusion.naive_bayes.p_moving_given_gesture: must have 5 entries, got 4",
        ),
        (
            ("fusion", "graded_bayes", "p_still_given_gesture", 0),
            0.5,
            "extras.fusion.graded_bayes: P(still) + P(brief) + P(sustained) of G1 sums to",
        ),
        (
            ("fusion", "graded_bayes", "depth_weight"),
            -1.0,
            "extras.fusion.graded_bayes.depth_weight: is -1.0, must be >= 0.0",
        ),
        (
            ("fusion", "paper", "reject_to"),
            "all",
            "extras.fusion.paper.reject_to: must be 'none' or 'runner_up'",
        ),
        (SEG, _DELETE, "extras.spotting.segmental: missing"),
        (
            SEG + ("classes",),
            [0, 1, 2, 3, 4, 5],
            "extras.spotting.segmental.classes: must be the classifier's classes",
        ),
        (SEG + ("log_std", 2), 0.0, "extras.spotting.segmental.log_std[2]: is 0.0, must be > 0.0"),
        (
            SEG + ("max_frames", 1),
            10,
            "extras.spotting.segmental.max_frames[1]: is 10, below min_frames[1] = 17",
        ),
        (
            SEG + ("max_frames", 0),
            100000,
            "extras.spotting.segmental.max_frames[0]: is 100000, must be within 1..600",
        ),
        (
            SEG + ("min_frames", 3),
            16.5,
            "extras.spotting.segmental.min_frames[3]: must be an integer, got 16.5",
        ),
        (SEG + ("transitions", 2, 0), 0.5, "extras.spotting.segmental.transitions: row [2] sums to"),
        (SEG + ("log_std", 1), 1e-4, "with log_std 0.0001 leaves no probability on 17..48 frames"),
        (
            SEG + ("null_hmm", "emissionprob", 0),
            [0.025] * 39,
            "extras.spotting.segmental.null_hmm.emissionprob[0]: must have 40 entries, got 39",
        ),
        (SEG + ("gun", "lead_frac"), 0.5, "extras.spotting.segmental.gun.lead_frac: is 0.5, must be < 0.5"),
        (
            SEG + ("gun", "log_ratio", 1, 0),
            1e300,
            "extras.spotting.segmental.gun.log_ratio[1][0]: is 1e+300, must be <= 50.0",
        ),
        (
            SEG + ("motion", "edges_m_s"),
            [0.03, 0.2, 0.08],
            "extras.spotting.segmental.motion.edges_m_s: must be increasing",
        ),
        (
            SEG + ("motion", "delay_frames"),
            9,
            "extras.spotting.segmental.motion.delay_frames: is 9, must be within 0..7",
        ),
        (
            SEG + ("motion", "log_ratio", 6),
            _DELETE,
            "extras.spotting.segmental.motion.log_ratio: must have 7 entries, got 6",
        ),
        (
            SEG + ("commit_lag_frames",),
            0,
            "extras.spotting.segmental.commit_lag_frames: is 0, must be within 1..150",
        ),
        (SEG + ("end_shift_s",), True, "extras.spotting.segmental.end_shift_s: must be a number, got True"),
        (SEG + ("typo",), 1, "extras.spotting.segmental.typo: unknown key"),
        (
            SEG + ("gun", "log_ratio", 0, 1),
            10**400,
            "gun.log_ratio[0][1]: is an integer of 1329 bits, too large",
        ),
        (
            SEG + ("commit_lag_frames",),
            10**1000,
            "commit_lag_frames: is an integer of 3322 bits, must be within",
        ),
    ],
)
def test_bad_extras_are_refused_with_their_key_path(model, manifest, path, value, needle):
    extras = copy.deepcopy(manifest["extras"])
    _set(extras, path, value)
    with pytest.raises(ModelFileError) as info:
        _extras_of(model)(extras)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("manifest.yaml: ")
    assert needle in msg, msg


def test_check_and_the_agent_refuse_what_the_schema_refuses(model, manifest, arrays, small_cfg, tmp_path):
    m = copy.deepcopy(manifest)
    del m["extras"]["spotting"]["mean_frames"]["3"]
    _write(tmp_path / "m", m, (DEFAULT / "arrays.npz").read_bytes())
    expected = f"{tmp_path / 'm'}: manifest.yaml: extras.spotting.mean_frames: missing class 3"
    for call in (check_model_dir, load_model):
        with pytest.raises(ModelFileError) as info:
            call(tmp_path / "m")
        assert str(info.value) == expected
    # a model built in memory (the benchmarks' folds) goes through the same schema
    with pytest.raises(ModelFileError) as info:
        CellAgent(small_cfg, dataclasses.replace(model, extras=m["extras"]), None)
    assert str(info.value) == f"{model.path}: manifest.yaml: extras.spotting.mean_frames: missing class 3"


def test_the_online_agent_needs_classes_0_to_5(model, manifest):
    for classes in ([0, 1, 2, 3, 4], [1, 2, 3, 4, 5, 6], ["0", "1", "2", "3", "4", "5"]):
        with pytest.raises(
            ModelFileError, match=r"manifest.yaml: classes: the online agent needs the null class 0"
        ):
            Extras.from_manifest(manifest["extras"], classes)


# -- the guarantee, under seeded mutations -------------------------------------------------------
_VALUES = [
    None,
    "x",
    "",
    True,
    0,
    -1,
    1,
    0.5,
    2.5,
    -0.5,
    1e9,
    10**12,
    -1e9,
    float("nan"),
    float("inf"),
    float("-inf"),
    [],
    {},
    [1, 2, 3],
    {"a": 1},
]


def _nodes(d, path=()):
    """Every node's path (containers too); long lists give their first, a middle and last entry."""
    yield path
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _nodes(v, path + (k,))
    elif isinstance(d, list):
        picks = range(len(d)) if len(d) <= 3 else (0, len(d) // 2, len(d) - 1)
        for i in picks:
            yield from _nodes(d[i], path + (i,))


def _get(d, path):
    for k in path:
        d = d[k]
    return d


def _mutate_manifest(rng, m, top_level=False):
    paths = [("extras",) + p for p in _nodes(m["extras"]) if p]
    if top_level:
        paths = (
            paths[::8]
            + [(k,) for k in m]
            + [("hyperparameters", k) for k in m["hyperparameters"]]
            + [("provenance", k) for k in m["provenance"]]
        )
    path = paths[int(rng.integers(len(paths)))]
    parent, key = _get(m, path[:-1]), path[-1]
    old = parent[key]
    op = str(rng.choice(["delete", "value", "value", "scale", "nudge", "list", "key"]))
    if op == "delete":
        del parent[key]
    elif op == "value":
        parent[key] = copy.deepcopy(_VALUES[int(rng.integers(len(_VALUES)))])
    elif op in ("scale", "nudge") and isinstance(old, (int, float)) and not isinstance(old, bool):
        f = (
            float(rng.choice([1e6, -1.0, 0.0, 1e-6]))
            if op == "scale"
            else 1.0 + float(rng.uniform(-0.2, 0.2))
        )
        parent[key] = int(round(old * f)) if isinstance(old, int) else old * f
    elif op == "list" and isinstance(old, list) and old:
        choice = int(rng.integers(4))
        parent[key] = [old[:-1], old + old[-1:], old[::-1], [str(x) for x in old]][choice]
    elif op == "key" and isinstance(old, dict):
        if old and rng.random() < 0.5:
            k = list(old)[int(rng.integers(len(old)))]
            old[str(k) + "9"] = old.pop(k)  # a renamed key (a class label, a rule, a field)
        else:
            old["bogus"] = 1.0
    else:
        parent[key] = None if old is not None else 0
    return f"{op} {'.'.join(map(str, path))}"


def _mutate_arrays(rng, arrays):
    a = {k: v.copy() for k, v in arrays.items()}
    key = str(rng.choice(sorted(a)))
    op = int(rng.integers(5))
    x = a[key]
    if op == 0:
        x.flat[int(rng.integers(x.size))] = rng.choice([np.nan, np.inf, -1.0, 0.0])
    elif op == 1 and key in ("startprob", "transmat", "emissionprob"):
        # a valid re-weighting: positive entries scaled, rows renormalised
        x *= np.where(x > 0, rng.uniform(0.5, 1.5, x.shape), 0.0)
        x /= x.sum(axis=-1, keepdims=True)
    elif op == 2:
        a[key] = x.astype(np.float32)
    elif op == 3:
        a[key] = x[:-1]
    else:
        a[key] = x * float(rng.choice([2.0, 1e6]))
    return a, f"arrays {key} op {op}"


def _outcome(what, check, run, expect_prefix, failures):
    """'refused' or 'accepted'; any other ending is appended to ``failures``."""
    try:
        check()
    except ModelFileError as exc:
        msg = str(exc)
        if "\n" in msg or not msg.startswith(expect_prefix):
            failures.append(f"{what}: not one line naming the model: {msg!r}")
        return "refused"
    except Exception as exc:  # the bug these tests exist for
        failures.append(f"{what}: check raised {type(exc).__name__}: {str(exc)[:200]}")
        return "crashed"
    t0 = time.perf_counter()
    try:
        run()
    except Exception as exc:
        failures.append(f"{what}: accepted, then {type(exc).__name__}: {str(exc)[:200]}")
        return "crashed"
    if time.perf_counter() - t0 > 10.0:
        failures.append(
            f"{what}: accepted, then took {time.perf_counter() - t0:.1f} s for {len(SPOTTERS)} x 12 frames"
        )
    return "accepted"


@pytest.mark.timeout(120)
def test_any_model_directory_check_accepts_runs_every_spotter(manifest, arrays, small_cfg, stream, tmp_path):
    """Whole directories through check_model_dir: mutated arrays (checksum updated or not) and
    manifest values, top-level keys included."""
    rng = np.random.default_rng(20261220)
    original = (DEFAULT / "arrays.npz").read_bytes()
    outcomes, failures = [], []
    for case in range(N_FILE_MUTATIONS):
        m = copy.deepcopy(manifest)
        data = original
        if case % 2 == 0:
            arr, what = _mutate_arrays(rng, arrays)
            data = _npz_bytes(arr)
            if rng.random() < 0.9:  # meant to pass the checksum
                m["arrays_sha256"] = hashlib.sha256(data).hexdigest()
        else:
            what = _mutate_manifest(rng, m, top_level=True)
        d = tmp_path / f"c{case}"
        _write(d, m, data)
        outcomes.append(
            _outcome(
                what,
                lambda d=d: check_model_dir(d),
                lambda d=d: _run(small_cfg, load_model(d), stream),
                f"{d}: ",
                failures,
            )
        )
    assert failures == [], "\n".join(failures)
    # both sides of the guarantee were exercised
    assert outcomes.count("refused") >= N_FILE_MUTATIONS // 4, outcomes
    assert outcomes.count("accepted") >= N_FILE_MUTATIONS // 8, outcomes


@pytest.mark.timeout(120)
def test_any_extras_the_check_accepts_runs_every_spotter(model, manifest, small_cfg, stream):
    """Mutated extras through validate_online_extras, the function check_model_dir and
    load_model run on them once the files are read (no YAML round trip: many more cases)."""
    rng = np.random.default_rng(15)
    outcomes, failures = [], []
    for _ in range(N_EXTRAS_MUTATIONS):
        m = {"extras": copy.deepcopy(manifest["extras"])}
        what = _mutate_manifest(rng, m)
        mutated = dataclasses.replace(model, extras=m["extras"])
        outcomes.append(
            _outcome(
                what,
                lambda mutated=mutated: validate_online_extras(model.classifier, mutated.extras, model.path),
                lambda mutated=mutated: _run(small_cfg, mutated, stream),
                f"{model.path}: manifest.yaml: ",
                failures,
            )
        )
    assert failures == [], "\n".join(failures)
    assert outcomes.count("refused") >= N_EXTRAS_MUTATIONS // 4, outcomes
    assert outcomes.count("accepted") >= N_EXTRAS_MUTATIONS // 8, outcomes
