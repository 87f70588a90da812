"""Benchmark of predictor ``counts``: per-call cost of ``score()`` (the learner's one call per
module per step) and of size-1 queries, the per-trial update and planning model, and memory per
stored transition.

The last line printed is one JSON object. Usage: ``python benchmarks/bench_predictor_counts.py``.
"""

from __future__ import annotations

import gc
import json
import statistics
import sys
import time
import tracemalloc

import numpy as np
from modlearn import Transition
from modlearn_predictor_counts import CountsPredictor

S, A = 61_952, 27


def per_call_us(f, n: int = 20000) -> float:
    best = []
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(n):
            f()
        best.append((time.perf_counter() - t) / n * 1e6)
    return statistics.median(best)


def trials(rng, n_trials: int, length: int = 200, n_local: int = 3):
    """Trajectories with local dynamics: each action moves the state by a few indices."""
    for _ in range(n_trials):
        s = np.empty(length, np.int64)
        s[0] = rng.integers(S)
        a = rng.integers(0, A, length)
        step = (a % 9 - 4) * 7 + rng.integers(-n_local, n_local + 1, length)
        s2 = np.empty(length, np.int64)
        for i in range(length):
            s2[i] = (s[i] + step[i]) % S
            if i + 1 < length:
                s[i + 1] = s2[i]
        term = np.zeros(length, bool)
        term[-1] = True
        r = term.astype(float) * rng.integers(0, 2)
        yield s, a, s2, r, term


def main() -> None:
    rng = np.random.default_rng(0)
    # load the compiled kernels (update, planning model, score) on a throwaway predictor first, so that
    # the measured memory is the tables', not numba's
    warm = CountsPredictor(CountsPredictor.Config(), n_states=S, n_actions=A, seed=1)
    warm.update(*next(trials(np.random.default_rng(1), 1)))
    warm.planning_model()
    del warm
    gc.collect()
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    pred = CountsPredictor(CountsPredictor.Config(), n_states=S, n_actions=A, seed=0)
    upd = []
    for k, tr in enumerate(trials(rng, 1000)):
        t = time.perf_counter()
        pred.update(*tr)
        pred.planning_model()
        if k >= 900:
            upd.append((time.perf_counter() - t) * 1e3)
    gc.collect()
    after = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    parts = pred.nbytes()
    m = pred.planning_model()
    n = pred.n_transitions
    bytes_per = (after - before) / n
    print(f"{n} transitions, {m.n_rows} rows, {len(m.prob)} edges; traced memory {(after - before) / 1e6:.1f} MB "
          f"= {bytes_per:.0f} B per transition (log {parts['log_used'] / n:.0f} B, tables {parts['tables'] / n:.0f} B, "
          f"model cache {parts['model_cache'] / n:.0f} B)", file=sys.stderr)  # fmt: skip
    log = pred.experience()
    i = len(log["s"]) // 2
    s1, a1, s21 = (
        log["s"][i : i + 1].astype(np.int64),
        log["a"][i : i + 1].astype(np.int64),
        log["s2"][i : i + 1].astype(np.int64),
    )
    unseen = (np.array([5]), np.array([3]), np.array([6]))
    seen_t = Transition(int(s1[0]), int(a1[0]), int(s21[0]), float(log["r"][i]), bool(log["term"][i]))
    score_us = per_call_us(lambda: pred.score(seen_t))
    score_unseen_us = per_call_us(lambda: pred.score(Transition(5, 3, 6, 0.0, False)))
    prob_us = per_call_us(lambda: pred.prob(s1, a1, s21))
    prob_unseen_us = per_call_us(lambda: pred.prob(*unseen))
    visits_us = per_call_us(lambda: pred.visits(s1, a1))
    qs = rng.integers(0, S, 300), rng.integers(0, A, 300), rng.integers(0, S, 300)
    batch300_us = per_call_us(lambda: pred.prob(*qs), 2000)
    result = {
        "transitions": n,
        "rows": m.n_rows,
        "edges": int(len(m.prob)),
        "score_us": round(score_us, 2),
        "score_unseen_us": round(score_unseen_us, 2),
        "prob_size1_us": round(prob_us, 2),
        "prob_size1_unseen_us": round(prob_unseen_us, 2),
        "visits_size1_us": round(visits_us, 2),
        "prob_batch300_us": round(batch300_us, 1),
        "update_plus_planning_model_ms": round(statistics.median(upd), 3),
        "bytes_per_transition_total": round(bytes_per, 1),
        "bytes_per_transition_log": round(parts["log_used"] / n, 1),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
