"""Trace one greedy trial of a trained run against each blocker, started with each module: per step
the transition, every module's P(s' | s, a) and visits of (s, a), and the gate's selection
(docs/history/results-robust-fig7.md). Nothing is learned.

    python benchmarks/trace_trial_start.py runs/fig7_robust_noopening_or/multi_sched_robust_noopening/seed0
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from modlearn.learner import derive_seed
from modlearn.plugins import get_plugins
from modlearn.training import build, load_run_config, read_checkpoint


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--trial", type=int, default=2000, help="the trial number the start seed is derived from")
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--opponents", default="block_left,block_right", help="comma list of opponent policies")
    args = ap.parse_args()
    plugins = get_plugins()
    cfg = load_run_config(args.run_dir, plugins)
    env, agent, _schedule = build(cfg, plugins)
    read_checkpoint(args.run_dir, agent)
    agent.freeze()
    for opponent in args.opponents.split(","):
        for start in range(agent.n_modules):
            state, _ = env.reset(seed=derive_seed(cfg.seed, args.trial, 5), options={"opponent_policy": opponent})
            agent.begin_trial(args.trial, opponent)
            agent.active = agent.gate.selected = start  # the trial starts with this module
            print(f"{opponent}, starting with module {start}")
            for _ in range(args.steps):
                action = agent.act(state, explore=False)
                nxt, reward, term, trunc, _info = env.step(action)
                s, a, s2 = np.array([state]), np.array([action]), np.array([nxt])
                p = [float(m.predictor.transition_prob(s, a, s2, np.array([term]), np.array([reward]))[0])
                     for m in agent.modules]  # fmt: skip
                n = [int(m.predictor.visits(s, a)[0]) for m in agent.modules]
                res = agent.observe(state, action, nxt, reward, term)
                print(f"  {state} --a{action}--> {nxt}  P {np.round(p, 3).tolist()}  visits {n}  selected "
                      f"{res.selected}  reward {reward:.2f}{'  end' if term else ''}")  # fmt: skip
                state = nxt
                if term or trunc:
                    break
    env.close()


if __name__ == "__main__":
    main()
