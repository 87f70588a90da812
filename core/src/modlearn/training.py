"""Training runs: the learning schedule, the trial loop, run directories, checkpoints, resume."""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from modlearn.config import RANDOM, ConfigError, validate_config
from modlearn.interfaces import Environment, Outcome
from modlearn.io import atomic_write
from modlearn.learner import ModularAgent, derive_seed
from modlearn.plugins import Plugins, get_plugins

METRICS = "metrics.jsonl"
CONFIG = "config.yaml"
CHECKPOINT = "checkpoint"


class Schedule:
    """The learning schedule (section 4.1): stages of trials, each with the opponent's policy.

    ``opponent(trial)`` is deterministic in (seed, trial), so a resumed run sees the same
    opponents as an uninterrupted one.
    """

    def __init__(self, stages: Any, policies: tuple[str, ...], seed: int) -> None:
        self.stages = list(stages)
        self.seed = seed
        self.bounds = np.cumsum([s.trials for s in self.stages])
        for i, st in enumerate(self.stages):
            names = st.choices if st.opponent == RANDOM and st.choices else (st.opponent,)
            for name in names:
                if name != RANDOM and name not in policies:
                    raise ConfigError(
                        f"schedule.{i}: the environment has no opponent policy '{name}'; "
                        f"it has: {', '.join(policies)}"
                    )
        self.policies = policies

    @property
    def n_trials(self) -> int:
        return int(self.bounds[-1])

    def stage_of(self, trial: int) -> int:
        return int(np.searchsorted(self.bounds, trial, side="right"))

    def opponent(self, trial: int) -> str:
        st = self.stages[self.stage_of(trial)]
        if st.opponent != RANDOM:
            return st.opponent
        choices = st.choices or self.policies
        rng = np.random.default_rng(derive_seed(self.seed, trial, 7))
        return str(choices[int(rng.integers(len(choices)))])


def run_length(seq: list[int]) -> list[list[int]]:
    """[0, 0, 1, 1, 1] -> [[0, 2], [1, 3]]."""
    out: list[list[int]] = []
    for x in seq:
        if out and out[-1][0] == x:
            out[-1][1] += 1
        else:
            out.append([x, 1])
    return out


def run_trial(
    env: Environment, agent: ModularAgent, trial: int, opponent: str, seed: int, *, max_steps: int | None = None
) -> dict[str, Any]:
    """One trial: reset with the schedule's opponent, act, observe, update at the end."""
    t0 = time.perf_counter()
    state, info = env.reset(seed=derive_seed(seed, trial, 5), options={"opponent_policy": opponent})
    agent.begin_trial(trial, opponent)
    selected: list[int] = []
    total_reward, steps, added, gate_time, sim_time = 0.0, 0, [], 0.0, 0.0
    outcome = Outcome.NONE
    while True:
        action = agent.act(state)
        ts = time.perf_counter()
        nxt, reward, terminated, truncated, info = env.step(action)
        tg = time.perf_counter()
        sim_time += tg - ts
        steps += 1
        if max_steps is not None and steps >= max_steps and not terminated:
            truncated = True
        res = agent.observe(state, action, nxt, reward, terminated, opponent)
        gate_time += time.perf_counter() - tg
        if res.added_module:
            added.append(steps)
        selected.append(res.selected)
        total_reward += float(reward)
        state = nxt
        if terminated or truncated:
            outcome = Outcome(info["outcome"]) if terminated or info["outcome"] else Outcome.TIMEOUT
            if not terminated and outcome is Outcome.NONE:
                outcome = Outcome.TIMEOUT
            break
    before = {k: sum(m.seconds[k] for m in agent.modules) for k in ("update", "plan")}
    updated = agent.end_trial()
    after = {k: sum(m.seconds[k] for m in agent.modules) for k in ("update", "plan")}
    return {
        "trial": trial,
        "opponent": opponent,
        "outcome": outcome.name.lower(),
        "success": bool(outcome.is_success),
        "reward": round(total_reward, 6),
        "steps": steps,
        "modules": agent.n_modules,
        "added_module_at_step": added,
        "selected": run_length(selected),
        "updated_modules": updated,
        "seconds": {
            "total": round(time.perf_counter() - t0, 6),
            "simulation": round(sim_time, 6),
            "gating": round(gate_time, 6),
            "model_update": round(after["update"] - before["update"], 6),
            "planning": round(after["plan"] - before["plan"], 6),
        },
    }


def _atomic_write_text(path: Path, text: str) -> None:
    with atomic_write(path) as fh:
        fh.write(text.encode("utf-8"))


@dataclass
class Run:
    """A run directory: resolved config, metrics, checkpoint."""

    directory: Path
    config: Any
    plugins: Plugins

    @property
    def metrics_path(self) -> Path:
        return self.directory / METRICS

    def records(self) -> list[dict[str, Any]]:
        return read_metrics(self.directory)


def read_metrics(run_dir: str | Path) -> list[dict[str, Any]]:
    path = Path(run_dir) / METRICS
    out = []
    if not path.exists():
        return out
    with open(path, encoding="utf-8") as fh:
        for n, line in enumerate(fh, 1):
            line = line.strip()
            if not line:
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                raise ValueError(f"{path}:{n}: not a JSON line (the file is damaged)") from None
    return out


def config_to_data(cfg: Any) -> dict[str, Any]:
    return cfg.model_dump(mode="json")


def load_run_config(run_dir: Path, plugins: Plugins) -> Any:
    from modlearn.config import read_yaml

    data, root = read_yaml(run_dir / CONFIG)
    return validate_config(data, plugins.registry, source=str(run_dir / CONFIG), root=root)


def new_run_dir(cfg: Any) -> Path:
    base = Path(cfg.output_dir)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = base / f"{cfg.name}-seed{cfg.seed}-{stamp}"
    n = 1
    while path.exists():
        n += 1
        path = base / f"{cfg.name}-seed{cfg.seed}-{stamp}-{n}"
    return path


def build(cfg: Any, plugins: Plugins) -> tuple[Environment, ModularAgent, Schedule]:
    reg = plugins.registry
    env = reg.build(cfg.environment, "environment")
    agent = ModularAgent(cfg.agent, reg, n_states=env.n_states, n_actions=env.n_actions, seed=cfg.seed)
    schedule = Schedule(cfg.schedule, tuple(env.opponent_policies), cfg.seed)
    return env, agent, schedule


def write_checkpoint(run_dir: Path, agent: ModularAgent, trials_done: int) -> None:
    """Write the agent and the trial count atomically: a new folder, then a rename."""
    tmp = run_dir / (CHECKPOINT + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    agent.save(tmp)
    _atomic_write_text(tmp / "progress.json", json.dumps({"trials_done": trials_done}))
    final = run_dir / CHECKPOINT
    old = run_dir / (CHECKPOINT + ".old")
    if final.exists():
        if old.exists():
            shutil.rmtree(old)
        os.replace(final, old)
    os.replace(tmp, final)
    if old.exists():
        shutil.rmtree(old)


def read_checkpoint(run_dir: Path, agent: ModularAgent) -> int:
    """Load the checkpoint into ``agent``; return how many trials it covers."""
    folder = run_dir / CHECKPOINT
    if not folder.exists() and (run_dir / (CHECKPOINT + ".old")).exists():
        folder = run_dir / (CHECKPOINT + ".old")  # interrupted between the two renames
    if not folder.exists():
        return 0
    try:
        done = int(json.loads((folder / "progress.json").read_text())["trials_done"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{folder / 'progress.json'}: damaged checkpoint ({exc})") from None
    agent.load(folder)
    return done


class _GracefulInterrupt:
    """The first Ctrl-C asks the loop to stop after the current trial (and write a checkpoint);
    a second one interrupts at once."""

    def __init__(self) -> None:
        self.requested = False
        self._old: Any = None

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> _GracefulInterrupt:
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


def train(
    cfg: Any,
    *,
    run_dir: Path | None = None,
    resume: bool = False,
    plugins: Plugins | None = None,
    on_trial: Callable[[dict[str, Any], deque], None] | None = None,
    stop_after: int | None = None,
) -> Run:
    """Train per ``cfg`` into ``run_dir`` (a new one unless given). With ``resume``, continue the
    run in ``run_dir`` from its checkpoint: metrics after the checkpoint are dropped and those
    trials run again, so nothing is lost or counted twice. ``stop_after`` ends after that many
    trials of this call (for tests of interruption)."""
    plugins = plugins or get_plugins()
    if resume:
        if run_dir is None:
            raise ValueError("resume needs run_dir")
        cfg = load_run_config(run_dir, plugins)
    run_dir = Path(run_dir) if run_dir is not None else new_run_dir(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    env, agent, schedule = build(cfg, plugins)
    start = 0
    if resume:
        start = read_checkpoint(run_dir, agent)
        kept = [r for r in read_metrics(run_dir) if r["trial"] < start]
        _atomic_write_text(run_dir / METRICS, "".join(json.dumps(r) + "\n" for r in kept))
    else:
        if (run_dir / METRICS).exists() and (run_dir / METRICS).stat().st_size:
            raise ValueError(f"{run_dir} already holds a run; use --resume to continue it")
        _atomic_write_text(run_dir / CONFIG, yaml.safe_dump(config_to_data(cfg), sort_keys=False))
    run = Run(run_dir, cfg, plugins)
    hook_failed: set[str] = set()

    def run_hook(name: str, **kwargs: Any) -> None:
        """Call a run-lifecycle hook; a plugin that raises is reported once, and the run goes on."""
        for plugin, error in plugins.call_each(name, **kwargs):
            if plugin not in hook_failed:
                hook_failed.add(plugin)
                print(f"modlearn: plugin '{plugin}' raised in {name}: {error} (the run goes on)", file=sys.stderr)

    run_hook("modlearn_run_started", run_dir=str(run_dir), config=config_to_data(cfg))
    recent: deque = deque(maxlen=50)
    for r in read_metrics(run_dir)[-50:]:
        recent.append(r["success"])
    status, done, saved = "completed", start, start
    every = cfg.run.checkpoint_every
    interrupt = _GracefulInterrupt()
    try:
        with interrupt, open(run_dir / METRICS, "a", encoding="utf-8") as metrics:
            for trial in range(start, schedule.n_trials):
                if stop_after is not None and trial - start >= stop_after:
                    status = "stopped"
                    break
                rec = run_trial(env, agent, trial, schedule.opponent(trial), cfg.seed,
                                max_steps=cfg.run.max_steps_per_trial)  # fmt: skip
                rec["stage"] = schedule.stage_of(trial)
                metrics.write(json.dumps(rec) + "\n")
                metrics.flush()
                done = trial + 1
                recent.append(rec["success"])
                run_hook("modlearn_trial_finished", run_dir=str(run_dir), record=rec)
                if on_trial is not None:
                    on_trial(rec, recent)
                if done % every == 0 or interrupt.requested:
                    os.fsync(metrics.fileno())
                    write_checkpoint(run_dir, agent, done)
                    saved = done
                if interrupt.requested:
                    status = "interrupted"
                    break
            if saved != done or not (run_dir / CHECKPOINT).exists():
                os.fsync(metrics.fileno())
                write_checkpoint(run_dir, agent, done)
    except KeyboardInterrupt:
        # a second Ctrl-C: the trial in progress is dropped; the last checkpoint stands and
        # --resume truncates the metrics to it
        status = "killed"
        raise
    finally:
        env.close()
        summary = {"status": status, "trials_done": done, "modules": agent.n_modules}
        run_hook("modlearn_run_finished", run_dir=str(run_dir), summary=summary)
    return run


def evaluate(
    run_dir: Path, *, trials: int = 50, plugins: Plugins | None = None, seed: int = 10_000, greedy: bool = False
) -> dict[str, Any]:
    """The policy of a run's checkpoint (gate included, no learning) against each opponent
    policy; success with a 95% Wilson interval. By default the planner keeps its remaining
    exploration (which fades with a state's experience); ``greedy`` turns it off."""
    from modlearn.analysis import wilson_interval

    plugins = plugins or get_plugins()
    cfg = load_run_config(run_dir, plugins)
    env, agent, _ = build(cfg, plugins)
    done = read_checkpoint(run_dir, agent)
    agent.learning = False
    agent.feed_left = 0
    results = {}
    for policy in env.opponent_policies:
        wins = 0
        for t in range(trials):
            state, _info = env.reset(seed=derive_seed(seed, t), options={"opponent_policy": policy})
            agent.begin_trial(seed + t, policy)
            while True:
                action = agent.act(state, explore=not greedy)
                nxt, reward, term, trunc, info = env.step(action)
                agent.observe(state, action, nxt, reward, term, policy)
                state = nxt
                if term or trunc:
                    break
            wins += Outcome(info["outcome"]).is_success
        lo, hi = wilson_interval(wins, trials)
        results[policy] = {"trials": trials, "success": wins / trials, "ci95": [lo, hi]}
    env.close()
    return {"run_dir": str(run_dir), "trials_trained": done, "modules": agent.n_modules, "greedy": greedy,
            "policies": results}  # fmt: skip
