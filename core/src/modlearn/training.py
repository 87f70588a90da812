"""Training runs: the learning schedule, the trial loop, run directories, checkpoints, resume."""

from __future__ import annotations

import bisect
import errno
import hashlib
import json
import os
import shutil
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple

import numpy as np
import yaml

from modlearn import provenance
from modlearn.config import RANDOM, ConfigError, loggers_ready, validate_config
from modlearn.interfaces import Environment
from modlearn.io import atomic_write, file_sha256
from modlearn.learner import AGENT_FILE, CHECKPOINT_VERSION, ModularAgent, derive_seed
from modlearn.logs import RunLog, log
from modlearn.plugins import Plugins, get_plugins
from modlearn.rollout import rollout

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
        self._ends = self.bounds.tolist()  # for stage_of: bisect on a list, a twentieth of np.searchsorted's call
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
        return bisect.bisect_right(self._ends, trial)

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


def signal_rows(signals: list[np.ndarray]) -> list[list[float | None]]:
    """A trial's gating signals as the metrics record them (``signals``): per step, each module's
    value rounded to 4 decimals (``numpy.round``), ``None`` for a value that is not finite (JSON
    cannot hold it). Rounded a trial at a time: a few microseconds a step."""
    rows: list[list[float | None]] = []
    i = 0
    while i < len(signals):  # runs of steps with the same number of modules (a module added mid-trial)
        j, n = i + 1, len(signals[i])
        while j < len(signals) and len(signals[j]) == n:
            j += 1
        m = np.round(np.array(signals[i:j]), 4)  # the run's rows as one matrix (np.vstack's, built faster)
        ok = np.isfinite(m)
        rows += m.tolist() if ok.all() else np.where(ok, m, None).tolist()
        i = j
    return rows


def _flush_seconds(agent: ModularAgent) -> tuple[float, float]:
    """The seconds all modules spent so far in model updates and in planning (:class:`Module.seconds`)."""
    update = plan = 0.0
    for m in agent.modules:
        update += m.seconds["update"]
        plan += m.seconds["plan"]
    return update, plan


def run_trial(
    env: Environment, agent: ModularAgent, trial: int, opponent: str, seed: int, *, max_steps: int | None = None
) -> dict[str, Any]:
    """One trial: reset with the schedule's opponent, act, observe, update at the end."""
    t0 = time.perf_counter()
    ep = rollout(env, agent, trial, opponent, derive_seed(seed, trial, 5), max_steps=max_steps)
    before = _flush_seconds(agent)
    updated = agent.end_trial()
    after = _flush_seconds(agent)
    return {
        "trial": trial,
        "opponent": opponent,
        "outcome": ep.detail,
        "success": bool(ep.outcome.is_success),
        "reward": round(ep.reward, 6),
        "steps": ep.steps,
        "modules": agent.n_modules,
        "added_module_at_step": ep.added_at,
        "selected": run_length(ep.selected),
        "updated_modules": updated,
        **({"merged_modules": [list(m) for m in agent.merged]} if agent.merged else {}),
        "seconds": {
            "total": round(time.perf_counter() - t0, 6),
            "simulation": round(ep.simulation_s, 6),
            "gating": round(ep.gating_s, 6),
            "model_update": round(after[0] - before[0], 6),
            "planning": round(after[1] - before[1], 6),
        },
        "signals": signal_rows(ep.signals),  # per step, per module: the gate's signal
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
    agent = ModularAgent(cfg.agent, reg, n_states=env.n_states, n_actions=env.n_actions, seed=cfg.seed,
                         state_shape=env.state_shape)  # fmt: skip
    schedule = Schedule(cfg.schedule, tuple(env.opponent_policies), cfg.seed)
    return env, agent, schedule


class CheckpointError(ConfigError):
    """A run's checkpoint or metrics cannot be resumed from; ``str()`` names the file and the field.
    Nothing on disk was changed."""


class TrainingInterrupted(Exception):  # noqa: N818 -- what happened, not an error
    """Training stopped at a trial boundary on SIGINT or SIGTERM, after writing a checkpoint."""

    def __init__(self, signum: int, trials_done: int, run_dir: Path, *, at_once: bool = False) -> None:
        self.signum, self.trials_done, self.run_dir = int(signum), int(trials_done), Path(run_dir)
        self.at_once = at_once  # a second signal: the trial in progress was dropped, no new checkpoint
        super().__init__(self.message)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum  # 130 for SIGINT, 143 for SIGTERM (the shell's convention)

    @property
    def message(self) -> str:
        try:
            name = signal.Signals(self.signum).name
        except ValueError:
            name = f"signal {self.signum}"
        resume = f"continue with: modlearn train --resume {self.run_dir}"
        if self.at_once:
            return (f"interrupted by a second {name}: the trial in progress is dropped, the checkpoint after trial "
                    f"{self.trials_done} stands; {resume}")  # fmt: skip
        return (f"interrupted by {name} after trial {self.trials_done}: checkpoint written to "
                f"{self.run_dir / CHECKPOINT}; {resume}")  # fmt: skip


PROGRESS = "progress.json"


def _metrics_digest(lines: list[bytes]) -> str:
    h = hashlib.sha256()
    for line in lines:
        h.update(line)
    return h.hexdigest()


def write_checkpoint(run_dir: Path, agent: ModularAgent, trials_done: int, metrics_sha256: str) -> None:
    """Write the agent and the trial count atomically: a new folder, then a rename. progress.json
    binds them to the run: the SHA-256 of agent.json and of the first ``trials_done`` lines of
    metrics.jsonl (``metrics_sha256``)."""
    tmp = run_dir / (CHECKPOINT + ".tmp")
    try:
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
        agent.save(tmp)
        progress = {"format": "modlearn-progress", "version": CHECKPOINT_VERSION, "trials_done": trials_done,
                    "agent_sha256": file_sha256(tmp / AGENT_FILE), "metrics_sha256": metrics_sha256}  # fmt: skip
        _atomic_write_text(tmp / PROGRESS, json.dumps(progress))
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if exc.filename is None:  # a write that failed (a full disk) names no file: name the folder
            raise OSError(exc.errno, exc.strerror or str(exc), str(tmp)) from exc
        raise
    final = run_dir / CHECKPOINT
    old = run_dir / (CHECKPOINT + ".old")
    if final.exists():
        if old.exists():
            shutil.rmtree(old)
        os.replace(final, old)
    os.replace(tmp, final)
    if old.exists():
        shutil.rmtree(old)


def checkpoint_folder(run_dir: Path) -> Path | None:
    """The run's checkpoint folder (the previous one if a write was interrupted between its two
    renames), or None."""
    for name in (CHECKPOINT, CHECKPOINT + ".old"):
        if (run_dir / name).is_dir():
            return run_dir / name
    return None


def _read_progress(folder: Path, n_trials: int | None) -> dict[str, Any]:
    path = folder / PROGRESS
    try:
        progress = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CheckpointError(f"{path}: missing (the checkpoint is incomplete)") from None
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{path}: not a JSON file (truncated or damaged: {exc})") from None
    if not isinstance(progress, dict):
        raise CheckpointError(f"{path}: not a mapping")
    if progress.get("format") != "modlearn-progress" or progress.get("version") != CHECKPOINT_VERSION:
        what = (f"format {progress.get('format')!r} version {progress.get('version')!r}" if "format" in progress
                else "version 1 (no format field: written by an older modlearn)")  # fmt: skip
        raise CheckpointError(f"{path}: {what}; this modlearn reads 'modlearn-progress' version {CHECKPOINT_VERSION} "
                              "only (a checkpoint of an older modlearn cannot be resumed)")  # fmt: skip
    done = progress.get("trials_done")
    if not isinstance(done, int) or isinstance(done, bool) or done < 0:
        raise CheckpointError(f"{path}: trials_done: {done!r} is not a trial count")
    if n_trials is not None and done > n_trials:
        raise CheckpointError(f"{path}: trials_done: {done} is beyond the schedule's {n_trials} trials")
    for key in ("agent_sha256", "metrics_sha256"):
        if not isinstance(progress.get(key), str):
            raise CheckpointError(f"{path}: {key}: missing")
    return progress


def read_checkpoint(run_dir: Path, agent: ModularAgent, *, n_trials: int | None = None) -> int:
    """Load the checkpoint into ``agent`` (checked whole: see :meth:`ModularAgent.load`); return how
    many trials it covers, 0 if the run has none. A damaged or inconsistent checkpoint raises
    :class:`CheckpointError` naming the file and the field. Reads only."""
    folder = checkpoint_folder(Path(run_dir))
    if folder is None:
        return 0
    progress = _read_progress(folder, n_trials)
    try:
        agent.load(folder)
    except ValueError as exc:  # the file and the field (a module file's: FileFormatError)
        raise CheckpointError(str(exc)) from None
    if file_sha256(folder / AGENT_FILE) != progress["agent_sha256"]:
        raise CheckpointError(f"{folder / AGENT_FILE}: its SHA-256 is not {PROGRESS}'s agent_sha256 (the file was "
                              "changed or damaged after the checkpoint was written)")  # fmt: skip
    return int(progress["trials_done"])


class ResumePoint(NamedTuple):
    """What a checked resume starts from (nothing on disk is changed until it is taken)."""

    trials_done: int
    lines: list[bytes]  #: metrics.jsonl's first trials_done lines, byte for byte
    records: list[dict[str, Any]]  #: the same, parsed
    notes: list[str]  #: what taking it repairs or drops, for the user


def check_resume(run_dir: Path, agent: ModularAgent, n_trials: int) -> ResumePoint:
    """Read the checkpoint into ``agent`` and check it against metrics.jsonl, touching no file:
    the checkpoint's own consistency (:func:`read_checkpoint`), then that metrics.jsonl holds
    trials 0 .. trials_done - 1 exactly as checkpointed (progress.json's metrics_sha256) and that
    the last of them saw the checkpoint's number of modules. Lines after the checkpoint are to be
    dropped (the trials run again); a torn last line (a full disk, a crash mid-write) is to be
    repaired; both with a note."""
    run_dir = Path(run_dir)
    mpath = run_dir / METRICS
    try:
        data = mpath.read_bytes() if mpath.exists() else b""
    except OSError as exc:
        raise CheckpointError(f"{mpath}: cannot read ({exc.strerror or exc})") from None
    lines = data.splitlines(keepends=True)
    torn = bool(lines) and not lines[-1].endswith(b"\n")
    folder = checkpoint_folder(run_dir)
    if folder is None:
        if lines:
            raise CheckpointError(f"{run_dir / CHECKPOINT}: missing or not a folder, but {mpath} holds {len(lines)} "
                                  "lines (every run writes a checkpoint at its start: it was deleted)")  # fmt: skip
        return ResumePoint(0, [], [], [])
    done = read_checkpoint(run_dir, agent, n_trials=n_trials)
    progress = json.loads((folder / PROGRESS).read_text(encoding="utf-8"))
    complete = len(lines) - torn
    where = f"{folder / PROGRESS}: trials_done {done}"
    if complete < done:
        raise CheckpointError(f"{where}, but {mpath} holds {complete} complete lines"
                              + (" and a torn last line" if torn else ""))  # fmt: skip
    kept = lines[:done]
    if _metrics_digest(kept) != progress["metrics_sha256"]:
        raise CheckpointError(f"{where}: {mpath}'s first {done} lines are not those the checkpoint was written "
                              "after (trials_done or the metrics were changed)")  # fmt: skip
    records = []
    for n, line in enumerate(kept):
        try:
            rec = json.loads(line)
        except ValueError:
            raise CheckpointError(f"{mpath}:{n + 1}: not a JSON line (the file is damaged)") from None
        if not isinstance(rec, dict) or rec.get("trial") != n:
            raise CheckpointError(f"{mpath}:{n + 1}: trial: {rec.get('trial') if isinstance(rec, dict) else rec!r}, "
                                  f"expected {n}")  # fmt: skip
        records.append(rec)
    if records and records[-1].get("modules") != agent.n_modules:
        raise CheckpointError(f"{folder / AGENT_FILE}: n_modules: {agent.n_modules}, but trial {done - 1} in "
                              f"{mpath} ended with {records[-1].get('modules')} modules")  # fmt: skip
    notes = []
    if torn:
        notes.append(f"{mpath}: its last line is torn (a full disk or a crash while writing): removed")
    if complete > done:
        notes.append(f"{mpath}: dropping {complete - done} line(s) written after the checkpoint at trial {done}; "
                     "those trials run again")  # fmt: skip
    return ResumePoint(done, kept, records, notes)


class _GracefulInterrupt:
    """The first SIGINT (Ctrl-C) or SIGTERM asks the loop to stop after the current trial (and
    write a checkpoint); a second one interrupts at once."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.signum = signum

    def __enter__(self) -> _GracefulInterrupt:
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}


def _write_line(fh: BinaryIO, line: bytes, path: Path) -> None:
    """Append one metrics line and flush it (readers of a running run see whole trials)."""
    fh.write(line)
    fh.flush()


def _named(exc: OSError, path: Path) -> OSError:
    """``exc`` naming ``path`` if it names no file (a write that fails on a full disk does not)."""
    if exc.filename is not None:
        return exc
    named = OSError(exc.errno, exc.strerror or str(exc), str(path))
    named.__cause__ = exc
    return named


def train(
    cfg: Any,
    *,
    run_dir: Path | None = None,
    resume: bool = False,
    plugins: Plugins | None = None,
    on_trial: Callable[[dict[str, Any], deque], None] | None = None,
    stop_after: int | None = None,
    notify: Callable[[str], None] | None = None,
) -> Run:
    """Train per ``cfg`` into ``run_dir`` (a new one unless given). With ``resume``, continue the
    run in ``run_dir`` from its checkpoint: the checkpoint and the metrics are checked as a whole
    first (:func:`check_resume`; a refusal raises :class:`CheckpointError` and changes no file),
    then metrics after the checkpoint are dropped and those trials run again, so nothing is lost
    or counted twice. ``stop_after`` ends after that many trials of this call (for tests of
    interruption). SIGINT and SIGTERM end the run at the trial boundary with a checkpoint and
    raise :class:`TrainingInterrupted`. ``notify`` receives the notes of a resume (stderr by
    default). OS errors (a full disk, a read-only folder) propagate as ``OSError`` naming the
    path; the last checkpoint stands."""
    plugins = plugins or get_plugins()
    say = notify or log.warning
    if resume:
        if run_dir is None:
            raise ValueError("resume needs run_dir")
        if not (Path(run_dir) / CONFIG).is_file():
            raise CheckpointError(f"{run_dir}: not a run directory (no {CONFIG})")
        cfg = load_run_config(Path(run_dir), plugins)
    run_dir = Path(run_dir) if run_dir is not None else new_run_dir(cfg)
    loggers_ready(cfg, plugins.registry)  # a logger asked for that cannot run: one message, nothing written
    env, agent, schedule = build(cfg, plugins)
    run_log = None
    try:
        if resume:
            point = check_resume(run_dir, agent, schedule.n_trials)
            for note in point.notes:
                say(note)
            if point.notes:
                with atomic_write(run_dir / METRICS) as fh:
                    fh.write(b"".join(point.lines))
            start, kept = point.trials_done, point.lines
            recent_records = point.records[-50:]
        else:
            if run_dir.exists() and not run_dir.is_dir():
                raise FileExistsError(errno.EEXIST, "exists and is not a folder", str(run_dir))
            if (run_dir / METRICS).exists() and (run_dir / METRICS).stat().st_size or checkpoint_folder(run_dir):
                raise ConfigError(f"{run_dir} already holds a run; use --resume to continue it")
            run_dir.mkdir(parents=True, exist_ok=True)
            _atomic_write_text(run_dir / CONFIG, yaml.safe_dump(config_to_data(cfg), sort_keys=False))
            start, kept, recent_records = 0, [], []
            write_checkpoint(run_dir, agent, 0, _metrics_digest([]))  # a run always has a checkpoint
        run_log = RunLog(run_dir)  # RUN_DIR/train.log, until the run ends
        provenance.start(run_dir, plugins, resumed=resume)
    except BaseException:
        env.close()
        if run_log is not None:
            run_log.close()
        raise
    digest = hashlib.sha256()
    for line in kept:
        digest.update(line)
    run = Run(run_dir, cfg, plugins)
    hook_failed: set[str] = set()

    def run_hook(name: str, **kwargs: Any) -> None:
        """Call a run-lifecycle hook; a plugin that raises is reported once, and the run goes on."""
        for plugin, error in plugins.call_each(name, **kwargs):
            if plugin not in hook_failed:
                hook_failed.add(plugin)
                log.warning("plugin '%s' raised in %s: %s (the run goes on)", plugin, name, error)

    log.debug("%s run %s: trials %d to %d", "resumed" if resume else "started", run_dir, start, schedule.n_trials)
    run_hook("modlearn_run_started", run_dir=str(run_dir), config=config_to_data(cfg))
    recent: deque = deque(maxlen=50)
    for r in recent_records:
        recent.append(r["success"])
    status, done, saved = "completed", start, start
    every = cfg.run.checkpoint_every
    interrupt = _GracefulInterrupt()
    mpath = run_dir / METRICS
    try:
        with interrupt, open(mpath, "ab") as metrics:
            for trial in range(start, schedule.n_trials):
                if stop_after is not None and trial - start >= stop_after:
                    status = "stopped"
                    break
                rec = run_trial(env, agent, trial, schedule.opponent(trial), cfg.seed,
                                max_steps=cfg.run.max_steps_per_trial)  # fmt: skip
                rec["stage"] = schedule.stage_of(trial)
                line = (json.dumps(rec) + "\n").encode()
                try:
                    _write_line(metrics, line, mpath)
                except OSError as exc:
                    raise _named(exc, mpath) from exc
                digest.update(line)
                done = trial + 1
                recent.append(rec["success"])
                run_hook("modlearn_trial_finished", run_dir=str(run_dir), record=rec)
                if on_trial is not None:
                    on_trial(rec, recent)
                if done % every == 0 or interrupt.requested:
                    try:
                        os.fsync(metrics.fileno())
                    except OSError as exc:
                        raise _named(exc, mpath) from exc
                    write_checkpoint(run_dir, agent, done, digest.hexdigest())
                    saved = done
                if interrupt.requested:
                    status = "interrupted"
                    break
            if saved != done:
                try:
                    os.fsync(metrics.fileno())
                except OSError as exc:
                    raise _named(exc, mpath) from exc
                write_checkpoint(run_dir, agent, done, digest.hexdigest())
                saved = done
    except KeyboardInterrupt:
        # a second signal: the trial in progress is dropped; the last checkpoint stands and
        # --resume drops the metrics after it
        status = "killed"
        if interrupt.signum is not None:
            raise TrainingInterrupted(interrupt.signum, saved, run_dir, at_once=True) from None
        raise
    finally:
        env.close()
        summary = {"status": status, "trials_done": done, "modules": agent.n_modules}
        run_hook("modlearn_run_finished", run_dir=str(run_dir), summary=summary)
        ended = status if sys.exc_info()[0] is None or status != "completed" else "failed"
        provenance.finish(run_dir, ended, done)
        log.debug("run %s ended: %s after %d trials, %d modules", run_dir, ended, done, agent.n_modules)
        run_log.close()
    if status == "interrupted":
        raise TrainingInterrupted(interrupt.signum or signal.SIGINT, done, run_dir)
    return run


def evaluate(
    run_dir: Path, *, trials: int = 50, plugins: Plugins | None = None, seed: int = 10_000, greedy: bool = False,
    opponents: Sequence[str] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """The policy of a run's checkpoint (gate included, no learning) against each opponent
    policy (or those of ``opponents``: a name the environment lacks is a ``ValueError`` naming
    the ones it has, raised before any trial); success with a 95% Wilson interval. By default the
    planner keeps its remaining exploration (which fades with a state's experience); ``greedy``
    turns it off."""
    from modlearn.analysis import wilson_interval

    plugins = plugins or get_plugins()
    cfg = load_run_config(run_dir, plugins)
    env, agent, _ = build(cfg, plugins)
    policies = list(env.opponent_policies)
    unknown = [name for name in opponents or () if name not in policies]
    if unknown:
        env.close()
        raise ValueError(f"the environment '{cfg.environment.kind}' has no opponent policy "
                         f"{', '.join(repr(n) for n in unknown)}; it has: {', '.join(policies)}")  # fmt: skip
    done = read_checkpoint(run_dir, agent)
    agent.freeze()
    results = {}
    for policy in dict.fromkeys(opponents) if opponents else policies:
        wins = 0
        for t in range(trials):
            wins += rollout(env, agent, seed + t, policy, derive_seed(seed, t), explore=not greedy).outcome.is_success
        lo, hi = wilson_interval(wins, trials)
        results[policy] = {"trials": trials, "success": wins / trials, "ci95": [lo, hi]}
    env.close()
    return {"run_dir": str(run_dir), "trials_trained": done, "modules": agent.n_modules, "greedy": greedy,
            "policies": results}  # fmt: skip
