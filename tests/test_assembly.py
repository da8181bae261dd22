"""Tests of agent.assembly: the table, the cycles, the anomalies, the prior, the claws."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.assembly import (
    ANOMALY_CODES,
    CLAWS,
    EVENT_KINDS,
    N_STEPS,
    STATES,
    TRANSITIONS,
    TRIGGER_OF_LABEL,
    AssemblyMachine,
)
from agent.config import AssemblyConfig, load_config

# The valid cycles written out from the cell's process (docs/assembly.md), independently of the table: the oracle.
NOMINAL_RIGHT_FIRST = (1, 2, 3, 4, 2, 3, 4, 5)
NOMINAL_LEFT_FIRST = (2, 1, 3, 4, 2, 3, 4, 5)
LATER_RIGHT_FIRST = (1, 2, 3, 2, 3, 4, 4, 5)
LATER_LEFT_FIRST = (2, 1, 3, 2, 3, 4, 4, 5)
VALID_CYCLES = (NOMINAL_RIGHT_FIRST, NOMINAL_LEFT_FIRST, LATER_RIGHT_FIRST, LATER_LEFT_FIRST)
VALID_PREFIXES = sorted({c[:i] for c in VALID_CYCLES for i in range(N_STEPS)})

RELOAD_S = 2.5
GAP_S = 3.0  # between gestures: longer than RELOAD_S so every take finds a part


def expected_after(prefix: tuple[int, ...]) -> set[int]:
    return {c[len(prefix)] for c in VALID_CYCLES if c[: len(prefix)] == prefix}


def machine(**tunables) -> AssemblyMachine:
    return AssemblyMachine(RELOAD_S, AssemblyConfig(**tunables))


def feed(m: AssemblyMachine, labels, t0: float = 0.0, gap: float = GAP_S) -> list:
    events = []
    for i, label in enumerate(labels):
        events += m.on_gesture(label, t0 + (i + 1) * gap, t_start=t0 + (i + 1) * gap - 1.0)
    return events


def of_kind(events, kind):
    return [e for e in events if e.kind == kind]


def anomalies(events, code=None):
    return [e for e in of_kind(events, "anomaly") if code is None or e.details["code"] == code]


# ---------------------------------------------------------------------------- the table


def _names(value):
    if value is None:
        return []
    return list(value) if isinstance(value, (list, tuple)) else [value]


def test_every_callback_and_condition_name_resolves_on_the_model():
    m = machine()
    keys = ("conditions", "unless", "before", "after", "prepare")
    n_checked = 0
    for entry in TRANSITIONS:
        for key in keys:
            for name in _names(entry.get(key)):
                assert callable(getattr(m, name, None)), f"{entry['trigger']}: {key} {name!r} is not a method"
                n_checked += 1
        for state in _names(entry["source"]) + [entry["dest"]]:
            assert state in STATES
    assert n_checked >= len(TRANSITIONS)


def test_triggers_are_the_gestures_and_the_timeout():
    assert {e["trigger"] for e in TRANSITIONS} == set(TRIGGER_OF_LABEL.values()) | {"time_out"}
    assert set(TRIGGER_OF_LABEL) == {1, 2, 3, 4, 5}


def test_no_auto_transitions_so_nothing_bypasses_the_table():
    m = machine()
    assert not any(hasattr(m, f"to_{s}") for s in STATES)


def test_each_step_advances_the_step_count_by_one():
    for entry in TRANSITIONS:
        if "report_progress" not in _names(entry.get("after")):
            continue
        for source in _names(entry["source"]):
            step_after = STATES[entry["dest"]][0] if entry["dest"] != "idle" else N_STEPS
            assert step_after == STATES[source][0] + 1, (source, entry["dest"])


@pytest.mark.parametrize("prefix", VALID_PREFIXES)
def test_expected_next_matches_the_written_out_cycles(prefix):
    m = machine()
    events = feed(m, prefix)
    assert not anomalies(events)
    assert m.step == len(prefix)
    assert m.expected_next() == expected_after(prefix)


# ---------------------------------------------------------------------------- the cycles


@pytest.mark.parametrize(
    ("cycle", "order", "variant"),
    [
        (NOMINAL_RIGHT_FIRST, "right_first", "nominal"),
        (NOMINAL_LEFT_FIRST, "left_first", "nominal"),
        (LATER_RIGHT_FIRST, "right_first", "screw_later"),
        (LATER_LEFT_FIRST, "left_first", "screw_later"),
    ],
)
def test_valid_cycles_complete_with_eight_steps(cycle, order, variant):
    m = machine()
    events = feed(m, cycle, t0=10.0)
    assert not anomalies(events)
    progress = of_kind(events, "progress")
    assert [e.details["step"] for e in progress] == list(range(1, N_STEPS + 1))
    assert all(e.details["n_steps"] == N_STEPS for e in progress)
    assert [e.details["gesture"] for e in progress] == [f"G{g}" for g in cycle]
    (done,) = of_kind(events, "cycle_complete")
    # from the start of the first take (t0 + GAP_S - 1) to the decision of G5 (t0 + 8 GAP_S)
    assert done.details["cycle_time_s"] == pytest.approx(N_STEPS * GAP_S - GAP_S + 1.0)
    assert done.t == pytest.approx(10.0 + N_STEPS * GAP_S)
    assert done.details["order"] == order
    assert done.details["variant"] == variant
    assert done.details["n_anomalies"] == 0
    assert done.details["gestures"] == [f"G{g}" for g in cycle]
    assert m.state == "idle" and m.step == 0 and m.n_cycles_complete == 1
    json.dumps([e.to_dict() for e in events])


def test_cycles_follow_one_another():
    m = machine()
    events = feed(m, NOMINAL_RIGHT_FIRST + LATER_LEFT_FIRST + NOMINAL_LEFT_FIRST)
    assert not anomalies(events)
    assert [e.details["cycle"] for e in of_kind(events, "cycle_complete")] == [1, 2, 3]
    assert len(of_kind(events, "progress")) == 3 * N_STEPS


def test_no_gesture_only_advances_the_clock():
    m = machine()
    feed(m, (1, 2))
    assert m.on_gesture(0, 7.0) == []
    assert m.state == "both_taken" and m.t == 7.0


# ---------------------------------------------------------------------------- anomalies


@pytest.mark.parametrize("n_done", range(1, N_STEPS - 1))
@pytest.mark.parametrize("cycle", VALID_CYCLES)
def test_boxing_before_both_screwings_is_an_unscrewed_part_boxed(cycle, n_done):
    m = machine()
    events = feed(m, cycle[:n_done] + (5,))
    (anomaly,) = anomalies(events)
    assert anomaly.details["code"] == "unscrewed_part_boxed"
    assert anomaly.details["step"] == n_done
    assert anomaly.details["n_screwings"] == cycle[:n_done].count(4)
    assert anomaly.details["n_screwings"] < 2
    assert not of_kind(events, "cycle_complete")
    assert m.state == "idle" and m.n_cycles_aborted == 1
    # the next cycle starts cleanly
    events = feed(m, NOMINAL_RIGHT_FIRST, t0=100.0)
    assert not anomalies(events) and len(of_kind(events, "cycle_complete")) == 1


def test_take_from_an_empty_claw_is_reported_and_waits_for_the_reload():
    m = AssemblyMachine(reload_s=10.0)
    events = feed(m, NOMINAL_RIGHT_FIRST[:4], gap=1.0)  # left claw emptied at t=2, back at t=12
    assert not anomalies(events) and not m.claw_loaded("left")
    events = m.on_gesture(2, 5.0)
    (anomaly,) = anomalies(events)
    assert anomaly.details["code"] == "take_from_empty_claw"
    assert anomaly.details["claw"] == "left"
    assert anomaly.details["reload_in_s"] == pytest.approx(7.0)
    assert m.state == "joined_screwed"
    events = m.tick(12.5)
    assert [(e.kind, e.details["claw"], e.t) for e in events] == [
        ("claw_reloaded", "right", 11.0),
        ("claw_reloaded", "left", 12.0),
    ]
    events = m.on_gesture(2, 13.0)
    assert [e.details["step"] for e in of_kind(events, "progress")] == [5]


def test_take_right_from_an_empty_claw():
    m = AssemblyMachine(reload_s=10.0)
    m.on_gesture(1, 1.0)  # right claw emptied at t=1, back at t=11
    m.on_gesture(5, 2.0)  # (an unscrewed part boxed: back to idle)
    events = m.on_gesture(1, 5.0)
    assert [a.details["claw"] for a in anomalies(events, "take_from_empty_claw")] == ["right"]
    assert m.state == "idle"


@pytest.mark.parametrize("prefix", VALID_PREFIXES)
def test_every_out_of_order_gesture_is_reported_and_changes_nothing(prefix):
    for label in {1, 2, 3, 4} - expected_after(prefix):
        m = machine()
        feed(m, prefix)
        state, step = m.state, m.step
        events = m.on_gesture(label, (len(prefix) + 1) * GAP_S)
        (anomaly,) = anomalies(events)
        assert anomaly.details["code"] == "out_of_order"
        assert anomaly.details["gesture"] == f"G{label}"
        assert anomaly.details["expected"] == [f"G{g}" for g in sorted(expected_after(prefix))]
        assert (m.state, m.step) == (state, step)


def test_boxing_with_nothing_in_hand_is_out_of_order():
    m = machine()
    (anomaly,) = anomalies(m.on_gesture(5, 1.0))
    assert anomaly.details["code"] == "out_of_order" and m.state == "idle"


def test_anomalies_are_counted_in_the_cycle_they_happen_in():
    m = machine()
    m.on_gesture(4, 1.0)  # before the cycle: not counted in it
    events = feed(m, (1, 2, 4, 3, 4, 2, 3, 4, 5), t0=2.0)
    (done,) = of_kind(events, "cycle_complete")
    assert done.details["n_anomalies"] == 1


# ---------------------------------------------------------------------------- timeout


def test_an_abandoned_cycle_times_out_and_resets():
    m = machine(cycle_timeout_s=20.0)
    feed(m, (2, 1, 3))  # last progress at t=9
    assert m.tick(28.9) == []
    events = m.tick(40.0)
    (timeout,) = of_kind(events, "cycle_timeout")
    assert timeout.t == pytest.approx(29.0)
    assert timeout.details["state"] == "joined" and timeout.details["step"] == 3
    assert m.state == "idle" and m.n_cycles_aborted == 1
    events = feed(m, LATER_RIGHT_FIRST, t0=50.0)
    assert len(of_kind(events, "cycle_complete")) == 1 and not anomalies(events)


def test_progress_restarts_the_timeout_and_idle_never_times_out():
    m = machine(cycle_timeout_s=5.0)
    events = feed(m, NOMINAL_LEFT_FIRST, gap=4.0)
    assert not of_kind(events, "cycle_timeout") and of_kind(events, "cycle_complete")
    assert not of_kind(m.tick(1000.0), "cycle_timeout")


def test_a_timeout_noticed_late_comes_before_the_gesture_that_revealed_it():
    m = machine(cycle_timeout_s=5.0)
    feed(m, (1,))
    events = m.on_gesture(2, 20.0)
    kinds = [e.kind for e in events]
    assert kinds.index("cycle_timeout") < kinds.index("progress")
    assert m.state == "left_taken"  # the G2 starts a new cycle
    assert [e.t for e in events] == sorted(e.t for e in events)


# ---------------------------------------------------------------------------- claws


def test_claws_are_emptied_on_take_and_reloaded_after_reload_s():
    m = machine()
    assert m.claws() == {"right": True, "left": True}
    events = m.on_gesture(1, 1.0)
    assert [(e.kind, e.details["claw"]) for e in events if e.kind.startswith("claw")] == [
        ("claw_emptied", "right")
    ]
    assert m.claws() == {"right": False, "left": True}
    assert m.tick(1.0 + RELOAD_S - 1e-6) == []
    (reload,) = m.tick(10.0)
    assert reload.kind == "claw_reloaded" and reload.t == pytest.approx(1.0 + RELOAD_S)
    assert m.claw_loaded("right")


def test_an_open_credits_the_take_that_follows():
    m = machine()
    (emptied,) = m.mark_claw_emptied("right", 1.0)
    assert emptied.kind == "claw_emptied" and not m.claw_loaded("right")
    events = m.on_gesture(1, 1.6)
    assert not anomalies(events)
    assert not of_kind(events, "claw_emptied")  # already emptied by the open
    assert m.state == "right_taken"
    (reload,) = m.tick(5.0)
    assert reload.t == pytest.approx(1.0 + RELOAD_S)


def test_an_open_credit_survives_the_reload_but_not_another_gesture():
    m = machine()
    m.mark_claw_emptied("right", 1.0)
    m.tick(10.0)  # reloaded with a new part before the G1 was decided
    m.on_gesture(1, 10.5)
    assert m.claw_loaded("right")  # the take was of the part the open released
    m = AssemblyMachine(reload_s=10.0)
    m.mark_claw_emptied("right", 1.0)
    m.on_gesture(3, 2.0)  # out of order, and cancels the credit
    events = m.on_gesture(1, 3.0)
    assert anomalies(events, "take_from_empty_claw")


def test_a_gesture_begun_before_the_open_and_decided_after_it_keeps_the_credit():
    """The screwing before a take is reported a second after it ended, when the take has already
    opened the claw: the take must still be credited with the open (it was a take from a
    loaded claw), while a gesture begun after the open still cancels the credit."""
    m = AssemblyMachine(reload_s=5.0)
    for label, t_start, t_end in ((1, 0.0, 1.0), (2, 1.5, 2.5), (3, 3.0, 6.0)):
        m.on_gesture(label, t_end, t_start)
    m.mark_claw_emptied("left", 9.0)  # the third take, while it goes on (reloaded at 7.5)
    assert not anomalies(m.on_gesture(4, 9.2, 6.5))  # the screwing 6.5-8.8, decided at 9.2
    assert m.state == "joined_screwed"
    events = m.on_gesture(2, 10.5, 8.9)
    assert not anomalies(events)
    assert m.state == "third_taken"
    m = AssemblyMachine(reload_s=5.0)
    for label, t_start, t_end in ((1, 0.0, 1.0), (2, 1.5, 2.5), (3, 3.0, 6.0)):
        m.on_gesture(label, t_end, t_start)
    m.mark_claw_emptied("left", 9.0)  # reloaded again at 14.0
    m.on_gesture(4, 12.0, 9.5)  # begun after the open: it was no take, the credit goes
    assert anomalies(m.on_gesture(2, 13.0, 12.5), "take_from_empty_claw")


def test_opening_an_empty_claw_changes_nothing():
    m = AssemblyMachine(reload_s=10.0)
    m.on_gesture(1, 1.0)
    assert m.mark_claw_emptied("right", 2.0) == []
    (reload,) = m.tick(20.0)
    assert reload.t == pytest.approx(11.0)


# ---------------------------------------------------------------------------- prior


@pytest.mark.parametrize("prefix", VALID_PREFIXES)
def test_log_prior_favours_expected_gestures_with_a_floor(prefix):
    floor = 0.1
    m = machine(prior_floor=floor)
    feed(m, prefix)
    log_prior = m.log_prior()
    assert log_prior.shape == (6,) and log_prior.dtype == np.float64
    assert np.logaddexp.reduce(log_prior) == pytest.approx(0.0, abs=1e-12)
    expected = expected_after(prefix)
    for label in range(1, 6):
        gap = log_prior[0] - log_prior[label]
        assert gap == pytest.approx(0.0 if label in expected else -math.log(floor), abs=1e-12)


def test_a_floor_of_one_is_a_flat_prior():
    m = machine(prior_floor=1.0)
    feed(m, (1, 2, 3))
    np.testing.assert_allclose(m.log_prior(), np.full(6, -math.log(6)), rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------- inputs


@pytest.mark.parametrize("label", [-1, 9, True, 1.0, "G1", None])
def test_a_bad_label_is_a_clear_error(label):
    with pytest.raises(ValueError, match="^label: "):
        machine().on_gesture(label, 1.0)


@pytest.mark.parametrize("t", [math.nan, math.inf, "1", None])
def test_a_bad_time_is_a_clear_error(t):
    with pytest.raises(ValueError, match="^t: "):
        machine().on_gesture(1, t)


def test_bad_tunables_and_claws_are_clear_errors():
    with pytest.raises(ValueError, match="^cycle_timeout_s: "):
        AssemblyConfig(cycle_timeout_s=0.0)
    with pytest.raises(ValueError, match="^prior_floor: "):
        AssemblyConfig(prior_floor=0.0)
    with pytest.raises(ValueError, match="^prior_floor: "):
        AssemblyConfig(prior_floor=1.5)
    with pytest.raises(ValueError, match="^reload_s: "):
        AssemblyMachine(reload_s=-1.0)
    with pytest.raises(ValueError, match="^claw: "):
        machine().mark_claw_emptied("middle", 1.0)


def test_time_running_backwards_is_held_at_the_latest_time():
    m = machine()
    m.on_gesture(1, 10.0)
    events = m.on_gesture(2, 5.0)
    assert [e.t for e in events] == [10.0, 10.0]
    assert m.t == 10.0 and m.state == "both_taken"


def test_from_config_uses_the_robot_reload_time():
    cfg = load_config()
    m = AssemblyMachine.from_config(cfg)
    assert m.reload_s == cfg.robot.reload_s


# ---------------------------------------------------------------------------- properties

_ops = st.lists(
    st.one_of(
        st.tuples(st.just("gesture"), st.integers(0, 5), st.floats(0.0, 40.0)),
        st.tuples(st.just("tick"), st.just(0), st.floats(0.0, 80.0)),
        st.tuples(st.just("open"), st.sampled_from(CLAWS), st.floats(0.0, 5.0)),
        st.tuples(st.just("back"), st.integers(1, 5), st.floats(0.0, 10.0)),  # a late, out-of-time input
    ),
    max_size=60,
)


@settings(max_examples=300, deadline=None)
@given(ops=_ops)
def test_random_inputs_never_raise_and_keep_the_machine_consistent(ops):
    m = AssemblyMachine(reload_s=RELOAD_S, tunables=AssemblyConfig(cycle_timeout_s=60.0))
    t = 0.0
    events = []
    for op, arg, dt in ops:
        if op == "back":
            events += m.on_gesture(arg, t - dt)
            continue
        t += dt
        if op == "gesture":
            events += m.on_gesture(arg, t)
        elif op == "tick":
            events += m.tick(t)
        else:
            events += m.mark_claw_emptied(arg, t)
        assert m.state in STATES
        assert 0 <= m.step < N_STEPS
        assert m.expected_next() and m.expected_next() <= {1, 2, 3, 4, 5}
        log_prior = m.log_prior()
        assert np.all(np.isfinite(log_prior))
        assert log_prior.max() - log_prior.min() <= -math.log(m.tunables.prior_floor) + 1e-9
    assert [e.t for e in events] == sorted(e.t for e in events)
    for e in events:
        assert e.kind in EVENT_KINDS
        if e.kind == "anomaly":
            assert e.details["code"] in ANOMALY_CODES
        if e.kind == "cycle_complete":
            assert tuple(int(g[1]) for g in e.details["gestures"]) in VALID_CYCLES
    # progress steps count up one by one within a cycle and restart at 1
    step = 0
    for e in events:
        if e.kind == "progress":
            assert e.details["step"] == step + 1
            step = e.details["step"] % N_STEPS
        elif e.kind == "cycle_timeout" or (
            e.kind == "anomaly" and e.details["code"] == "unscrewed_part_boxed"
        ):
            step = 0
    json.dumps([e.to_dict() for e in events])


@settings(max_examples=200, deadline=None)
@given(
    cycle=st.sampled_from(VALID_CYCLES),
    gaps=st.lists(st.floats(RELOAD_S, 50.0), min_size=N_STEPS, max_size=N_STEPS),
    idle_between=st.lists(st.integers(0, 3), min_size=N_STEPS, max_size=N_STEPS),
)
def test_valid_cycles_complete_whatever_the_pace(cycle, gaps, idle_between):
    m = machine(cycle_timeout_s=60.0)
    t, events = 0.0, []
    for label, gap, n_idle in zip(cycle, gaps, idle_between):
        for _ in range(n_idle):
            events += m.on_gesture(0, t + gap / 2)
        t += gap
        events += m.on_gesture(label, t)
    assert not anomalies(events) and not of_kind(events, "cycle_timeout")
    assert [e.details["step"] for e in of_kind(events, "progress")] == list(range(1, N_STEPS + 1))
    assert len(of_kind(events, "cycle_complete")) == 1


@settings(max_examples=300, deadline=None)
@given(cycle=st.sampled_from(VALID_CYCLES), where=st.integers(0, N_STEPS - 1), label=st.integers(1, 5))
def test_any_gesture_that_breaks_a_valid_cycle_is_reported(cycle, where, label):
    prefix = cycle[:where]
    m = machine()
    events = feed(m, prefix + (label,))
    if label in expected_after(prefix):
        assert not anomalies(events)
    elif label == 5:
        code = "out_of_order" if where == 0 else "unscrewed_part_boxed"  # nothing in hand at step 0
        assert [a.details["code"] for a in anomalies(events)] == [code]
    else:
        assert [a.details["code"] for a in anomalies(events)] == ["out_of_order"]
