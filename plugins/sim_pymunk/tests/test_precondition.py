"""The precondition of the whole experiment: the two opponent policies change what works, and
they change the transitions the passer observes."""

from __future__ import annotations

from collections import Counter, defaultdict

import numpy as np
from modlearn_sim_pymunk import PassingEnv
from modlearn_sim_pymunk.scripted import ScriptedPasser, run_trials

TRIALS = 40


def success_rate(side: str, policy: str, seed: int = 0) -> float:
    env = PassingEnv(hold_action=False)
    outcomes = run_trials(env, ScriptedPasser(side, epsilon=0.1, seed=seed), policy, TRIALS, seed=seed)
    return sum(o.is_success for o in outcomes) / TRIALS


def test_passing_to_the_free_side_beats_the_defended_side() -> None:
    rates = {(side, policy): success_rate(side, policy) for side in ("left", "right")
             for policy in ("block_left", "block_right")}  # fmt: skip
    print(f"\nscripted passer success rates (10% random actions, {TRIALS} trials each):")
    for (side, policy), rate in rates.items():
        print(f"  pass {side:5s} vs {policy:11s}: {rate:.0%}")
    for policy, free, defended in (("block_left", "right", "left"), ("block_right", "left", "right")):
        assert rates[(free, policy)] - rates[(defended, policy)] >= 0.10


def transitions(policy: str, seeds: range) -> dict[tuple[int, int], Counter]:
    env = PassingEnv()
    out: dict[tuple[int, int], Counter] = defaultdict(Counter)
    for k in seeds:
        log: list = []
        run_trials(env, ScriptedPasser("left" if k % 2 else "right", epsilon=0.3, seed=k), policy, 1, seed=k,
                   transitions=log)  # fmt: skip
        for s, a, s2 in log:
            out[(s, a)][s2] += 1
    return out


def mean_tv(p: dict, q: dict, min_visits: int = 3) -> tuple[float, int]:
    """Mean total-variation distance of P(s'|s,a) over the (s, a) both visited often enough."""
    dists = []
    for key in p.keys() & q.keys():
        a, b = p[key], q[key]
        na, nb = sum(a.values()), sum(b.values())
        if na >= min_visits and nb >= min_visits:
            dists.append(0.5 * sum(abs(a[s] / na - b[s] / nb) for s in a.keys() | b.keys()))
    return (float(np.mean(dists)) if dists else 0.0), len(dists)


def surprise(model: dict, data: dict) -> float:
    """Share of ``data``'s transitions from (s, a) pairs ``model`` knows that go to a successor the
    model never saw there: how often one opponent's statistics are contradicted by another's."""
    seen = new = 0
    for key, succ in data.items():
        if key in model:
            for s2, c in succ.items():
                seen += c
                new += c * (s2 not in model[key])
    return new / max(seen, 1)


def coverage(model: dict, data: dict) -> float:
    """Share of ``data``'s transitions whose (s, a) ``model`` knows."""
    total = sum(sum(v.values()) for v in data.values())
    return sum(sum(v.values()) for k, v in data.items() if k in model) / max(total, 1)


def test_transition_statistics_differ_between_the_blockers() -> None:
    left_a, left_b = transitions("block_left", range(0, 60)), transitions("block_left", range(60, 120))
    right = transitions("block_right", range(60, 120))
    within, n_within = mean_tv(left_a, left_b)
    across, n_across = mean_tv(left_a, right)
    opp_bins = {}
    for name, table in (("block_left", left_a), ("block_right", right)):
        hist = np.zeros(8)
        for (s, _), succ in table.items():
            hist[(s // 64) % 8] += sum(succ.values())
        opp_bins[name] = hist / hist.sum()
    same, other = surprise(left_a, left_b), surprise(left_a, right)
    cov_same, cov_other = coverage(left_a, left_b), coverage(left_a, right)
    print(f"\nmean TV of P(s'|s,a): block_left vs block_left {within:.3f} ({n_within} pairs), "
          f"block_left vs block_right {across:.3f} ({n_across} pairs)")  # fmt: skip
    print(f"unseen successors of known (s, a) under block_left counts: held-out block_left {same:.2f}, "
          f"block_right {other:.2f}")  # fmt: skip
    print(f"transitions from (s, a) known to block_left counts: block_left {cov_same:.2f}, block_right {cov_other:.2f}")
    print("opponent-angle bin histogram:", {k: np.round(v, 2).tolist() for k, v in opp_bins.items()})
    assert 0.5 * np.abs(opp_bins["block_left"] - opp_bins["block_right"]).sum() > 0.2
    assert other > same + 0.05
    assert cov_other < cov_same - 0.2
