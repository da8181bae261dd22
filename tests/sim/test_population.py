"""agent.sim.population: ANSUR II statures over 1.50-2.00 m, and randomised cells the agent accepts."""

import re
from pathlib import Path
from statistics import NormalDist

import numpy as np
import pytest

from agent.config import config_from_dict
from agent.online.demo import DEMO_WORKER_SEED
from agent.safety import (
    CLAW_MAX_ABOVE_BENCH_M,
    CLAW_MIN_ABOVE_BENCH_M,
)
from agent.sim import scenarios
from agent.sim.cells import BENCH_TOP_M, CAMERA_HEIGHT_M, MAX_ROLL_DEG, MAX_TILT_DEG, MAX_YAW_DEG
from agent.sim.population import (
    NOISE_FACTOR_RANGE,
    POPULATION_STATURE_M,
    WORKCELL_DR,
    noise_factor,
    population_workers,
    stature_at_percentile,
)
from agent.sim.workcell import WORKCELL_7
from agent.sim.workers import make_workers

ROOT = Path(__file__).resolve().parents[2]

#: ANSUR II stature (Gordon et al., 2014), mean and sd in millimetres, restated here so that a
#: change of the module's values is caught
ANSUR_II_MM = {"female": (1628.0, 64.0), "male": (1756.0, 69.0)}


@pytest.fixture(scope="module")
def crowd():
    return population_workers(600, seed=5)


@pytest.mark.parametrize("sex", ["female", "male"])
def test_statures_follow_ansur_ii_percentiles(crowd, sex):
    h = np.array([w.stature_m for w in crowd if w.sex == sex])
    assert len(h) == 300
    ref = NormalDist(*ANSUR_II_MM[sex])
    lo, hi = (ref.cdf(1000.0 * b) for b in POPULATION_STATURE_M)
    for q in (0.05, 0.25, 0.5, 0.75, 0.95):
        # the survey's percentile within the truncated range (1.50 m cuts 2 % of women off)
        want = ref.inv_cdf(lo + q * (hi - lo)) / 1000.0
        assert np.quantile(h, q) == pytest.approx(want, abs=0.005), q
    assert np.median(h) == pytest.approx(ANSUR_II_MM[sex][0] / 1000.0, abs=0.01)


def test_statures_within_bounds_and_both_sexes(crowd):
    h = np.array([w.stature_m for w in crowd])
    lo, hi = POPULATION_STATURE_M
    assert h.min() >= lo and h.max() <= hi
    assert {w.sex for w in crowd} == {"female", "male"}
    assert stature_at_percentile("female", 0.0) == pytest.approx(lo)
    assert stature_at_percentile("male", 1.0) == pytest.approx(hi)
    # the tails are reached: stratified, 300 of a sex reach their 0.3rd and 99.7th percentiles
    assert h.min() < 1.52 and h.max() > 1.92


def test_small_population_spans_the_distribution():
    """Stratified: 10 women take one stature from each decile of the truncated distribution."""
    women = [w.stature_m for w in population_workers(20, seed=11) if w.sex == "female"]
    deciles = [stature_at_percentile("female", q / 10) for q in range(11)]
    hits = np.histogram(women, bins=deciles)[0]
    assert list(hits) == [1] * 10


def test_population_is_seeded_and_proportioned():
    a, b = population_workers(8, seed=3), population_workers(8, seed=3)
    assert a == b
    assert a != population_workers(8, seed=4)
    for w in a:
        # segments scale with stature (Winter's fractions, a few per cent spread per worker)
        assert 0.17 < w.upper_arm_m / w.stature_m < 0.20
        assert 0.50 < w.hip_height_m / w.stature_m < 0.56
    assert len({w.worker_id for w in a}) == 8
    assert not {w.worker_id for w in a} & {w.worker_id for w in make_workers(7, seed=7)}


def test_population_rejects_empty():
    with pytest.raises(ValueError):
        population_workers(0, seed=1)
    with pytest.raises(ValueError):
        stature_at_percentile("female", 1.5)


def _commissioning_seed() -> int:
    text = (ROOT / "tools" / "bench_commissioning.py").read_text()
    found = set(re.findall(r"make_workers\(\d+, seed=(\d+)\)", text))
    assert len(found) == 1, found  # the benchmark's workers come from one seed
    return int(found.pop())


def test_dataset_seeds_are_nobody_elses():
    others = {WORKCELL_7.seed, DEMO_WORKER_SEED, _commissioning_seed()}
    others |= {WORKCELL_7.session_seed(i) for i in range(WORKCELL_7.n_workers)}
    others |= {scenarios.WORKERS_SEED, scenarios.RANDOM_CELL_SEED}
    others |= {scenarios.session_seed(i) for i in range(1000)}
    mine = WORKCELL_DR.seeds(1000)
    assert len(mine) == 1000 + 2
    assert not mine & others


def test_randomised_cells_are_valid_with_fixtures_on_the_bench(cfg):
    for i in range(40):
        c = WORKCELL_DR.cell(cfg, i)
        assert config_from_dict(c.to_dict()) == c  # the agent's own validation accepts it
        assert c == WORKCELL_DR.cell(cfg, i)  # deterministic
        cam = c.camera
        assert CAMERA_HEIGHT_M[0] <= cam.position_m[2] <= CAMERA_HEIGHT_M[1]
        assert abs(cam.tilt_deg) <= MAX_TILT_DEG and abs(cam.roll_deg) <= MAX_ROLL_DEG
        assert abs(cam.yaw_deg) <= MAX_YAW_DEG
        top = c.bench.top_height_m
        assert BENCH_TOP_M[0] <= top <= BENCH_TOP_M[1]
        (x0, x1), (y0, y1) = c.bench.x_range_m, c.bench.y_range_m
        half = 0.5 * np.array(c.box.size_m[:2])
        bx, by, bz = c.box.centre_m
        assert x0 <= bx - half[0] and bx + half[0] <= x1 and y0 <= by - half[1] and by + half[1] <= y1
        assert bz == pytest.approx(top)
        gx, gy, gz = c.gun_rest_m
        assert x0 <= gx <= x1 and y0 <= gy <= y1 and gz == pytest.approx(top)
        for claw in (c.robot.right_claw_m, c.robot.left_claw_m):
            assert CLAW_MIN_ABOVE_BENCH_M <= claw[2] - top <= CLAW_MAX_ABOVE_BENCH_M
        assert NOISE_FACTOR_RANGE[0] <= noise_factor(c, cfg) <= NOISE_FACTOR_RANGE[1]
    heights = [WORKCELL_DR.cell(cfg, i).camera.position_m[2] for i in range(40)]
    assert max(heights) - min(heights) > 0.6  # the cells differ
