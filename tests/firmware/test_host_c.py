"""The firmware's host-side C: build budget, unit tests (ASan/UBSan) and a bounded libFuzzer run."""

from __future__ import annotations

import re
import subprocess

from .conftest import make

FUZZ_RUNS = 1_000_000  # two processes on the two cores, fixed seeds


def test_firmware_fits_the_budget(build):
    assert build.elf.stat().st_size > 0 and build.hex.read_text().startswith(":")
    prog = re.search(r"Program:\s+(\d+) bytes \(([\d.]+)% Full\)", build.size_report)
    data = re.search(r"Data:\s+(\d+) bytes \(([\d.]+)% Full\)", build.size_report)
    assert prog and data, build.size_report[-2000:]
    assert float(prog.group(2)) <= 60.0, prog.group(0)
    assert float(data.group(2)) <= 50.0, data.group(0)
    assert "over budget" not in build.size_report


def test_over_budget_build_fails(build, tmp_path):
    # The budget check is real: the same firmware against a 1 % flash budget must fail.
    r = make(build.dir, "size", FLASH_BUDGET_PCT=1)
    assert r.returncode != 0 and "over budget" in r.stdout


def test_core_unit_tests(build):
    r = make(build.dir, "test")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    m = re.search(r"core tests: (\d+) passed, (\d+) failed", r.stdout)
    assert m and int(m.group(1)) >= 70 and int(m.group(2)) == 0, r.stdout[-2000:]


def test_bounded_fuzz_run(build):
    r = make(build.dir, "fuzz-run", timeout_s=240, FUZZ_RUNS=FUZZ_RUNS, FUZZ_JOBS=2)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert f"fuzzing passed: {FUZZ_RUNS} inputs" in r.stdout
    done = [int(n) for n in re.findall(r"Done (\d+) runs", r.stdout)]
    assert sum(done) == FUZZ_RUNS, r.stdout[-2000:]


def test_fuzz_oracle_catches_a_core_without_the_arm_check(build, tmp_path):
    # Mutation test of the fuzzer's properties: the same target on a copy of the core whose
    # OPEN no longer checks `armed` must report a violation within a short run.
    import shutil

    from .conftest import FIRMWARE_DIR

    src = tmp_path / "arduino"
    shutil.copytree(FIRMWARE_DIR, src, ignore=shutil.ignore_patterns("build"))
    safety = src / "src" / "safety.c"
    text = safety.read_text()
    guard = "    if (!b->armed) {\n        send_ack(b, MSG_NACK, f, cmd_id, REASON_NOT_ARMED);"
    assert guard in text
    safety.write_text(text.replace(guard, "    if (0) {\n        send_ack(b, MSG_NACK, f, cmd_id, REASON_NOT_ARMED);"))
    r = subprocess.run(
        ["make", "-C", str(src), f"BUILD={tmp_path / 'b'}", "fuzz-run", "FUZZ_RUNS=200000", "FUZZ_JOBS=1"],
        capture_output=True, text=True, timeout=240,
    )
    assert r.returncode != 0
    assert "property violated" in r.stdout, r.stdout[-2000:]
