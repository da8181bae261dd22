"""A worker population as wide as a real plant's, and the randomised cells it trains in.

Statures follow the ANSUR II survey by sex (C. C. Gordon et al., 2014, "2012 Anthropometric
Survey of U.S. Army Personnel: Methods and Summary Statistics", means and standard deviations
of stature in :mod:`agent.sim.workers`), truncated to :data:`POPULATION_STATURE_M`. Each
sex's statures are drawn by stratified percentiles: ``n`` workers of a sex take one percentile
from each of ``n`` equal slices of the truncated distribution, so that a small training set
holds the short and the tall ends as well as the middle while every worker is still a draw from
that distribution. Bodies and styles are :func:`agent.sim.workers.make_worker`'s, scaled to the
drawn stature with their proportions kept (:func:`agent.sim.workers.scaled_to_stature`).

The randomised cells are :func:`agent.sim.cells.random_cell_config` (camera pose, bench height,
fixtures moved with the bench) with the depth noise of :func:`agent.sim.scenarios.noisier`
scaled by :data:`NOISE_FACTOR_RANGE`. The gun model varies by session already
(:func:`agent.sim.imu_sources.pick_sensor`, drawn from the session seed).

:data:`WORKCELL_DR` holds every seed of the randomised training set, apart from those of every
other dataset and benchmark (:func:`reserved_seeds`).
"""

from __future__ import annotations

from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from agent.config import CellConfig
from agent.sim.cells import random_cell_config
from agent.sim.scenarios import noisier
from agent.sim.workers import ANSUR_II_STATURE_M, WorkerProfile, make_worker, scaled_to_stature

#: statures of the population, metres: below the 1st percentile of women to beyond the 99.9th of men
POPULATION_STATURE_M = (1.50, 2.00)
#: the virtual camera's depth noise against the Kinect model of the cell config (1 = as it is)
NOISE_FACTOR_RANGE = (1.0, 2.0)
SEXES = ("female", "male")


def stature_distribution(sex: str) -> NormalDist:
    """ANSUR II stature of ``sex`` (before truncation), metres."""
    if sex not in ANSUR_II_STATURE_M:
        raise ValueError(f"sex must be 'female' or 'male', got {sex!r}")
    return NormalDist(*ANSUR_II_STATURE_M[sex])


def stature_at_percentile(sex: str, q: float, bounds=POPULATION_STATURE_M) -> float:
    """The stature at quantile ``q`` in [0, 1] of ``sex``'s ANSUR II stature truncated to ``bounds``."""
    if not 0.0 <= q <= 1.0:
        raise ValueError(f"q must be within [0, 1], got {q}")
    d = stature_distribution(sex)
    lo, hi = d.cdf(bounds[0]), d.cdf(bounds[1])
    u = min(max(lo + q * (hi - lo), 1e-12), 1.0 - 1e-12)
    return float(np.clip(d.inv_cdf(u), *bounds))


def stratified_statures(
    sex: str, n: int, rng: np.random.Generator, bounds=POPULATION_STATURE_M
) -> np.ndarray:
    """``n`` statures of ``sex``, one from each of ``n`` equal-probability slices (shuffled)."""
    q = (rng.permutation(n) + rng.random(n)) / n
    return np.array([stature_at_percentile(sex, float(x), bounds) for x in q])


def population_workers(n: int, seed: int, prefix: str = "p") -> list[WorkerProfile]:
    """``n`` workers of the population (sexes alternating, shuffled), reproducible from ``seed``.

    Worker ids are ``prefix`` and a two-digit number, so that they never meet workcell-7's.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    sexes = [SEXES[i % 2] for i in range(n)]
    rng.shuffle(sexes)
    statures = {s: list(stratified_statures(s, sexes.count(s), rng)) for s in SEXES}
    out = []
    for i, sex in enumerate(sexes):
        w = make_worker(rng, f"{prefix}{i + 1:02d}", sex)
        out.append(scaled_to_stature(w, statures[sex].pop()))
    return out


def randomised_cell_config(base: CellConfig, rng: np.random.Generator, name: str) -> CellConfig:
    """A training cell: ``base`` built differently (:func:`random_cell_config`) with its depth
    noise scaled by a factor drawn from :data:`NOISE_FACTOR_RANGE`."""
    cfg = random_cell_config(base, rng, name=name)
    factor = float(rng.uniform(*NOISE_FACTOR_RANGE))
    return noisier(cfg, factor, cfg.virtual_cell.depth_noise.dropped_frame_prob)


def noise_factor(cfg: CellConfig, base: CellConfig) -> float:
    """How many times ``base``'s axial noise ``cfg``'s virtual camera has."""
    return cfg.virtual_cell.depth_noise.axial_a_m / base.virtual_cell.depth_noise.axial_a_m


@dataclass(frozen=True)
class RandomisedSet:
    """A training set of population workers, each in a cell of its own, reproducible from seeds."""

    name: str
    workers_seed: int
    #: session ``i`` (0-based) runs with seed ``session_seed_base + i``
    session_seed_base: int
    #: session ``i``'s cell is drawn from ``np.random.default_rng([cell_seed, i])``
    cell_seed: int
    cycles_per_session: int
    quick_cycles: int
    worker_prefix: str

    def workers(self, n: int) -> list[WorkerProfile]:
        return population_workers(n, self.workers_seed, self.worker_prefix)

    def session_seed(self, i: int) -> int:
        return self.session_seed_base + int(i)

    def cell(self, base: CellConfig, i: int) -> CellConfig:
        rng = np.random.default_rng([self.cell_seed, int(i)])
        return randomised_cell_config(base, rng, name=f"{self.name}-{self.worker_prefix}{i + 1:02d}")

    def seeds(self, n: int) -> set[int]:
        """Every seed ``n`` sessions of this set use."""
        return {self.workers_seed, self.cell_seed} | {self.session_seed(i) for i in range(n)}


#: The domain-randomised training set. Its seeds are nobody else's: :func:`reserved_seeds`.
WORKCELL_DR = RandomisedSet(
    name="workcell-dr",
    workers_seed=2207,
    session_seed_base=220_700,
    cell_seed=2208,
    cycles_per_session=3,
    quick_cycles=1,
    worker_prefix="dr",
)
