"""The names of labels, shared by the status line, the labels files, the metrics and the export."""

import numpy as np
import pytest

from agent import GESTURES
from agent.records import MAX_LABEL, gesture_name


def test_assembly_gestures_keep_the_cells_names():
    assert [gesture_name(i) for i in range(len(GESTURES))] == list(GESTURES)


def test_added_gestures_are_named_up_to_the_highest_label():
    assert [gesture_name(i) for i in range(len(GESTURES), MAX_LABEL + 1)] == [
        f"G{i}" for i in range(len(GESTURES), MAX_LABEL + 1)
    ]
    assert gesture_name(np.int64(6)) == "G6"


@pytest.mark.parametrize("junk", [-1, MAX_LABEL + 1, True, 2.0, "G2", None])
def test_anything_else_is_no_name(junk):
    assert gesture_name(junk) == "?"
