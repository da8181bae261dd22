"""The assembly state machine: where the worker is in the motor-hose cycle.

The cycle (docs/assembly.md) is ``(G1 G2 | G2 G1) G3 G4 G2 G3 G4 G5`` with the screw-later variant
``(G1 G2 | G2 G1) G3 G2 G3 G4 G4 G5``. Both are eight gestures long and share their state after
the sixth (three parts taken, two joins, one screwing), so the machine is eleven states.

The machine is declared as data (:data:`STATES`, :data:`TRANSITIONS`) and run by the
`transitions` library with ``auto_transitions=False``, so no ``to_<state>()`` shortcut can jump
around the table. Every gesture the recogniser reports goes through :meth:`AssemblyMachine.on_gesture`,
which never raises on a valid label: a gesture the table does not allow is reported as an
anomaly and leaves the state unchanged, except G5 (the part is in the box, whatever its state,
so the cycle is over) which resets to ``idle``.

The machine also tracks which claw holds a part (emptied when a part is taken, reloaded by the
robot ``reload_s`` later) and gives the recogniser a prior over the next gesture
(:meth:`AssemblyMachine.log_prior`) with a floor, so that out-of-order gestures are still
recognised and become anomalies instead of being hidden.

Times are seconds on the host clock (the camera clock of :mod:`agent.records`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from transitions import Machine

from agent import GESTURES
from agent.config import AssemblyConfig
from agent.records import CLAWS, MAX_LABEL, N_GESTURES, NO_GESTURE

#: Gestures in one complete cycle (both orders of the opening takes, both screwing variants).
N_STEPS = 8


#: The states: name -> (gestures of the cycle done when in it, what it means).
STATES: dict[str, tuple[int, str]] = {
    "idle": (0, "no cycle in progress; waiting for the first take"),
    "right_taken": (1, "first part taken from the right claw"),
    "left_taken": (1, "first part taken from the left claw"),
    "both_taken": (2, "both parts in hand"),
    "joined": (3, "the two parts joined"),
    "joined_screwed": (4, "first joint screwed (nominal order)"),
    "third_taken": (5, "third part taken after the first screwing (nominal order)"),
    "third_taken_unscrewed": (4, "third part taken before any screwing (screw-later variant)"),
    "rejoined_unscrewed": (5, "third part joined, nothing screwed yet (screw-later variant)"),
    "rejoined_screwed_once": (6, "three parts joined, one screwing done (both orders meet here)"),
    "rejoined_screwed_twice": (7, "both screwings done; the hose can go in the box"),
}

#: Trigger fired for each gesture label (1..5 = G1..G5).
TRIGGER_OF_LABEL = {1: "take_right", 2: "take_left", 3: "join", 4: "screw", 5: "box"}

_IN_CYCLE = [s for s in STATES if s != "idle"]
_BEFORE_BOTH_SCREWINGS = [s for s in _IN_CYCLE if s != "rejoined_screwed_twice"]

_TAKE_RIGHT = {"conditions": "right_claw_has_part", "after": ["take_right_part", "report_progress"]}
_TAKE_LEFT = {"conditions": "left_claw_has_part", "after": ["take_left_part", "report_progress"]}
_STEP = {"after": "report_progress"}

#: The transition table (``transitions`` keyword dicts). Transitions whose ``after`` includes
#: ``report_progress`` are steps of the cycle (the step number is the source state's + 1); the
#: last two rows are the anomaly resets. A gesture with no row from the current state is an
#: out-of-order anomaly and changes nothing.
TRANSITIONS: list[dict[str, Any]] = [
    # the two opening takes, in either order
    {"trigger": "take_right", "source": "idle", "dest": "right_taken", **_TAKE_RIGHT},
    {"trigger": "take_left", "source": "idle", "dest": "left_taken", **_TAKE_LEFT},
    {"trigger": "take_left", "source": "right_taken", "dest": "both_taken", **_TAKE_LEFT},
    {"trigger": "take_right", "source": "left_taken", "dest": "both_taken", **_TAKE_RIGHT},
    {"trigger": "join", "source": "both_taken", "dest": "joined", **_STEP},
    # nominal: screw the first joint, then take the third part and join it
    {"trigger": "screw", "source": "joined", "dest": "joined_screwed", **_STEP},
    {"trigger": "take_left", "source": "joined_screwed", "dest": "third_taken", **_TAKE_LEFT},
    {"trigger": "join", "source": "third_taken", "dest": "rejoined_screwed_once", **_STEP},
    # screw-later: take and join the third part, then screw twice
    {"trigger": "take_left", "source": "joined", "dest": "third_taken_unscrewed", **_TAKE_LEFT},
    {"trigger": "join", "source": "third_taken_unscrewed", "dest": "rejoined_unscrewed", **_STEP},
    {"trigger": "screw", "source": "rejoined_unscrewed", "dest": "rejoined_screwed_once", **_STEP},
    # both orders: the last screwing, then the box
    {"trigger": "screw", "source": "rejoined_screwed_once", "dest": "rejoined_screwed_twice", **_STEP},
    {
        "trigger": "box",
        "source": "rejoined_screwed_twice",
        "dest": "idle",
        "after": ["report_progress", "complete_cycle"],
    },
    # anomalies that end the cycle
    {"trigger": "box", "source": _BEFORE_BOTH_SCREWINGS, "dest": "idle", "after": "box_unscrewed_part"},
    {"trigger": "time_out", "source": _IN_CYCLE, "dest": "idle", "after": "abandon_cycle"},
]

#: Event kinds (:attr:`AssemblyEvent.kind`).
EVENT_KINDS = ("progress", "cycle_complete", "anomaly", "cycle_timeout", "claw_emptied", "claw_reloaded")

#: Anomaly codes (``details["code"]`` of an ``anomaly`` event).
ANOMALY_CODES = ("out_of_order", "take_from_empty_claw", "unscrewed_part_boxed")


@dataclass(frozen=True)
class AssemblyEvent:
    """One thing the assembly stage reports (one line of the events log).

    ``kind`` is one of :data:`EVENT_KINDS`; ``t`` is when it happened (host clock, seconds);
    ``details`` holds JSON-friendly values (str, int, float, bool, lists of those).
    """

    kind: str
    t: float
    details: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "t": self.t, "details": dict(self.details)}


def _check_time(name: str, t: Any) -> float:
    if (
        isinstance(t, bool)
        or not isinstance(t, (int, float, np.integer, np.floating))
        or not math.isfinite(t)
    ):
        raise ValueError(f"{name}: must be a finite number of seconds, got {t!r}")
    return float(t)


def _check_claw(claw: Any) -> str:
    if claw not in CLAWS:
        raise ValueError(f"claw: must be 'right' or 'left', got {claw!r}")
    return claw


class AssemblyMachine:
    """The assembly cycle of one worker, fed with recognised gestures.

    Parameters
    ----------
    reload_s : float
        Time the robot needs to put a new part in an emptied claw (``cfg.robot.reload_s``).
    tunables : agent.config.AssemblyConfig, optional
        Cycle timeout and prior floor.
    t0 : float
        Start time (host clock, seconds). Both claws hold a part at ``t0``.

    Notes
    -----
    Feed every decided gesture to :meth:`on_gesture` and call :meth:`tick` once per frame
    (timeouts and claw reloads are noticed there); both return the events that happened, in
    time order. When the agent commands a claw open it calls :meth:`mark_claw_emptied`: the
    part leaves the claw at that moment and the take gesture reported afterwards is its take.
    Times that go backwards are treated as the latest time seen, so late input cannot undo
    state.
    """

    # set on the instance by transitions' Machine (the model's current state and its event
    # dispatcher); declared so the checker knows them
    state: str
    trigger: Callable[..., bool]

    def __init__(self, reload_s: float, tunables: AssemblyConfig | None = None, t0: float = 0.0) -> None:
        reload_s = _check_time("reload_s", reload_s)
        if reload_s <= 0:
            raise ValueError(f"reload_s: must be > 0, got {reload_s!r}")
        self.reload_s = reload_s
        self.tunables = tunables if tunables is not None else AssemblyConfig()
        self._t = _check_time("t0", t0)
        self._events: list[AssemblyEvent] = []
        self._loaded = {c: True for c in CLAWS}
        self._reload_at: dict[str, float | None] = {c: None for c in CLAWS}
        # When the agent opened a claw whose take gesture has not been reported yet (else None).
        self._open_credit: dict[str, float | None] = {c: None for c in CLAWS}
        self._last_progress_t = self._t
        self.n_cycles_complete = 0
        self.n_cycles_aborted = 0
        self._reset_cycle()
        self.machine = Machine(
            model=self,
            states=list(STATES),
            transitions=TRANSITIONS,
            initial="idle",
            auto_transitions=False,
            send_event=True,
        )

    @classmethod
    def from_config(cls, cfg, tunables: AssemblyConfig | None = None, t0: float = 0.0) -> AssemblyMachine:
        """Build from a :class:`agent.config.CellConfig` (``robot.reload_s``, ``assembly``)."""
        if tunables is None:
            tunables = cfg.assembly
        return cls(cfg.robot.reload_s, tunables, t0)

    # ------------------------------------------------------------------ queries

    @property
    def step(self) -> int:
        """Gestures of the current cycle done so far (0..7; 0 in ``idle``)."""
        return STATES[self.state][0]

    @property
    def n_steps(self) -> int:
        return N_STEPS

    @property
    def t(self) -> float:
        """The latest time seen."""
        return self._t

    def expected_next(self) -> set[int]:
        """Labels (1..5) that continue the cycle from the current state."""
        return set(_EXPECTED[self.state])

    def log_prior(self) -> np.ndarray:
        """Log-prior over the next label, for the recogniser.

        Returns
        -------
        log_prior : (6,) float64
            Natural-log probabilities of none, G1..G5 (index = label), summing to 1 in the
            probability domain. "None" and every expected gesture have weight 1, every other
            gesture ``tunables.prior_floor``, so no gesture is ever more than
            ``-log(prior_floor)`` below an expected one.
        """
        weights = np.full(N_GESTURES + 1, self.tunables.prior_floor)
        weights[NO_GESTURE] = 1.0
        for label in self.expected_next():
            weights[label] = 1.0
        return np.log(weights / weights.sum())

    def claw_loaded(self, claw: str) -> bool:
        """Whether ``claw`` ('right' or 'left') holds a part, as of the latest time seen."""
        return self._loaded[_check_claw(claw)]

    def claws(self) -> dict[str, bool]:
        """{'right': loaded, 'left': loaded} as of the latest time seen."""
        return dict(self._loaded)

    # ------------------------------------------------------------------ inputs

    def tick(self, t: float) -> list[AssemblyEvent]:
        """Advance the clock to ``t``: claw reloads and the cycle timeout that are due.

        Returns the events that happened, each stamped with the time it happened.
        """
        t = max(_check_time("t", t), self._t)
        self._advance(t)
        return self._take_events()

    def mark_claw_emptied(self, claw: str, t: float) -> list[AssemblyEvent]:
        """The agent commanded ``claw`` open at ``t``: its part is gone, the robot reloads it.

        The next take gesture of that claw counts as taking this part (not as a take from an
        empty claw); any other gesture that starts after the open cancels that. One that started
        before it was the worker's previous gesture, reported late (gestures are decided a
        second or so after they end, takes open the claw while they go on), and does not.
        """
        claw = _check_claw(claw)
        t = max(_check_time("t", t), self._t)
        self._advance(t)
        if self._loaded[claw]:
            self._empty_claw(claw, t)
            self._open_credit[claw] = t
        return self._take_events()

    def on_gesture(self, label: int, t: float, t_start: float | None = None) -> list[AssemblyEvent]:
        """A recognised gesture.

        Parameters
        ----------
        label : int
            0 = no gesture (only advances the clock), 1..5 = G1..G5; a label above 5 (a
            gesture added to the model) only advances the clock too.
        t : float
            When the gesture was decided (its end, or the early decision of a take).
        t_start : float, optional
            When it started; the cycle time runs from the start of the first take. Defaults to ``t``.

        Returns
        -------
        events : list of AssemblyEvent
            Everything that happened up to ``t``, in time order.
        """
        if isinstance(label, bool) or not isinstance(label, (int, np.integer)) or not 0 <= label <= MAX_LABEL:
            raise ValueError(f"label: must be an integer label 0..{MAX_LABEL}, got {label!r}")
        label = int(label)
        t = max(_check_time("t", t), self._t)
        t_start = t if t_start is None else min(_check_time("t_start", t_start), t)
        self._advance(t)
        if label == NO_GESTURE or label > N_GESTURES:
            # a gesture added to the model (an inspection, ...) is no step of the cycle
            return self._take_events()
        trigger = TRIGGER_OF_LABEL[label]
        for claw in CLAWS:
            # an open credits only the next gesture begun after it, and only if it is that
            # claw's take
            opened = self._open_credit[claw]
            if opened is not None and trigger != f"take_{claw}" and t_start >= opened:
                self._open_credit[claw] = None
        source = self.state
        if not self.machine.get_transitions(trigger=trigger, source=source):
            self._anomaly("out_of_order", t, label, source, expected=self._names(self.expected_next()))
        elif not self.trigger(trigger, t=t, t_start=t_start, label=label):
            # the only conditions in the table are the claws' parts
            claw = "right" if trigger == "take_right" else "left"
            reload_at = self._reload_at[claw]
            self._anomaly(
                "take_from_empty_claw",
                t,
                label,
                source,
                claw=claw,
                reload_in_s=None if reload_at is None else round(reload_at - t, 6),
            )
        return self._take_events()

    # ------------------------------------------------------------------ callbacks named in TRANSITIONS

    def right_claw_has_part(self, event) -> bool:
        return self._open_credit["right"] is not None or self._loaded["right"]

    def left_claw_has_part(self, event) -> bool:
        return self._open_credit["left"] is not None or self._loaded["left"]

    def take_right_part(self, event) -> None:
        self._take_part("right", event.kwargs["t"])

    def take_left_part(self, event) -> None:
        self._take_part("left", event.kwargs["t"])

    def report_progress(self, event) -> None:
        t, t_start, label = event.kwargs["t"], event.kwargs["t_start"], event.kwargs["label"]
        source, dest = event.transition.source, event.transition.dest
        if source == "idle":
            self._reset_cycle()
            self._cycle_start_t = t_start
        step = STATES[source][0] + 1
        self._cycle_gestures.append(GESTURES[label])
        self._cycle_states.append(dest)
        self._last_progress_t = t
        self._emit(
            "progress",
            t,
            step=step,
            n_steps=N_STEPS,
            gesture=GESTURES[label],
            state=dest,
            expected=self._names(self.expected_next()),
        )

    def complete_cycle(self, event) -> None:
        t = event.kwargs["t"]
        self.n_cycles_complete += 1
        self._emit(
            "cycle_complete",
            t,
            cycle=self.n_cycles_complete,
            cycle_time_s=round(t - self._cycle_start_t, 6),
            n_steps=N_STEPS,
            order="right_first" if self._cycle_gestures[0] == "G1" else "left_first",
            variant="screw_later" if "third_taken_unscrewed" in self._cycle_states else "nominal",
            gestures=list(self._cycle_gestures),
            n_anomalies=self._cycle_anomalies,
        )
        self._reset_cycle()

    def box_unscrewed_part(self, event) -> None:
        t, source = event.kwargs["t"], event.transition.source
        self.n_cycles_aborted += 1
        self._anomaly(
            "unscrewed_part_boxed",
            t,
            event.kwargs["label"],
            source,
            step=STATES[source][0],
            n_screwings=self._cycle_gestures.count("G4"),
            cycle_time_s=round(t - self._cycle_start_t, 6),
            gestures=list(self._cycle_gestures),
        )
        self._reset_cycle()

    def abandon_cycle(self, event) -> None:
        t, source = event.kwargs["t"], event.transition.source
        self.n_cycles_aborted += 1
        self._emit(
            "cycle_timeout",
            t,
            state=source,
            step=STATES[source][0],
            n_steps=N_STEPS,
            timeout_s=self.tunables.cycle_timeout_s,
            gestures=list(self._cycle_gestures),
        )
        self._reset_cycle()

    # ------------------------------------------------------------------ internals

    def _advance(self, t: float) -> None:
        """Apply the reloads and the timeout due by ``t``, in time order."""
        while True:
            due: list[tuple[float, str]] = [
                (at, claw) for claw, at in self._reload_at.items() if at is not None and at <= t
            ]
            if self.state != "idle":
                timeout_at = self._last_progress_t + self.tunables.cycle_timeout_s
                if timeout_at <= t:
                    due.append((timeout_at, "timeout"))
            if not due:
                break
            at, what = min(due)
            if what == "timeout":
                self.trigger("time_out", t=at, t_start=at, label=NO_GESTURE)
                self._last_progress_t = at
            else:
                self._loaded[what] = True
                self._reload_at[what] = None
                self._emit("claw_reloaded", at, claw=what)
        self._t = t

    def _take_part(self, claw: str, t: float) -> None:
        if self._open_credit[claw] is not None:
            self._open_credit[claw] = None  # emptied already, when the agent opened it
        else:
            self._empty_claw(claw, t)

    def _empty_claw(self, claw: str, t: float) -> None:
        self._loaded[claw] = False
        self._reload_at[claw] = t + self.reload_s
        self._emit("claw_emptied", t, claw=claw, reload_at=round(t + self.reload_s, 6))

    def _anomaly(self, code: str, t: float, label: int, state: str, **details: Any) -> None:
        self._cycle_anomalies += 1
        self._emit("anomaly", t, code=code, gesture=GESTURES[label], state=state, **details)

    def _emit(self, kind: str, t: float, **details: Any) -> None:
        self._events.append(AssemblyEvent(kind, float(t), details))

    def _take_events(self) -> list[AssemblyEvent]:
        events, self._events = self._events, []
        return events

    def _reset_cycle(self) -> None:
        self._cycle_start_t = self._t
        self._cycle_gestures: list[str] = []
        self._cycle_states: list[str] = []
        self._cycle_anomalies = 0

    @staticmethod
    def _names(labels: set[int]) -> list[str]:
        return [GESTURES[label] for label in sorted(labels)]


def _as_list(value: Any) -> list:
    if value is None:
        return []
    return list(value) if isinstance(value, (list, tuple)) else [value]


def _expected_by_state() -> dict[str, frozenset[int]]:
    """State -> labels whose trigger has a cycle step (``report_progress``) out of it."""
    label_of = {trig: label for label, trig in TRIGGER_OF_LABEL.items()}
    expected: dict[str, set[int]] = {s: set() for s in STATES}
    for entry in TRANSITIONS:
        if "report_progress" in _as_list(entry.get("after")):
            for source in _as_list(entry["source"]):
                expected[source].add(label_of[entry["trigger"]])
    return {s: frozenset(labels) for s, labels in expected.items()}


_EXPECTED = _expected_by_state()
