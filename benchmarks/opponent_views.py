"""What the paper's state shows of each opponent policy (docs/results-beyond.md, "What the state
shows of an opponent"): a learner that tells opponents apart by their transitions can only tell
apart those whose transitions differ in the discrete state.

Two measurements on the pymunk passing task (default geometry, real pymunk):

* **The opening**: from each opponent's start, hold the stop (action 13, what ``agent.opening``
  holds) for up to ``--hold`` steps; per opponent, the opponent's angle bin (the state's ``opp``
  component) at each step, the step at which the state first changes, and how the trial ended.
* **Pairs under the same actions**: for each pair of opponents, ``--trials`` trials from the same
  reset seed with the same actions (the opening as the agent holds it: the stop until the state
  changes, at most ``--opening`` steps; then uniformly random actions from a seeded generator, the
  same sequence for both opponents of a pair); per pair, the share of trials in which
  the two state sequences (with the terminal flag) stay identical until one trial ends, and the
  median step at which they first differ (1 is the first transition).

    python benchmarks/opponent_views.py [--trials 200] [--hold 8] [--opening 6] [--out docs/opponent_views_summary.json]

Prints markdown tables and, last, one JSON object (``--out``: also written to that file).
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
from modlearn_sim_pymunk import PassingEnv
from modlearn_sim_pymunk.spaces import decode_state

OPPONENTS = ("block_left", "block_right", "mark_left", "mark_right", "mark_passer", "chase_ball", "stand_still")
STOP = 13  # action (0, 0, 0)


def opening(env: PassingEnv, opponent: str, hold: int, seed: int) -> dict[str, Any]:
    """Hold the stop from the start: the opponent's angle bin per step, the first step that changed
    the state (None: none did) and the outcome (``none`` if the trial went on)."""
    state, _ = env.reset(seed=seed, options={"opponent_policy": opponent})
    bins, first_change, outcome = [decode_state(state).opp], None, "none"
    for step in range(1, hold + 1):
        nxt, _r, terminated, truncated, info = env.step(STOP)
        bins.append(decode_state(nxt).opp)
        if first_change is None and nxt != state:
            first_change = step
        state = nxt
        if terminated or truncated:
            outcome = info.get("outcome_detail") or str(info["outcome"])
            break
    return {"opp_bins": bins, "first_change_step": first_change, "outcome": outcome}


def trajectory(env: PassingEnv, opponent: str, seed: int, opening_steps: int,
               actions: np.ndarray) -> list[tuple[int, bool]]:  # fmt: skip
    """(state, terminal) after each step: the stop until the state changes (at most
    ``opening_steps``, as ``agent.opening`` holds it), then ``actions`` until the trial ends."""
    state, _ = env.reset(seed=seed, options={"opponent_policy": opponent})
    out, held, todo = [], 0, iter(actions.tolist())
    while True:
        a = STOP if held < opening_steps else next(todo)
        nxt, _r, terminated, truncated, _info = env.step(int(a))
        out.append((int(nxt), bool(terminated)))
        held = held + 1 if held < opening_steps and nxt == state else opening_steps
        state = nxt
        if terminated or truncated:
            return out


def first_difference(a: list[tuple[int, bool]], b: list[tuple[int, bool]]) -> int | None:
    """The first step (1-based) at which the two sequences differ, None if one is a prefix of the other."""
    return next((i + 1 for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y), None)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200, help="trials per pair of opponents")
    ap.add_argument("--hold", type=int, default=8, help="steps of the held stop (the opening)")
    ap.add_argument("--opening", type=int, default=6, help="the opening's most steps in the pairs' trials "
                    "(agent.opening.max_steps)")
    ap.add_argument("--out", type=Path, help="also write the JSON object to this file")
    args = ap.parse_args()
    env = PassingEnv()
    open_rows = {}
    print(f"| opponent | its angle bin, holding the stop (start, then per step) | first change of state | outcome |\n"
          "|---|---|---|---|")  # fmt: skip
    for name in OPPONENTS:
        runs = [opening(env, name, args.hold, seed) for seed in range(20)]
        row = runs[0]
        same = sum(r == row for r in runs)
        open_rows[name] = {**row, "same_in_starts": same}
        print(f"| `{name}` | {' '.join(map(str, row['opp_bins']))} | "
              f"{row['first_change_step'] if row['first_change_step'] else 'none'} | {row['outcome']} |")
    print(f"\n(each row: the same in {min(r['same_in_starts'] for r in open_rows.values())} or more of 20 reset seeds)\n")
    rng = np.random.default_rng(0)
    plans = [(int(rng.integers(2**31)), rng.integers(0, 27, size=env.config.max_frames)) for _ in range(args.trials)]  # a step is >= 1 frame
    pairs = {}
    print("| pair | trials identical until one ends | median first differing step |\n|---|---|---|")
    for x, y in itertools.combinations(OPPONENTS, 2):
        diffs = [first_difference(trajectory(env, x, s, args.opening, acts), trajectory(env, y, s, args.opening, acts)) for s, acts in plans]
        identical = sum(d is None for d in diffs) / len(diffs)
        steps = [d for d in diffs if d is not None]
        median = float(np.median(steps)) if steps else None
        pairs[f"{x}/{y}"] = {"identical_share": round(identical, 3), "median_first_difference": median}
        print(f"| `{x}` / `{y}` | {identical:.2f} | {median if median is not None else '-'} |")
    out = {"opening": open_rows, "pairs": pairs, "trials_per_pair": args.trials, "hold": args.hold,
           "opening_steps": args.opening}  # fmt: skip
    if args.out:
        args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
