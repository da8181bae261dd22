"""agent.stop: signals are requests, acted on at check points and by one loop each."""

from __future__ import annotations

import os
import signal

import pytest

from agent import stop


@pytest.fixture(autouse=True)
def _clean():
    old = stop.remember_signals()
    stop.clear_requests()
    yield
    stop.clear_requests()
    stop.restore_signals(old)


def test_a_signal_is_remembered_not_raised_and_stops_at_the_check_point():
    os.kill(os.getpid(), signal.SIGTERM)
    assert stop.stop_requested() and stop.signalled()
    with pytest.raises(stop.StopRequested):
        stop.check_stop()


def test_a_loop_acts_on_a_pending_request_once():
    os.kill(os.getpid(), signal.SIGINT)
    with stop.StopOnSignal() as first:
        assert first.flag  # the signal came before the loop started
    with stop.StopOnSignal() as second:
        assert not second.flag  # the first loop acted on it
        os.kill(os.getpid(), signal.SIGINT)
        assert second.flag
    stop.check_stop()  # nothing left for the commands' check points
