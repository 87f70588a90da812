"""Issue 20, items 2 and 3: the gate's signals recorded per step, ``modlearn plot --switching``,
and plots and intervals that do not mislead (bands and intervals inside [0, 1], the partial
window and the stage boundaries marked)."""

import json

import numpy as np
import pytest
import yaml
from conftest import TOY_CONFIG
from hypothesis import given, settings
from hypothesis import strategies as st
from modlearn.analysis import (
    CI_BOOTSTRAP,
    CI_STUDENT,
    CI_WILSON,
    band_ci95,
    parse_trial_range,
    success_ci95,
    switching_trace,
    window_counts,
)
from modlearn.config import validate_config
from modlearn.learner import ModularAgent
from modlearn.training import read_metrics, signal_rows, train
from typer.testing import CliRunner

pytest.importorskip("matplotlib")
pytest.importorskip("scipy")


@pytest.fixture
def toy_run(tmp_path, toy_registry):
    """A toy run (70 trials, a module added at the switch) and every gate decision's signal."""
    decisions: list[np.ndarray] = []
    original = ModularAgent.observe

    def observe(self, *args):
        if not getattr(self.gate, "_recorded", False):  # wrap this agent's gate once
            step = self.gate.step

            def recorded(observation):
                decision = step(observation)
                decisions.append(np.array(decision.signal, dtype=float))
                return decision

            self.gate.step, self.gate._recorded = recorded, True
        res = original(self, *args)
        assert np.array_equal(res.signal, decisions[-1])  # StepResult.signal is the gate's signal
        assert res.signal is not decisions[-1] and res.signal.dtype == np.float64
        return res

    mp = pytest.MonkeyPatch()
    mp.setattr(ModularAgent, "observe", observe)
    try:
        cfg = validate_config(yaml.safe_load(TOY_CONFIG), toy_registry)
        run = train(cfg, run_dir=tmp_path / "run")
    finally:
        mp.undo()
    return run.directory, decisions


def test_each_step_records_one_value_per_module_equal_to_the_gates_signal(toy_run):
    run_dir, decisions = toy_run
    recs = read_metrics(run_dir)
    rows = [row for r in recs for row in r["signals"]]
    assert len(rows) == len(decisions) == sum(r["steps"] for r in recs)
    for row, sig in zip(rows, decisions, strict=True):
        assert row == np.round(sig, 4).tolist()
    added = [r for r in recs if r["added_module_at_step"]]
    assert added, "the toy run adds a module"
    for r in recs:
        assert len(r["signals"]) == r["steps"]
        # one value per module the gate decided among: at the step a module is added, the modules before it
        widths = {len(row) for row in r["signals"]}
        assert widths <= {r["modules"], r["modules"] - 1}
        for step in r["added_module_at_step"]:
            assert len(r["signals"][step - 1]) == r["modules"] - 1 and len(r["signals"][step]) == r["modules"]


def test_signal_rows_round_keep_widths_and_write_no_infinity():
    rows = signal_rows([np.array([1.23456, 2.0]), np.array([-np.inf, 0.5]), np.array([1.0, 2.0, np.nan])])
    assert rows == [[1.2346, 2.0], [None, 0.5], [1.0, 2.0, None]]
    json.loads(json.dumps(rows, allow_nan=False))


def _signal_rows_by_vstack(signals):
    """signal_rows as it was before issue 19's last speed-up (np.vstack per run of equal widths)."""
    rows, i = [], 0
    while i < len(signals):
        j = i + 1
        while j < len(signals) and len(signals[j]) == len(signals[i]):
            j += 1
        m = np.round(np.vstack(signals[i:j]), 4)
        ok = np.isfinite(m)
        rows += m.tolist() if ok.all() else np.where(ok, m, None).tolist()
        i = j
    return rows


@settings(max_examples=100, deadline=None)
@given(st.lists(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=0, max_size=3)
                .map(lambda v: np.array(v, dtype=float)), max_size=12))  # fmt: skip
def test_signal_rows_are_those_of_vstack(signals):
    got, want = signal_rows(signals), _signal_rows_by_vstack(signals)
    assert json.dumps(got) == json.dumps(want)


def test_plot_switching_writes_a_png_and_refuses_bad_ranges(toy_run, tmp_path):
    from modlearn.cli import app

    run_dir, _ = toy_run
    runner = CliRunner()
    out = tmp_path / "sw.png"
    res = runner.invoke(app, ["plot", str(run_dir), "--switching", "--trials", "18:24", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "trials 18-23" in res.output
    for bad, says in (("24:18", "empty range"), ("x:3", "not a range of trials"), ("500:", "the run has trials 0-69"),
                      ("7", "not a range of trials")):  # fmt: skip
        res = runner.invoke(app, ["plot", str(run_dir), "--switching", "--trials", bad, "--out", str(tmp_path / "b.png")])
        assert res.exit_code == 2 and says in res.output and "Traceback" not in res.output, res.output
        assert res.output.count("\n") == 1  # one message
    assert not (tmp_path / "b.png").exists()
    res = runner.invoke(app, ["plot", str(run_dir), "--trials", "1:3"])
    assert res.exit_code == 2 and "--switching" in res.output


def test_switching_trace_needs_recorded_signals(toy_run):
    recs = read_metrics(toy_run[0])
    tr = switching_trace(recs, 18, 24)
    assert tr.trials == list(range(18, 24)) and tr.signal.shape[0] == len(tr.selected) == tr.trial_start[-1]
    old = [{k: v for k, v in r.items() if k != "signals"} for r in recs]
    with pytest.raises(ValueError, match="trial 18 has no 'signals'"):
        switching_trace(old, 18, 24)


@settings(max_examples=80, deadline=None)
@given(st.text(alphabet="0123456789:- x", max_size=8), st.integers(1, 2000))
def test_trial_ranges_parse_to_a_slice_of_the_run_or_say_why_not(text, n):
    try:
        a, b = parse_trial_range(text, n)
    except ValueError as exc:
        assert repr(text) in str(exc)
    else:
        assert 0 <= a < b <= n


rates = st.floats(0.0, 1.0, allow_nan=False)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(rates, st.integers(1, 500)), min_size=1, max_size=25))
def test_success_intervals_stay_inside_0_1_for_one_two_and_many_seeds(seeds):
    values = [round(p * n) / n for p, n in seeds]
    lo, hi, method = success_ci95(values, [n for _, n in seeds])
    assert 0.0 <= lo <= hi <= 1.0
    assert lo - 1e-9 <= float(np.mean(values)) <= hi + 1e-9
    assert method == (CI_WILSON if len(seeds) == 1 else CI_STUDENT if len(seeds) < 5 else CI_BOOTSTRAP)


def test_two_seeds_get_more_than_their_range():
    lo, hi, method = success_ci95([0.6, 0.9], [250, 250])
    assert method == CI_STUDENT and lo < 0.6 and hi == 1.0  # t with 1 degree of freedom: wide, cut at 1
    lo, hi, _ = success_ci95([0.95], [250])  # one seed: its own trials' Wilson interval
    assert 0.9 < lo < 0.95 < hi < 1.0


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 12), st.integers(1, 40), st.integers(1, 60), st.randoms(use_true_random=False))
def test_bands_stay_inside_0_1(n_seeds, n_trials, window, rnd):
    outcomes = np.array([[rnd.random() < 0.5 for _ in range(n_trials)] for _ in range(n_seeds)], dtype=float)
    counts = window_counts(n_trials, window)
    c = np.cumsum(np.pad(outcomes, ((0, 0), (1, 0))), axis=1)
    idx = np.arange(1, n_trials + 1)
    curves = (c[:, idx] - c[:, idx - counts]) / counts
    lo, hi, _ = band_ci95(curves, counts)
    assert lo.shape == hi.shape == (n_trials,)
    assert np.all(0.0 <= lo) and np.all(lo <= hi + 1e-12) and np.all(hi <= 1.0)


def test_the_success_plot_marks_the_partial_window_and_the_stages(toy_run, tmp_path):
    from modlearn.plots import plot_curves

    run_dir, _ = toy_run
    fig = plot_curves({"toy": [run_dir]}, tmp_path / "s.png", window=10)
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"
    ax = fig.axes[0]
    solid = next(line for line in ax.get_lines() if line.get_label() == "toy (n=1)")
    assert np.isnan(solid.get_ydata()[:9]).all() and not np.isnan(solid.get_ydata()[9:]).any()
    dotted = [line for line in ax.get_lines() if line.get_linestyle() == ":"]
    assert len(dotted) == 1 and len(dotted[0].get_xdata()) == 10  # trials 0-9: up to the first full window
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("partial window (< 10 trials)" in t for t in labels)
    assert any(t.startswith("band: 95% interval, Wilson") for t in labels)
    stage_lines = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
    assert [line.get_xdata()[0] for line in stage_lines] == [19.5, 39.5]  # the toy schedule's stages start at 20, 40
    assert {t.get_text() for t in ax.texts} == {"stage 2", "stage 3"}


def test_many_conditions_get_distinct_styles():
    from modlearn.plots import condition_styles

    names = [f"c{i}" for i in range(25)]
    styles = condition_styles(names)
    assert len(set(styles.values())) == 25
