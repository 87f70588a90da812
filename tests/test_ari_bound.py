"""benchmarks/ari_bound.py's ideal gate on hand-made cases: blind opponents are read from the opening
measurements, a blind trial takes the module of the trial before, and the ARI follows."""

from __future__ import annotations

import runpy
from pathlib import Path
from types import SimpleNamespace

import pytest
from sklearn.metrics import adjusted_rand_score

ROOT = Path(__file__).resolve().parents[1]
bound = SimpleNamespace(**runpy.run_path(str(ROOT / "benchmarks" / "ari_bound.py")))


def test_blind_opponents_are_those_that_end_the_trial_before_the_state_changes():
    views = {"opening": {"a": {"first_change_step": 4, "outcome": "none"},
                         "b": {"first_change_step": None, "outcome": "intercepted"},
                         "c": {"first_change_step": None, "outcome": "none"}}}  # fmt: skip
    assert bound.blind_opponents(views) == ["b"]  # c's trial goes on (no change, no end)


def test_a_blind_trial_keeps_the_module_of_the_trial_before():
    ops = ["a", "b", "b", "c", "b", "a"]
    assert bound.ideal_modules(ops, {"b"}) == ["a", "a", "a", "c", "c", "a"]
    assert bound.ideal_modules(["b", "a"], {"b"}) == ["b", "a"]  # nothing before: its own


def test_the_ari_of_the_ideal_gate_by_hand():
    ops = ["a", "b", "a", "b"]
    ideal = bound.ideal_modules(ops, {"b"})  # one module for all four trials
    assert adjusted_rand_score(ops, ideal) == pytest.approx(0.0)
    assert adjusted_rand_score(ops, bound.ideal_modules(ops, set())) == pytest.approx(1.0)
