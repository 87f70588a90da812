"""The experiment summaries' statistics: the bootstrap interval of a mean over seeds and the
success over the second half of a run."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from modlearn.analysis import mean_ci95, summarize_run

rates = st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=2, max_size=30)


@settings(max_examples=80, deadline=None)
@given(rates)
def test_the_interval_of_success_rates_stays_inside_their_range_and_holds_the_mean(values):
    lo, hi = mean_ci95(values)
    assert min(values) - 1e-12 <= lo <= hi <= max(values) + 1e-12
    assert 0.0 <= lo and hi <= 1.0
    assert lo - 1e-9 <= float(np.mean(values)) <= hi + 1e-9
    assert mean_ci95(values) == (lo, hi)  # seeded: a summary is reproduced exactly


def test_the_interval_narrows_with_more_seeds_and_is_a_point_for_one():
    assert mean_ci95([0.7]) == (0.7, 0.7)
    assert mean_ci95([0.5, 0.5, 0.5]) == (0.5, 0.5)
    few = mean_ci95([0.0, 1.0] * 5)
    many = mean_ci95([0.0, 1.0] * 50)
    assert many[1] - many[0] < few[1] - few[0]
    # the mean of 10 coin flips of a fair coin: close to the normal interval, +-1.96 * 0.5 / sqrt(10) * sqrt(9/10)
    assert abs((few[1] - few[0]) / 2 - 1.96 * 0.5 / np.sqrt(10)) < 0.05


def test_the_second_half_is_the_success_over_the_last_half_of_the_trials():
    records = [{"trial": t, "stage": 0, "success": t >= 3, "selected": [[0, 1]], "opponent": "a", "modules": 1,
                "added_module_at_step": []} for t in range(8)]  # fmt: skip
    half = summarize_run(records)["second_half"]
    assert half == {"trials": [4, 7], "success": 1.0}
    records[5]["success"] = False
    assert summarize_run(records)["second_half"]["success"] == 0.75
