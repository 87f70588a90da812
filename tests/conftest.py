"""Shared fixtures of the cross-plugin tests: one briefly trained run for every HIL test."""

from __future__ import annotations

from pathlib import Path

import pytest
from modlearn.config import load_config
from modlearn.plugins import get_plugins
from modlearn.training import train

ROOT = Path(__file__).resolve().parents[1]

#: The default config, shortened to one stage against ``block_right`` with one module: a seed
#: whose greedy policy reliably reaches and kicks the ball after 250 trials (the run is
#: deterministic, so this holds on every machine that computes the same floats).
TRAINING = [
    "seed=7",
    "schedule=[{trials: 250, opponent: block_right}]",
    "agent.new_module.enabled=false",
    "agent.max_modules=1",
    "agent.opening.min_modules=1",  # the held stop at the start also for one module: a start the HIL timing does not upset
]


def sim_kick_rate(run_dir: Path, policy: str, trials: int = 6) -> float:
    """How often the run's greedy agent kicks the ball in plain simulation."""
    from modlearn.learner import derive_seed
    from modlearn.training import build, load_run_config, read_checkpoint

    plugins = get_plugins()
    env, agent, _ = build(load_run_config(run_dir, plugins), plugins)
    read_checkpoint(run_dir, agent)
    agent.freeze()
    kicked = 0
    for t in range(trials):
        s, _ = env.reset(seed=derive_seed(77, t), options={"opponent_policy": policy})
        agent.begin_trial(10_000 + t, policy)
        while True:
            a = agent.act(s)  # the learned policy, with its remaining exploration
            s2, r, term, trunc, info = env.step(a)
            agent.observe(s, a, s2, r, term)
            s = s2
            if term or trunc:
                break
        kicked += info["kicks"] > 0
    env.close()
    return kicked / trials


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory) -> Path:
    """A run of :data:`TRAINING` whose greedy agent kicks the ball in simulation."""
    plugins = get_plugins()
    cfg = load_config(ROOT / "examples" / "passing.yaml", plugins.registry, TRAINING)
    run_dir = tmp_path_factory.mktemp("trained_run")
    train(cfg, run_dir=run_dir, plugins=plugins)
    rate = sim_kick_rate(run_dir, "block_right")
    assert rate >= 0.5, f"the trained agent kicks in {rate:.0%} of simulated trials; the HIL tests need >= 50%"
    return run_dir
