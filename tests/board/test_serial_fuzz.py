"""The serial fuzz of tools/robustness_serial.py: no crash, no hang, no unsafe open, and it can see them."""

from __future__ import annotations

import importlib.util
import logging
import sys
from pathlib import Path

import pytest

from agent.board.link import BoardLink

_PATH = Path(__file__).resolve().parents[2] / "tools" / "robustness_serial.py"


@pytest.fixture(scope="module")
def fuzz():
    spec = importlib.util.spec_from_file_location("robustness_serial", _PATH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["robustness_serial"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop("robustness_serial", None)


def test_the_fuzz_leaves_the_logger_as_it_was_and_keeps_it_quiet(fuzz, caplog):
    logger = logging.getLogger("agent.board")
    before = logger.level
    with caplog.at_level(logging.WARNING):
        fuzz.run_serial_fuzz(3, seed=1)
    assert logger.level == before and not [r for r in caplog.records if r.name.startswith("agent.board")]


def test_150_hostile_streams_no_crash_no_hang_no_unsafe_open_and_the_link_comes_back(fuzz):
    report = []
    counts = fuzz.run_serial_fuzz(150, seed=7, time_limit_s=2.0, report=report)
    assert counts == {"tried": 150, "clean": 150, "crashed": 0, "hung": 0, "unsafe_opens": 0}, [
        (r.index, r.outcome, r.detail) for r in report if r.outcome != "clean"
    ]
    kinds = {k for r in report for k in r.kinds}
    assert kinds == set(fuzz.KINDS)  # every mutation was tried
    assert all(r.recovered for r in report)  # armed again once the channel is clean
    assert sum(r.stats["n_rejected_frames"] for r in report) > 0
    assert sum(r.stats["n_duplicate_frames"] for r in report) > 0
    assert sum(r.stats["n_port_errors"] for r in report) > 0


def test_the_fuzz_sees_a_link_that_opens_while_not_armed(fuzz, monkeypatch):
    monkeypatch.setattr(BoardLink, "armed", property(lambda self: self.state == "ready"))  # healthy forgotten
    counts = fuzz.run_serial_fuzz(2, seed=3)  # case 1 has a silence while the link is ready
    assert counts["unsafe_opens"] == 1


def test_the_fuzz_sees_a_link_that_reports_a_claw_open_unconfirmed(fuzz, monkeypatch):
    orig = BoardLink.claw_state
    monkeypatch.setattr(BoardLink, "claw_state", lambda self, c: "open" if self.armed else orig(self, c))
    assert fuzz.run_serial_fuzz(5, seed=3)["unsafe_opens"] == 5


def test_the_fuzz_sees_an_exception_and_a_hang(fuzz, monkeypatch):
    orig = BoardLink.poll
    calls = {"n": 0}

    def bad_poll(self):
        calls["n"] += 1
        if calls["n"] == 20:
            raise RuntimeError("escaped")
        return orig(self)

    monkeypatch.setattr(BoardLink, "poll", bad_poll)
    assert fuzz.run_serial_fuzz(1, seed=0)["crashed"] == 1
    monkeypatch.setattr(BoardLink, "poll", lambda self: __import__("time").sleep(0.2) or orig(self))
    assert fuzz.run_serial_fuzz(1, seed=0, time_limit_s=0.5)["hung"] == 1


def test_cases_are_reproducible_from_their_seed(fuzz):
    a = fuzz.run_case(11, seed=5)
    b = fuzz.run_case(11, seed=5)
    assert (a.kinds, a.outcome, a.stats) == (b.kinds, b.outcome, b.stats)
