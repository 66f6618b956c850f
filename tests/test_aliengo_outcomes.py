"""The planner outcomes' bookkeeping that needs no solver: the overlap of successes and the failure modes."""

from __future__ import annotations

import numpy as np
import pytest

from cacto_envs.tasks.aliengo import outcomes


def test_overlap_counts_rooms_by_hand():
    a = np.array([True, True, False, False, True])
    b = np.array([True, False, True, False, False])
    c = np.array([False, False, False, False, True])
    o = outcomes.overlap({"a": a, "b": b, "c": c})
    assert o["any_rate"] == pytest.approx(4 / 5)  # room 3 is nobody's
    assert o["all_rate"] == 0.0
    assert o["only"] == {"a": 1, "b": 1, "c": 0}  # room 1 is a's alone, room 2 b's; room 4 is a's and c's
    assert o["without"]["a without b"] == 2 and o["without"]["b without a"] == 1
    assert o["without"]["c without a"] == 0 and o["without"]["a without c"] == 2
    assert o["per_room"]["b"] == [True, False, True, False, False]


@pytest.mark.parametrize(
    "bad",
    [{}, {"a": np.ones(3, bool), "b": np.ones(4, bool)}, {"a": np.ones(3)}, {"a": np.ones((2, 3), bool)}],
)
def test_overlap_rejects_bad_input(bad):
    with pytest.raises(ValueError, match="overlap"):
        outcomes.overlap(bad)


def test_summary_separates_stopping_short_from_collisions_and_falls():
    o = outcomes.Outcome(
        success=np.array([True, False, False, False]),
        reached=np.array([True, False, False, False]),
        collided=np.array([False, True, False, False]),
        fell=np.array([False, False, True, False]),
        phases_to_target=np.array([3, -1, -1, -1]),
        final_distance=np.array([0.0, 1.0, 2.0, 3.0]),
    )
    s = o.summary()
    assert s["stopped_short_rate"] == pytest.approx(0.25)  # only the last room simply did not get there
    assert s["success_rate"] == pytest.approx(0.25) and s["collision_rate"] == pytest.approx(0.25)
