"""Fixtures of the firmware tests: one build of everything per session, harness processes."""

from __future__ import annotations

import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

from .hil import Harness

FIRMWARE_DIR = Path(__file__).resolve().parents[2] / "firmware" / "arduino"
MAKE_TIMEOUT_S = 300


@dataclass(frozen=True)
class Build:
    dir: Path
    elf: Path
    hex: Path
    size_report: str
    harness: Path
    hostlib: Path


def make(build_dir: Path, *targets: str, timeout_s: float = MAKE_TIMEOUT_S, **variables) -> subprocess.CompletedProcess:
    """Run make in firmware/arduino into build_dir; the output is kept for the assertions."""
    cmd = ["make", "-C", str(FIRMWARE_DIR), "-j2", f"BUILD={build_dir}", *(f"{k}={v}" for k, v in variables.items()), *targets]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)


@pytest.fixture(scope="session")
def build(tmp_path_factory) -> Build:
    """Firmware ELF/HEX, simavr harness and host library, built once (CI installs the tools)."""
    d = tmp_path_factory.mktemp("firmware-build")
    r = make(d, "all", "sim", "hostlib")
    assert r.returncode == 0, f"make failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return Build(d, d / "arduino.elf", d / "arduino.hex", r.stdout, d / "sim" / "harness", d / "host" / "libboardcore.so")


@pytest.fixture
def start_harness(build):
    """Factory: start_harness(*args) -> Harness; every harness is stopped after the test."""
    started: list[Harness] = []

    def start(*args: str) -> Harness:
        h = Harness(build.harness, build.elf, *args)
        started.append(h)
        return h

    yield start
    for h in started:
        h.close()
