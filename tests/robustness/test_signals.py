"""SIGINT and SIGTERM at any moment, start-up included: claws closed, log flushed, exit 0."""

from __future__ import annotations

import random

import pytest

from agent.fuzz import FuzzBase, signal_case


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return FuzzBase.build(tmp_path_factory.mktemp("sig"), n_frames=48, n_short=16)


@pytest.mark.parametrize("seed", range(4))
def test_a_signal_at_a_random_moment_stops_cleanly(base, tmp_path, seed):
    case, outcome, msg = signal_case(base, random.Random(seed), tmp_path)
    assert outcome in ("ok", "error"), (case, msg)
