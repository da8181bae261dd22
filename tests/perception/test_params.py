"""PerceptionParams: one home for the perceiver's tunables, validated with one-line errors."""

import dataclasses
import math

import pytest

from agent.config import load_config
from agent.perception import Perceiver, PerceptionParams


def test_from_config_takes_the_configs_values_and_the_defaults_for_the_rest():
    cfg = load_config()
    pc = dataclasses.replace(cfg.perception, jump_limit_mm=45, hand_far_fraction=0.08)
    p = PerceptionParams.from_config(dataclasses.replace(cfg, perception=pc))
    assert p.jump_limit_mm == 45 and p.hand_far_fraction == 0.08
    assert p.hand_gate_m == PerceptionParams().hand_gate_m
    # a CellConfig and its PerceptionConfig give the same parameters
    assert PerceptionParams.from_config(pc) == p
    # the perceiver's default is the config's
    assert Perceiver(cfg).params == PerceptionParams.from_config(cfg)


def test_a_config_key_that_is_no_parameter_is_named():
    @dataclasses.dataclass(frozen=True)
    class Odd:
        jump_limit_mm: int = 60
        hand_size_m: float = 0.1

    with pytest.raises(ValueError, match=r"^perception\.hand_size_m: not a perception parameter$"):
        PerceptionParams.from_config(Odd())


@pytest.mark.parametrize(
    "changes, message",
    [
        (
            {"hand_strategy": "nearest"},
            "perception.hand_strategy: must be one of per_side, paper, got 'nearest'",
        ),
        ({"hand_tip_fraction": 0.0}, "perception.hand_tip_fraction: must be within (0, 1], got 0.0"),
        ({"step_weight_mm_per_px": -1}, "perception.step_weight_mm_per_px: must be within [0, inf], got -1"),
        ({"step_weight_mm_per_px": 2.5}, "perception.step_weight_mm_per_px: must be an integer, got 2.5"),
        ({"hand_core_radius_m": 0.0}, "perception.hand_core_radius_m: must be within (0, inf], got 0.0"),
        ({"hand_core_radius_m": math.nan}, "perception.hand_core_radius_m: must be finite, got nan"),
        ({"hand_max_behind_head_m": math.inf}, "perception.hand_max_behind_head_m: must be finite, got inf"),
        (
            {"hand_min_geodesic_share": 1.0},
            "perception.hand_min_geodesic_share: must be within (0, 1), got 1.0",
        ),
        ({"support_min_neighbours": 9}, "perception.support_min_neighbours: must be within [0, 8], got 9"),
        ({"velocity_gate": 0}, "perception.velocity_gate: must be true or false, got 0"),
        ({"hand_gate_m": "0.1"}, "perception.hand_gate_m: must be a number, got '0.1'"),
        ({"jump_limit_mm": True}, "perception.jump_limit_mm: must be an integer, got True"),
    ],
)
def test_a_bad_value_is_refused_in_one_line_naming_field_value_and_bound(changes, message):
    with pytest.raises(ValueError) as e:
        dataclasses.replace(PerceptionParams(), **changes)
    assert str(e.value) == message and "\n" not in str(e.value)


def test_every_field_has_a_bound_or_is_a_switch_or_a_choice():
    # a new tunable gets its validation with it: a numeric field without bounds must be a
    # signed quantity on purpose (heights and offsets that may be negative)
    signed = {
        "head_min_above_bench_m",
        "head_max_over_bench_m",
        "side_below_shoulder_m",
        "hand_core_edge_low_m",
        "hand_max_behind_head_m",
    }
    for f in dataclasses.fields(PerceptionParams):
        if isinstance(f.default, (bool, str)):
            continue
        has_bound = f.metadata["lo"] is not None or f.metadata["hi"] is not None
        assert has_bound or f.name in signed, f.name


def test_switches_are_fields_not_sentinel_values():
    p = PerceptionParams()
    switches = [f.name for f in dataclasses.fields(p) if isinstance(f.default, bool)]
    assert switches == [
        "penalised_jumps",
        "bent_over_step",
        "upright_step",
        "climb_sides",
        "body_scale",
        "hand_core",
        "hand_core_border_inside",
        "hand_core_step_edges",
        "behind_head_limit",
        "hand_band",
        "short_arm_rule",
        "velocity_gate",
        "arm_labels_decide",
    ]
    # every rule is on by default but the three the bundled model has not been trained with
    candidates = {"upright_step", "hand_band", "climb_sides"}
    assert all(getattr(p, s) for s in switches if s not in candidates)
    assert not any(getattr(p, s) for s in candidates)
    assert p.geodesic_jumps_mm == (p.max_jump_mm, p.jump_penalty_mm)
    assert dataclasses.replace(p, penalised_jumps=False).geodesic_jumps_mm == (0, 0)


def test_every_tunable_is_documented_with_its_default():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "perception.md").read_text(encoding="utf-8")
    rows = {}
    for line in doc.splitlines():
        if line.startswith("| `"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[cells[0].strip("`")] = cells[1]
    for f in dataclasses.fields(PerceptionParams):
        assert f.name in rows, f"docs/perception.md: no row for {f.name}"
        shown = rows[f.name]
        default = f.default
        if isinstance(default, bool):
            assert shown == str(default).lower(), f.name
        elif isinstance(default, str):
            assert shown == default, f.name
        else:
            assert float(shown) == default, f.name
