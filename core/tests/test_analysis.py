"""The run metrics on hand-made records: per-step and per-trial selection, switches, delay."""

from modlearn.analysis import selection_accuracy, summarize_run, trial_modules, trial_selection


def rec(trial, opponent, selected, stage=0, added=()):
    return {"trial": trial, "opponent": opponent, "selected": selected, "stage": stage, "success": True,
            "modules": 2, "added_module_at_step": list(added)}  # fmt: skip


def test_trial_selection_counts_short_trials_that_the_step_measure_skips():
    # module 0 acts in every trial; the right-blocker's trials are long, the left-blocker's short
    records = [rec(t, "right", [[0, 40]]) for t in range(0, 10, 2)] + [rec(t, "left", [[0, 8]]) for t in range(1, 10, 2)]
    assert selection_accuracy(records, 10, {0: "right"}) == 1.0  # only the long trials have steps after T
    accuracy, split = trial_selection(records)
    assert accuracy == 0.5 and split is False


def test_trial_selection_with_a_module_per_opponent():
    records = [rec(0, "right", [[0, 3], [1, 2]]), rec(1, "left", [[1, 9]]), rec(2, "left", [[0, 2], [1, 3]]),
               rec(3, "right", [[0, 6]])]  # fmt: skip
    assert trial_modules(records) == [0, 1, 1, 0]
    assert trial_selection(records) == (1.0, True)
    assert trial_selection([]) == (None, None)


def test_summarize_run_reports_both_selection_measures_and_the_new_module_delay():
    records = [rec(t, "right", [[0, 20]]) for t in range(4)]
    records += [rec(4, "left", [[0, 5], [1, 15]], stage=1, added=[5]), rec(5, "left", [[1, 20]], stage=1)]
    s = summarize_run(records, window=2)
    assert s["new_module_delay_trials"] == 0 and s["modules_added_at_trials"] == [4]
    assert s["last_stage_trial_selection_accuracy"] == 1.0 and s["last_stage_module_per_opponent"] is True
    assert s["last_stage_selection_accuracy"] == 1.0


def test_modules_are_mapped_by_all_their_steps_and_scored_after_the_first_t():
    # module 0 passes quickly against "right" (short trials) and lingers in long "left" trials
    # before module 1 takes over; module 1 acts only against "left"
    records = [rec(t, "right", [[0, 8]]) for t in range(10)]  # 80 steps against "right"
    records += [rec(t, "left", [[0, 12], [1, 20]]) for t in range(10, 16)]  # 72 of module 0 against "left"
    s = summarize_run(records, window=10)
    assert s["module_assignment"] == {"0": "right", "1": "left"}
    # after T = 10: the left trials' 2 steps of module 0 are wrong, their 20 of module 1 right (a
    # mapping by the steps after T alone would have mapped module 0 to "left" and scored 1.0)
    assert s["last_stage_selection_accuracy"] == 20 / 22
