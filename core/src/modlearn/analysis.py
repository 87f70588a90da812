"""Metrics of a run beyond success: stage success with confidence intervals, module selection
accuracy against the true opponent, switch latency, false switches, new-module delay."""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a binomial proportion."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def mean_ci95(values: list[float], *, resamples: int = 10_000) -> tuple[float, float]:
    """95% interval of the mean of per-seed values: the percentile bootstrap over the seeds
    (Efron and Tibshirani 1993, ch. 13; seeded, so a summary is reproduced exactly). It stays
    inside the values' range, so an interval of success rates stays inside [0, 1]; a point for
    one seed."""
    x = np.asarray(values, dtype=float)
    if len(x) < 2:
        m = float(x.mean()) if len(x) else float("nan")
        return (m, m)
    rng = np.random.default_rng(0)
    means = x[rng.integers(0, len(x), size=(resamples, len(x)))].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return (float(lo), float(hi))


def expand(selected: list[list[int]]) -> list[int]:
    """Run-length [[module, n], ...] back to one module per step."""
    return [m for m, n in selected for _ in range(n)]


def stage_ranges(records: list[dict[str, Any]]) -> list[tuple[int, int]]:
    """(first, last) trial of each stage present in the records."""
    out: dict[int, list[int]] = {}
    for r in records:
        out.setdefault(int(r["stage"]), []).append(int(r["trial"]))
    return [(min(v), max(v)) for _, v in sorted(out.items())]


def module_assignment(records: list[dict[str, Any]], skip_steps: int = 0) -> dict[int, str]:
    """Map each module to the opponent policy it was selected under most often."""
    votes: dict[int, Counter] = {}
    for r in records:
        for m in expand(r["selected"])[skip_steps:]:
            votes.setdefault(m, Counter())[r["opponent"]] += 1
    return {m: c.most_common(1)[0][0] for m, c in votes.items()}


def selection_accuracy(records: list[dict[str, Any]], skip_steps: int, mapping: dict[int, str]) -> float | None:
    """Fraction of steps (after the first ``skip_steps`` of each trial) whose module maps to the
    true opponent."""
    hit = total = 0
    for r in records:
        for m in expand(r["selected"])[skip_steps:]:
            total += 1
            hit += mapping.get(m) == r["opponent"]
    return hit / total if total else None


def trial_modules(records: list[dict[str, Any]]) -> list[int]:
    """Per trial, the module selected for most of its steps."""
    out = []
    for r in records:
        steps: Counter = Counter()
        for m, n in r["selected"]:
            steps[m] += n
        out.append(steps.most_common(1)[0][0] if steps else -1)
    return out


def trial_selection(records: list[dict[str, Any]]) -> tuple[float | None, bool | None]:
    """Per trial rather than per step: (the fraction of trials whose main module (:func:`trial_modules`)
    maps to the true opponent, each module mapped to the opponent it was the main module for most
    often; whether every opponent has a main module of its own). Unlike the per-step measure after
    the first T steps, short trials count as much as long ones."""
    main = trial_modules(records)
    if not main:
        return None, None
    votes: dict[int, Counter] = {}  # per module: the opponents of the trials it was the main module of
    per_opponent: dict[str, Counter] = {}  # per opponent: the main modules of its trials
    for m, r in zip(main, records, strict=True):
        votes.setdefault(m, Counter())[r["opponent"]] += 1
        per_opponent.setdefault(r["opponent"], Counter())[m] += 1
    mapping = {m: c.most_common(1)[0][0] for m, c in votes.items()}
    accuracy = sum(mapping[m] == r["opponent"] for m, r in zip(main, records, strict=True)) / len(records)
    own = {c.most_common(1)[0][0] for c in per_opponent.values()}
    return accuracy, len(own) == len(per_opponent)


def switch_latencies(records: list[dict[str, Any]], mapping: dict[int, str]) -> list[int]:
    """After each trial whose opponent differs from the previous trial's: the steps until the
    selection first maps to the new opponent (trials where it never does count their length)."""
    out = []
    for prev, r in zip(records, records[1:], strict=False):
        if r["opponent"] == prev["opponent"]:
            continue
        steps = expand(r["selected"])
        hit = next((i for i, m in enumerate(steps) if mapping.get(m) == r["opponent"]), len(steps))
        out.append(hit)
    return out


def false_switches(records: list[dict[str, Any]], mapping: dict[int, str]) -> tuple[int, int]:
    """(switches within a trial to a module that does not map to the true opponent, steps)."""
    count = steps_total = 0
    for r in records:
        steps = expand(r["selected"])
        steps_total += len(steps)
        for a, b in zip(steps, steps[1:], strict=False):
            if a != b and mapping.get(b) != r["opponent"]:
                count += 1
    return count, steps_total


def summarize_run(records: list[dict[str, Any]], *, window: int = 10) -> dict[str, Any]:
    """Per-run figures used by ``modlearn experiment`` and ``modlearn eval``."""
    stages = []
    for first, last in stage_ranges(records):
        rs = [r for r in records if first <= r["trial"] <= last]
        k = sum(r["success"] for r in rs)
        stages.append({"trials": [first, last], "success": k / len(rs), "n": len(rs)})
    last_stage = [r for r in records if r["stage"] == records[-1]["stage"]] if records else []
    # each module stands for the opponent it acted against most, over all its steps: counting only
    # the steps after T would leave out every trial shorter than T (a quick pass) and map a module
    # by its failures
    mapping = module_assignment(last_stage)
    added = [r["trial"] for r in records if r["added_module_at_step"]]
    delay = None
    ranges = stage_ranges(records)
    if len(ranges) > 1:
        later = [t for t in added if t >= ranges[1][0]]
        delay = (later[0] - ranges[1][0]) if later else None
    fs, steps = false_switches(last_stage, mapping)
    lat = switch_latencies(last_stage, mapping)
    trial_acc, split = trial_selection(last_stage)
    half = records[len(records) // 2 :]
    return {
        "stages": stages,
        # over the second half of the trials: without the schedule, the trials of the paper's stage 3
        "second_half": {"trials": [half[0]["trial"], half[-1]["trial"]] if half else None,
                        "success": sum(r["success"] for r in half) / len(half) if half else None},  # fmt: skip
        "final_modules": records[-1]["modules"] if records else 0,
        "modules_added_at_trials": added,
        "new_module_delay_trials": delay,
        "last_stage_selection_accuracy": selection_accuracy(last_stage, window, mapping),
        "last_stage_trial_selection_accuracy": trial_acc,
        "last_stage_module_per_opponent": split,
        "switch_latency_steps_median": float(np.median(lat)) if lat else None,
        "false_switches_per_1e4_steps": 1e4 * fs / steps if steps else None,
        "module_assignment": {str(k): v for k, v in mapping.items()},
    }


def success_curve(records: list[dict[str, Any]], window: int = 50) -> np.ndarray:
    """Success rate over the last ``window`` trials (paper Fig. 7's measure), per trial."""
    x = np.array([float(r["success"]) for r in records])
    if not len(x):
        return x
    c = np.cumsum(np.insert(x, 0, 0.0))
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(0, idx - window)
    return (c[idx] - c[lo]) / (idx - lo)
