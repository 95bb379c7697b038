"""Table 6.1's measures on hand-computed cases."""

import numpy as np
import pytest

from gridjax import metrics


def test_measures_of_a_small_hand_computed_point():
    steps = np.array([[10, 6, 4, 4],
                      [20, 8, 6, 2]])
    summary = metrics.summarise(steps, optimal=[3, 2], cap=20)
    assert summary["average_time"] == pytest.approx(60 / 8)
    # Learning curve 15, 7, 5, 3: best 3, first reached at episode 4.
    assert summary["best_performance"] == 3 and summary["episodes_to_best"] == 4
    # Per trial: bests 4 (first at episode 3) and 2 (episode 4).
    assert summary["trial_best_performance"] == 3
    assert summary["trial_episodes_to_best"] == 3.5
    assert summary["optimal_distance"] == 2.5
    assert summary["capped_share"] == 1 / 8
    low, high = summary["average_time_ci"]
    # Trial means 6 and 9: sd 2.1213, half-width 1.96 * 2.1213 / sqrt(2) = 2.94.
    assert (low, high) == pytest.approx((7.5 - 2.9399, 7.5 + 2.9399), abs=1e-3)


def test_ties_take_the_first_episode():
    summary = metrics.summarise([[5, 3, 3, 3]], optimal=[3])
    assert summary["episodes_to_best"] == 2 and summary["trial_episodes_to_best"] == 2
    assert np.isnan(summary["average_time_ci"][0])


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match=r"steps: expected \[trials, episodes\]"):
        metrics.summarise([1, 2, 3], optimal=[1])
