"""Replay one base-learner run (one module, one opponent) step by step and print what the greedy
agent does in chosen trials: the state path, the action's model value Q(s, a) and visits n(s, a),
revisits of a state within the trial, and per trial a one-line digest.

    python benchmarks/trace_base_learner.py --opponent block_left --seed 0 --show 100,101,249
    python benchmarks/trace_base_learner.py ... --set agent.planner.kind=dp_psrl

The run is the one ``modlearn experiment base`` makes (same config, same seeds), so the digest's
outcomes are those of its ``metrics.jsonl``.
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

import yaml
from modlearn.config import apply_override, validate_config
from modlearn.experiment import MONO, _merge
from modlearn.interfaces import Outcome
from modlearn.learner import derive_seed
from modlearn.plugins import get_plugins
from modlearn.training import build
from modlearn_sim_pymunk.spaces import decode_state


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="examples/passing.yaml")
    ap.add_argument("--opponent", default="block_left")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trials", type=int, default=250)
    ap.add_argument("--show", default="", help="comma list of trials to print step by step")
    ap.add_argument("--every", type=int, default=10, help="digest every this many trials")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--summary", default="", help="first:last trial (last excluded): one line of means over them")
    a = ap.parse_args()
    base = yaml.safe_load(Path(a.config).read_text())
    for s in a.set:
        base = apply_override(base, s)
    data = _merge(base, MONO)
    data.update({"seed": a.seed, "schedule": [{"trials": a.trials, "opponent": a.opponent}]})
    plugins = get_plugins()
    cfg = validate_config(data, plugins.registry)
    env, agent, _ = build(cfg, plugins)
    show = {int(x) for x in a.show.split(",") if x}
    wins = collections.deque(maxlen=a.every)
    lo, hi = (int(x) for x in a.summary.split(":")) if a.summary else (0, -1)
    acc: dict[str, list[float]] = collections.defaultdict(list)
    for trial in range(a.trials):
        state, info = env.reset(seed=derive_seed(a.seed, trial, 5), options={"opponent_policy": a.opponent})
        agent.begin_trial(trial, a.opponent)
        mod = agent.modules[0]
        seen: collections.Counter = collections.Counter()
        path = []
        while True:
            q = mod.planner.q_values(int(state))
            action = agent.act(state)
            n = int(mod.predictor.visits([state], [action])[0])
            seen[state] += 1
            nxt, reward, term, trunc, info = env.step(action)
            agent.observe(state, action, nxt, reward, term)
            path.append((state, action, float(q[action]), n, seen[state], nxt, reward, term))
            state = nxt
            if term or trunc:
                break
        outcome = info["outcome_detail"]  # the pymunk task's own case, as metrics.jsonl records it
        agent.end_trial()
        wins.append(info["outcome"] is Outcome.SUCCESS)
        revisits = sum(c - 1 for c in seen.values())
        unknown = sum(p[3] == 0 for p in path)
        if lo <= trial < hi:
            # the model's value of the first state after the opening against the return that followed it
            k = next((i for i, p in enumerate(path) if p[1] != cfg.agent.opening.action or p[0] != path[0][0]), 0)
            g = 0.0
            for p in reversed(path[k:]):
                g = p[6] + cfg.agent.planner.gamma * g
            acc["model value"].append(path[k][2])
            acc["observed return"].append(g)
            acc["success"].append(info["outcome"] is Outcome.SUCCESS)
            acc["steps"].append(len(path))
            acc["revisits"].append(revisits)
            acc["self-loop steps"].append(sum(p[0] == p[5] for p in path[k:]))
            acc["unknown pairs"].append(unknown)
        if trial in show:
            print(f"--- trial {trial}: {outcome}, {len(path)} steps, {len(seen)} states, {revisits} revisits, "
                  f"{unknown} unknown pairs tried")  # fmt: skip
            for s, act, qa, n, k, s2, r, t in path:
                print(f"  {tuple(decode_state(s))} a={act:2d} Q={qa:+.3f} n={n:4d} visit#{k} -> "
                      f"{tuple(decode_state(s2))} r={r:+.3f}{' END' if t else ''}")  # fmt: skip
        if (trial + 1) % a.every == 0:
            print(f"trial {trial}: {outcome:>14} steps {len(path):3d} states {len(seen):3d} revisits {revisits:3d} "
                  f"unknown {unknown:3d} Q(start) {path[0][2] if len(path) else 0:+.3f} "
                  f"success(last {a.every}) {sum(wins) / len(wins):.2f}  model pairs "
                  f"{mod.predictor.planning_model().n_rows}")  # fmt: skip
    env.close()
    if acc:
        print(f"{a.opponent} seed {a.seed}, trials {lo}-{hi - 1}: " + ", ".join(
            f"{k} {sum(v) / len(v):.3f}" for k, v in acc.items()))  # fmt: skip


if __name__ == "__main__":
    main()
