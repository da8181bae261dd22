"""Shared by the board tests: a clock the test moves by hand, and a virtual board on it."""

import pytest

from agent.board import VirtualBoard


class FakeClock:
    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt


@pytest.fixture
def clock():
    return FakeClock()


@pytest.fixture
def board(clock):
    return VirtualBoard(clock=clock)
