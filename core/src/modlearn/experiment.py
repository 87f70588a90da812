"""Experiments: many runs of a base config under named conditions and seeds (paper Fig. 7)."""

from __future__ import annotations

import copy
import errno
import json
import multiprocessing
import os
import re
import signal
import sys
import threading
from collections import Counter
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import yaml

from modlearn.analysis import assignment_scores, stage_ranges, success_ci95, summarize_run, trial_modules
from modlearn.config import ConfigError, read_yaml, validate_config
from modlearn.io import atomic_write
from modlearn.plots import plot_curves  # noqa: F401 -- also modlearn.experiment.plot_curves, as before
from modlearn.plugins import get_plugins
from modlearn.registry import did_you_mean
from modlearn.training import CONFIG, PROGRESS, TrainingInterrupted, checkpoint_folder, read_metrics, train

MONO = {"agent": {"max_modules": 1, "new_module": {"enabled": False}}}
ORACLE = {"agent": {"gate": {"kind": "oracle"}}}


def _bayes(base: dict[str, Any]) -> dict[str, Any]:
    """The ``bayes`` gate in place of the base's, with those of the base gate's settings that the
    ``bayes`` gate has too (the new-module evidence the ``fit`` and ``bayes`` gates share)."""
    gate = base.get("agent", {}).get("gate", {})
    fields = get_plugins().registry.config_model("gate", "bayes").model_fields
    return {"agent": {"gate": {"kind": "bayes", **{k: v for k, v in gate.items() if k in fields and k != "kind"}}}}


def _no_schedule(base: dict[str, Any]) -> dict[str, Any]:
    """All trials random per trial, over the policies the base schedule uses."""
    names: list[str] = []
    for st in base["schedule"]:
        for name in st.get("choices") or [st["opponent"]]:
            if name != "random" and name not in names:
                names.append(name)
    stage: dict[str, Any] = {"trials": sum(s["trials"] for s in base["schedule"]), "opponent": "random"}
    if names:
        stage["choices"] = names
    return {"schedule": [stage]}


def _paper(base: dict[str, Any]) -> dict[str, Any]:
    """The paper's agent as written (sections 3.2-3.4): planner ``dp`` on the count model (eq. 3,
    the base's gamma and exploration), gate ``paper`` (section 3.3's selection, section 3.4's
    "all gating signals are small"), acting from a trial's first step, every trial in its
    module's model at once."""
    planner = {k: v for k, v in base.get("agent", {}).get("planner", {}).items() if k in ("gamma", "epsilon")}
    return {"agent": {"planner": {"kind": "dp", **planner}, "gate": {"kind": "paper"},
                      "opening": {"action": None}, "new_module": {"hold_doubtful": 0}}}  # fmt: skip


#: Fig. 7's conditions as changes to the base config. The ``*_paper`` conditions are the paper's
#: agent as written; the ``multi_sched_without_*`` ones take one part out of the base learner.
FIG7_CONDITIONS: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {
    "multi_sched": lambda base: {},
    "mono_sched": lambda base: MONO,
    "multi_nosched": _no_schedule,
    "mono_nosched": lambda base: _merge(_no_schedule(base), MONO),
    "oracle_sched": lambda base: ORACLE,
    "oracle_step_sched": lambda base: {"agent": {"gate": {"kind": "oracle_step"}}},
    "multi_sched_bayes": _bayes,
    "multi_nosched_bayes": lambda base: _merge(_no_schedule(base), _bayes(base)),
    "multi_sched_paper": _paper,
    "mono_sched_paper": lambda base: _merge(_paper(base), MONO),
    "oracle_sched_paper": lambda base: _merge(_paper(base), ORACLE),
    "multi_nosched_paper": lambda base: _merge(_no_schedule(base), _paper(base)),
    "multi_sched_without_returns": lambda base: {"agent": {"planner": {"return_weight": 0.0}}},
    "multi_sched_without_outcome_run": lambda base: {"agent": {"gate": {"outcome_alarm": None}}},
    "multi_sched_without_opening": lambda base: {"agent": {"opening": {"action": None}}},
}


def _merge(base: dict[str, Any], change: dict[str, Any]) -> dict[str, Any]:
    """Deep-merge ``change`` into a copy of ``base``; a changed ``kind`` replaces the section."""
    out = copy.deepcopy(base)
    for key, value in change.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            if "kind" in value and value["kind"] != out[key].get("kind"):
                out[key] = copy.deepcopy(value)
            else:
                out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def condition_config(base: dict[str, Any], condition: str, seed: int, out: Path) -> dict[str, Any]:
    data = _merge(base, FIG7_CONDITIONS[condition](base))
    data.update({"seed": seed, "name": condition, "output_dir": str(out)})
    return data


#: the experiment's own record in its output folder: the resolved base config and what ran
SPEC = "experiment.json"
SPEC_FORMAT, SPEC_VERSION = "modlearn-experiment", 1


class JobResult(NamedTuple):
    """What became of one run: ``finished`` (all its trials), ``interrupted`` (stopped at a trial
    boundary with a checkpoint), ``cancelled`` (not started) or ``failed`` (``error`` says why)."""

    run_dir: str
    status: str
    trials_done: int = 0
    error: str = ""


class ExperimentResult(NamedTuple):
    summary: dict[str, Any]  #: summary.json: every finished run in the output folder
    results: list[JobResult]  #: the runs of this call, skipped ones (finished before) included
    signum: int | None  #: the signal that stopped the call (SIGINT, SIGTERM), if one did

    def with_status(self, status: str) -> list[JobResult]:
        return [r for r in self.results if r.status == status]


def trials_done(run_dir: str | Path) -> int | None:
    """The trials a run's checkpoint covers (its progress.json), or None without a readable one."""
    folder = checkpoint_folder(Path(run_dir))
    if folder is None:
        return None
    try:
        done = json.loads((folder / PROGRESS).read_text(encoding="utf-8")).get("trials_done")
    except (OSError, ValueError, AttributeError):
        return None
    return done if isinstance(done, int) and not isinstance(done, bool) else None


def n_trials(data: dict[str, Any]) -> int:
    return sum(int(s["trials"]) for s in data["schedule"])


#: set in each local worker process: the experiment asks its runs to stop through it
_STOP: Any = None


def _init_worker(stop: Any) -> None:
    """A local worker: its own process group (a Ctrl-C at the terminal reaches the experiment, which
    tells the workers, once), SIGINT ignored between runs (a run handles SIGINT and SIGTERM while it
    trains). SIGTERM keeps its default between runs: the pool ends a broken pool's workers with it."""
    global _STOP
    _STOP = stop
    os.setpgrp()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _job(data: dict[str, Any], run_dir: str) -> JobResult:
    """Run, or resume from its checkpoint, one run; a stop request of the experiment ends it at the
    next trial boundary with a checkpoint (the training loop's own SIGINT path)."""
    stop = _STOP
    if stop is not None and stop.is_set():
        return JobResult(run_dir, "cancelled")
    plugins = get_plugins()
    asked = []

    def on_trial(rec: dict[str, Any], recent: Any) -> None:
        if stop is not None and stop.is_set() and not asked:
            asked.append(True)
            signal.raise_signal(signal.SIGINT)  # the loop checkpoints after this trial and stops

    try:
        cfg = validate_config(data, plugins.registry, source=f"{run_dir}/config")
        resume = checkpoint_folder(Path(run_dir)) is not None
        train(cfg, run_dir=Path(run_dir), resume=resume, plugins=plugins, on_trial=on_trial,
              notify=lambda note: print(f"modlearn: {run_dir}: {note}", file=sys.stderr))  # fmt: skip
    except TrainingInterrupted as exc:
        return JobResult(run_dir, "interrupted", exc.trials_done)
    except (ValueError, OSError) as exc:  # a damaged run, a full disk: the others go on
        return JobResult(run_dir, "failed", trials_done(run_dir) or 0, str(exc))
    return JobResult(run_dir, "finished", trials_done(run_dir) or 0)


class _Signals:
    """SIGINT and SIGTERM, while jobs run: noted (the first one's number), not raised."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is None:
            self.signum = signum
            print(f"modlearn: {signal.Signals(signum).name}: no new runs start; the running ones stop at their next "
                  "trial with a checkpoint", file=sys.stderr, flush=True)  # fmt: skip

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


#: where an experiment's runs go: processes on this machine, or a Ray cluster
EXECUTORS = ("local", "ray")


def check_executor(executor: str) -> str:
    """``executor`` if it is one of :data:`EXECUTORS`, else a ``ValueError`` naming them."""
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor '{executor}'; use {' or '.join(repr(e) for e in EXECUTORS)}")
    return executor


def run_jobs(jobs: list[tuple[dict[str, Any], str]], *, workers: int, executor: str = "local",
             on_done: Callable[[JobResult], None] | None = None) -> tuple[list[JobResult], int | None]:  # fmt: skip
    """Run ``(config, run_dir)`` jobs on local processes or a Ray cluster; each run is resumed from
    its checkpoint if it has one. SIGINT or SIGTERM cancels the jobs not started and stops the
    running ones at a trial boundary with a checkpoint. Returns the results and the signal."""
    check_executor(executor)
    if workers < 1:
        raise ValueError(f"workers: {workers}; at least 1")
    results: list[JobResult] = []

    def finish(res: JobResult) -> None:
        results.append(res)
        if on_done:
            on_done(res)

    if not jobs:
        return results, None
    with _Signals() as caught:
        if executor == "ray":
            _run_ray(jobs, workers, caught, finish)
        else:
            _run_local(jobs, workers, caught, finish)
    return results, caught.signum


def _run_local(jobs: list[tuple[dict[str, Any], str]], workers: int, caught: _Signals,
               finish: Callable[[JobResult], None]) -> None:  # fmt: skip
    ctx = multiprocessing.get_context()
    stop = ctx.Event()
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx, initializer=_init_worker,
                             initargs=(stop,)) as pool:  # fmt: skip
        futures = {pool.submit(_job, d, r): r for d, r in jobs}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=lambda f: futures[f]):
                if fut.cancelled():
                    finish(JobResult(futures[fut], "cancelled"))
                elif fut.exception() is not None:
                    exc = fut.exception()
                    finish(JobResult(futures[fut], "failed", trials_done(futures[fut]) or 0,
                                     f"{type(exc).__name__}: {exc}"))  # fmt: skip
                else:
                    finish(fut.result())
            if caught.signum is not None and not stop.is_set():
                stop.set()
                for fut in pending:
                    fut.cancel()


def _run_ray(jobs: list[tuple[dict[str, Any], str]], workers: int, caught: _Signals,
             finish: Callable[[JobResult], None]) -> None:  # fmt: skip
    import ray  # optional dependency: pip install "modlearn[ray]"

    if not ray.is_initialized():
        ray.init(address=os.environ.get("RAY_ADDRESS") or None, num_cpus=None if os.environ.get("RAY_ADDRESS") else workers)
    remote = ray.remote(num_cpus=1)(_job)
    refs = {remote.remote(d, r): r for d, r in jobs}
    pending, cancelled = list(refs), False
    while pending:
        ready, pending = ray.wait(pending, num_returns=1, timeout=0.2)
        for ref in ready:
            try:
                finish(ray.get(ref))
            except ray.exceptions.TaskCancelledError:
                done = trials_done(refs[ref])
                finish(JobResult(refs[ref], "interrupted" if done else "cancelled", done or 0))
            except ray.exceptions.RayError as exc:
                finish(JobResult(refs[ref], "failed", trials_done(refs[ref]) or 0, str(exc).splitlines()[0]))
        if caught.signum is not None and not cancelled:
            cancelled = True
            for ref in pending:  # queued ones are dropped; running ones get a KeyboardInterrupt (SIGINT's
                ray.cancel(ref)  # handler in the training loop: a checkpoint at the trial boundary)


def _assignment_means(stages: list[dict[str, Any]]) -> dict[str, Any]:
    """A stage's ARI and NMI (:func:`modlearn.analysis.assignment_scores`) over seeds: the mean and each seed's."""
    out: dict[str, Any] = {}
    for key in ("ari", "nmi"):
        vals = [st[key] for st in stages]
        known = [v for v in vals if v is not None]
        out[f"{key}_mean"] = float(np.mean(known)) if known else None
        out[f"{key}_per_seed"] = vals
    return out


def summarize_condition(run_dirs: list[Path], window: int) -> dict[str, Any]:
    per_seed = [summarize_run(read_metrics(d), window=window) for d in run_dirs]
    n_stages = len(per_seed[0]["stages"])
    stages = []
    for i in range(n_stages):
        vals = [s["stages"][i]["success"] for s in per_seed]
        lo, hi, method = success_ci95(vals, [s["stages"][i]["n"] for s in per_seed])
        stages.append({"trials": per_seed[0]["stages"][i]["trials"], "success_mean": float(np.mean(vals)),
                       "success_ci95": [lo, hi], "success_ci95_method": method, "success_per_seed": vals,
                       **_assignment_means([s["stages"][i] for s in per_seed])})  # fmt: skip

    halves = [s["second_half"]["success"] for s in per_seed]
    half_n = [s["second_half"]["trials"][1] - s["second_half"]["trials"][0] + 1 for s in per_seed]
    lo, hi, method = success_ci95(halves, half_n)
    second_half = {"trials": per_seed[0]["second_half"]["trials"], "success_mean": float(np.mean(halves)),
                   "success_ci95": [lo, hi], "success_ci95_method": method, "success_per_seed": halves}  # fmt: skip

    def mean_of(key: str) -> float | None:
        vals = [s[key] for s in per_seed if s[key] is not None]
        return float(np.mean(vals)) if vals else None

    return {
        "stages": stages,
        "second_half": second_half,
        "final_modules": [s["final_modules"] for s in per_seed],
        "new_module_delay_trials": [s["new_module_delay_trials"] for s in per_seed],
        "stage3_selection_accuracy": mean_of("last_stage_selection_accuracy"),
        "stage3_selection_accuracy_per_seed": [s["last_stage_selection_accuracy"] for s in per_seed],
        "stage3_trial_selection_accuracy": mean_of("last_stage_trial_selection_accuracy"),
        "stage3_trial_selection_accuracy_per_seed": [s["last_stage_trial_selection_accuracy"] for s in per_seed],
        "stage3_seeds_with_a_module_per_opponent": sum(bool(s["last_stage_module_per_opponent"]) for s in per_seed),
        "switch_latency_steps_median": mean_of("switch_latency_steps_median"),
        "false_switches_per_1e4_steps": mean_of("false_switches_per_1e4_steps"),
        "run_dirs": [str(d) for d in run_dirs],
    }


#: the paper's four conditions and the oracle: the first panel of fig7.png
PAPER_CONDITIONS = ("multi_sched", "mono_sched", "multi_nosched", "mono_nosched", "oracle_sched")
#: the other conditions go beside it, this many per panel (with multi_sched and oracle_sched for reference)
PANEL_SIZE = 5


def _comparable(data: dict[str, Any]) -> dict[str, Any]:
    """A run config as the runs see it, for comparing (where the run folders go aside)."""
    return {k: v for k, v in data.items() if k != "output_dir"}


def _differences(a: Any, b: Any, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b), key=str):
            out += _differences(a.get(k, "(absent)"), b.get(k, "(absent)"), f"{path}.{k}" if path else str(k))
        return out
    return [] if a == b else [f"{path or '(top level)'}: {a!r} -> {b!r}"]


def _resolved(data: dict[str, Any], plugins: Any, source: str) -> dict[str, Any]:
    return _comparable(validate_config(data, plugins.registry, source=source).model_dump(mode="json"))


def _set_aside(run_dir: Path) -> Path:
    n, target = 1, run_dir.with_name(run_dir.name + ".replaced")
    while target.exists():
        n += 1
        target = run_dir.with_name(f"{run_dir.name}.replaced-{n}")
    os.replace(run_dir, target)
    return target


def _seed_of(path: Path) -> int | None:
    m = re.fullmatch(r"seed(\d+)", path.name)
    return int(m.group(1)) if m else None


def _run_config(run_dir: Path, plugins: Any) -> dict[str, Any] | None:
    """A run folder's config.yaml, resolved for comparing; None if it is missing or invalid."""
    try:
        data, _ = read_yaml(run_dir / CONFIG)
        return _resolved(data, plugins, str(run_dir / CONFIG))
    except ConfigError:
        return None


def finished_runs(out: Path, base: dict[str, Any], order: list[str]) -> dict[str, list[Path]]:
    """Every finished run of ``base``'s conditions under ``out`` (``out/<condition>/seed<N>`` run with
    that condition's config, whose checkpoint covers its whole schedule), by condition: ``order``'s
    first, then the others by name; runs by seed."""
    plugins = get_plugins()
    found: dict[str, list[Path]] = {}
    conds = [c for c in order if (out / c).is_dir()]
    conds += sorted(p.name for p in out.iterdir() if p.is_dir() and p.name in FIG7_CONDITIONS and p.name not in conds)
    for cond in conds:
        runs = []
        for run in sorted((p for p in (out / cond).iterdir() if _seed_of(p) is not None), key=_seed_of):
            expected = condition_config(base, cond, _seed_of(run), out)
            if trials_done(run) == n_trials(expected) and _run_config(run, plugins) == _resolved(expected, plugins, cond):
                runs.append(run)
        if runs:
            found[cond] = runs
    return found


def write_summary(out: Path, base: dict[str, Any], order: list[str]) -> dict[str, Any]:
    """``out/summary.json`` and ``out/fig7.png`` from every finished run in ``out``."""
    groups = finished_runs(out, base, order)
    seeds = {c: [_seed_of(r) for r in runs] for c, runs in groups.items()}
    lists = list(seeds.values())
    uniform = bool(lists) and all(s == lists[0] for s in lists) and lists[0] == list(range(lists[0][0], lists[0][0] + len(lists[0])))
    window = int(base.get("agent", {}).get("gate", {}).get("window", 10))
    summary = {
        "seeds": len(lists[0]) if uniform else seeds,  # per condition when they differ
        "first_seed": lists[0][0] if uniform else min((s for ss in lists for s in ss), default=None),
        "base_config": base,
        "conditions": {c: summarize_condition(d, window) for c, d in groups.items()},
    }
    with atomic_write(out / "summary.json") as fh:
        fh.write(json.dumps(summary, indent=2).encode("utf-8"))
    if groups:
        paper = [c for c in PAPER_CONDITIONS if c in groups]
        others = [c for c in groups if c not in paper]
        reference = [c for c in ("multi_sched", "oracle_sched") if c in paper] if others else []
        side = [reference + others[i : i + PANEL_SIZE] for i in range(0, len(others), PANEL_SIZE)]
        plot_curves(groups, out / "fig7.png", title="Success rate during learning (cf. paper Fig. 7)",
                    panels=[paper, *side] if paper and others else None)  # fmt: skip
    return summary


def fig7(base: dict[str, Any], out: Path, *, seeds: int, conditions: list[str], workers: int,
         executor: str = "local", on_done: Callable[[JobResult], None] | None = None,
         first_seed: int = 0, force: bool = False,
         on_start: Callable[[int], None] | None = None) -> ExperimentResult:  # fmt: skip
    """Run the conditions x seeds ``first_seed .. first_seed + seeds - 1`` into ``out``, write
    ``out/summary.json`` and ``out/fig7.png`` from every finished run there (:func:`run_conditions`)."""
    order, results, signum = run_conditions(base, out, seeds=seeds, conditions=conditions, workers=workers,
                                            executor=executor, on_done=on_done, first_seed=first_seed, force=force,
                                            on_start=on_start)  # fmt: skip
    return ExperimentResult(write_summary(out, base, order), results, signum)


def run_conditions(base: dict[str, Any], out: Path, *, seeds: int, conditions: list[str], workers: int,
                   executor: str = "local", on_done: Callable[[JobResult], None] | None = None,
                   first_seed: int = 0, force: bool = False,
                   on_start: Callable[[int], None] | None = None,
                   ) -> tuple[list[str], list[JobResult], int | None]:  # fmt: skip
    """Run the conditions x seeds ``first_seed .. first_seed + seeds - 1`` into ``out/<condition>/seed<N>``;
    returns the conditions ``out`` has run so far (in order), the runs of this call and the signal.

    Never destructive: a finished run is kept and skipped, an unfinished one resumed from its
    checkpoint. ``out/experiment.json`` records the resolved base config; a different one (or a
    run whose config differs from its condition's) is refused unless ``force``, which sets the
    differing runs aside (``seedN.replaced``) and starts them again. SIGINT or SIGTERM: see
    :func:`run_jobs`; the returned signal says it came. ``on_start(runs)`` is called once the
    checks passed, before the first run (or skipped run) is reported to ``on_done``."""
    if seeds < 1:
        raise ValueError(f"seeds: {seeds}; at least 1")
    unknown = [c for c in conditions if c not in FIG7_CONDITIONS]
    if unknown:
        known = list(FIG7_CONDITIONS)
        raise ValueError(f"unknown condition '{unknown[0]}'; known: {', '.join(known)}." + did_you_mean(unknown[0], known))
    if not conditions:
        raise ValueError("no condition given")
    plugins = get_plugins()
    resolved_base = _resolved(base, plugins, "the base config")
    planned = []
    for cond in conditions:
        for seed in range(first_seed, first_seed + seeds):
            data = condition_config(base, cond, seed, out)
            planned.append((cond, seed, data, _resolved(data, plugins, f"condition {cond}")))
    if out.exists() and not out.is_dir():
        raise FileExistsError(errno.EEXIST, "exists and is not a folder", str(out))
    spec_path = out / SPEC
    spec = None
    if spec_path.exists():
        try:
            spec = json.loads(spec_path.read_text(encoding="utf-8"))
            spec["base_config"], spec["conditions"]  # noqa: B018  (both must be there)
        except (ValueError, KeyError, TypeError) as exc:
            raise ConfigError(f"{spec_path}: damaged ({exc}); move it away to start the experiment's record again") from None
        if spec["base_config"] != resolved_base and not force:
            diff = _differences(spec["base_config"], resolved_base)
            raise ConfigError(f"{out} holds an experiment with another base config ({'; '.join(diff[:5])}"
                              f"{'; ...' if len(diff) > 5 else ''}): use another --out, or --force to set its "
                              "differing runs aside and run them again")  # fmt: skip
    jobs: list[tuple[dict[str, Any], str]] = []
    skipped: list[JobResult] = []
    checks = []
    for cond, seed, data, resolved in planned:
        run_dir = out / cond / f"seed{seed}"
        if (run_dir / CONFIG).exists():
            existing = _run_config(run_dir, plugins)
            if existing != resolved:
                checks.append((run_dir, existing, resolved))
        jobs.append((data, str(run_dir)))
    if checks and not force:
        run_dir, existing, resolved = checks[0]
        why = "; ".join(_differences(existing, resolved)[:5]) if existing is not None else "its config.yaml is not valid"
        raise ConfigError(f"{run_dir} was run with another config ({why}); {len(checks)} run(s) differ: use another "
                          "--out, or --force to set them aside and run them again")  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    for run_dir, _, _ in checks:  # --force: set aside (never deleted), then run afresh
        print(f"modlearn: {run_dir} was run with another config: moved to {_set_aside(run_dir)}", file=sys.stderr)
    todo = []
    for data, run_dir in jobs:
        done = trials_done(run_dir)
        if done is not None and done == n_trials(data):
            skipped.append(JobResult(run_dir, "finished", done))
        else:
            todo.append((data, run_dir))
    previous = list(spec["conditions"]) if spec and spec["base_config"] == resolved_base else []
    record = {"format": SPEC_FORMAT, "version": SPEC_VERSION, "base_config": resolved_base,
              "conditions": previous + [c for c in conditions if c not in previous]}  # fmt: skip
    with atomic_write(spec_path) as fh:
        fh.write(json.dumps(record, indent=2).encode("utf-8"))
    if on_start:
        on_start(len(planned))
    for res in skipped:
        if on_done:
            on_done(res)
    results, signum = run_jobs(todo, workers=workers, executor=executor, on_done=on_done)
    return record["conditions"], skipped + results, signum


def schedule_policies(schedule: list[dict[str, Any]]) -> list[str]:
    """The opponent policies a schedule names, in order of first appearance."""
    return list(_no_schedule({"schedule": schedule})["schedule"][0].get("choices") or [])


def base_learner(base: dict[str, Any], out: Path, *, seeds: int, first_seed: int = 0, opponents: list[str] | None = None,
                 trials: int = 250, window: int = 100, threshold: float = 0.9, workers: int = 1,
                 executor: str = "local", on_done: Callable[[JobResult], None] | None = None) -> ExperimentResult:  # fmt: skip
    """The base learner: one module (the base config with ``max_modules`` 1 and no new modules)
    against each opponent policy alone, ``trials`` trials per (seed, opponent) run. A run *learns*
    when its success over its last ``window`` trials is at least ``threshold``; writes
    ``out/summary.json`` with every run's success and the fraction of runs that learn (95% Wilson
    interval), overall and per opponent. Never destructive: a finished run of the same config is
    kept and skipped, an unfinished one resumed, one of another config refused. The summary is
    written (and returned) once every run finished; else it is empty and ``signum`` says why."""
    from modlearn.analysis import wilson_interval

    if not 0 < window <= trials:
        raise ValueError(f"window {window} must be in 1..trials ({trials})")
    if seeds < 1:
        raise ValueError(f"seeds: {seeds}; at least 1")
    opponents = list(opponents or schedule_policies(base["schedule"]))
    plugins = get_plugins()
    jobs, runs, skipped = [], [], []
    for opp in opponents:
        for seed in range(first_seed, first_seed + seeds):
            data = _merge(base, MONO)
            data.update({"seed": seed, "name": f"base_{opp}", "output_dir": str(out),
                         "schedule": [{"trials": trials, "opponent": opp}]})  # fmt: skip
            resolved = _resolved(data, plugins, f"base learner against {opp}")
            run_dir = out / opp / f"seed{seed}"
            if (run_dir / CONFIG).exists() and _run_config(run_dir, plugins) != resolved:
                raise ConfigError(f"{run_dir} was run with another config: use another --out")
            runs.append((seed, opp, run_dir))
            if trials_done(run_dir) == trials:
                skipped.append(JobResult(str(run_dir), "finished", trials))
            else:
                jobs.append((data, str(run_dir)))
    out.mkdir(parents=True, exist_ok=True)
    for res in skipped:
        if on_done:
            on_done(res)
    results, signum = run_jobs(jobs, workers=workers, executor=executor, on_done=on_done)
    if signum is not None or any(r.status != "finished" for r in results):
        return ExperimentResult({}, skipped + results, signum)
    first = trials - window
    per_run = []
    for seed, opp, run_dir in runs:
        recs = [r for r in read_metrics(run_dir) if first <= r["trial"] < trials]
        success = sum(r["success"] for r in recs) / len(recs)
        # one module against one opponent: ARI and NMI are 1 (scikit-learn's convention for one class and one cluster)
        per_run.append({"seed": seed, "opponent": opp, "success": success, "learned": success >= threshold,
                        **assignment_scores(recs), "run_dir": str(run_dir)})  # fmt: skip

    def fraction(rows: list[dict[str, Any]]) -> dict[str, Any]:
        k = sum(r["learned"] for r in rows)
        lo, hi = wilson_interval(k, len(rows))
        return {"runs": len(rows), "learned": k, "fraction": k / len(rows), "fraction_ci95": [lo, hi],
                "success_mean": float(np.mean([r["success"] for r in rows]))}  # fmt: skip

    summary = {
        "seeds": seeds,
        "first_seed": first_seed,
        "trials": trials,
        "window": [first, trials - 1],
        "threshold": threshold,
        "base_config": base,
        "all": fraction(per_run),
        "per_opponent": {o: fraction([r for r in per_run if r["opponent"] == o]) for o in opponents},
        "runs": per_run,
    }
    with atomic_write(out / "summary.json") as fh:
        fh.write(json.dumps(summary, indent=2).encode("utf-8"))
    return ExperimentResult(summary, skipped + results, signum)


#: ``modlearn experiment novel``'s default opponents: three known ones, then one never seen before
NOVEL_KNOWN = ("block_left", "block_right", "mark_passer")
NOVEL_NEW = "chase_ball"
#: the learner of the novel experiment: the base config's agent (the fig7 condition ``multi_sched``)
NOVEL_CONDITION = "multi_sched"


def novel_schedule(known: list[str], novel: str, *, turn_trials: int = 150, random_trials: int = 250,
                   novel_trials: int = 400) -> list[dict[str, Any]]:  # fmt: skip
    """Each known opponent alone for ``turn_trials`` trials in turn, then ``random_trials`` random
    among them, then ``novel_trials`` random among them and ``novel``, which none saw before."""
    if not known or len(set(known)) != len(known):
        raise ValueError(f"known opponents: {', '.join(known) or '(none)'}; give one or more, each once")
    if novel in known:
        raise ValueError(f"the novel opponent '{novel}' is one of the known ones ({', '.join(known)})")
    for name, n in (("turn_trials", turn_trials), ("random_trials", random_trials), ("novel_trials", novel_trials)):
        if n < 1:
            raise ValueError(f"{name}: {n}; at least 1")
    return [*({"trials": turn_trials, "opponent": k} for k in known),
            {"trials": random_trials, "opponent": "random", "choices": list(known)},
            {"trials": novel_trials, "opponent": "random", "choices": [*known, novel]}]  # fmt: skip


def novel_run(records: list[dict[str, Any]], novel: str) -> dict[str, Any]:
    """One run of the novel experiment: when the novel opponent came (``first_trial``), the
    modules added in trials against it and how many of its trials came before the first of them
    (``delay_trials``: 0 = a module was added in its first trial; None = never), whether that
    module became its own (the main module of most of its trials in the last stage), the modules
    added in the last stage in trials of the known opponents (false alarms), and the success against
    the known opponents before it came (the stage before) and after (the last stage)."""
    ranges = stage_ranges(records)
    last = [r for r in records if ranges[-1][0] <= r["trial"] <= ranges[-1][1]]
    before = [r for r in records if len(ranges) > 1 and ranges[-2][0] <= r["trial"] <= ranges[-2][1]]
    first = next((r["trial"] for r in records if r["opponent"] == novel), None)
    seen = delay = None
    added: list[int] = []  # the modules added in trials against the novel opponent
    false_alarms = 0
    for r in last:
        n_added = len(r["added_module_at_step"])
        if r["opponent"] == novel:
            seen = 0 if seen is None else seen + 1
            if n_added and delay is None:
                delay = seen
            added += range(r["modules"] - n_added, r["modules"])
        else:
            false_alarms += n_added
    novel_trials = [r for r in last if r["opponent"] == novel]
    main = Counter(m for m in trial_modules(novel_trials) if m >= 0)  # its trials' main modules
    own = main.most_common(1)[0][0] in added if main else None

    def success(rs: list[dict[str, Any]]) -> float | None:
        return sum(r["success"] for r in rs) / len(rs) if rs else None

    return {"first_trial": first, "delay_trials": delay, "modules_added": added, "own_module": own,
            "false_alarms": false_alarms,
            "known_success_before": success([r for r in before if r["opponent"] != novel]),
            "known_success_after": success([r for r in last if r["opponent"] != novel]),
            "novel_success": success(novel_trials)}  # fmt: skip


def novel_summary(out: Path, base: dict[str, Any], known: list[str], novel: str) -> dict[str, Any]:
    """``out/summary.json`` and ``out/novel.png`` of the novel experiment from every finished run in ``out``."""
    runs = finished_runs(out, base, [NOVEL_CONDITION]).get(NOVEL_CONDITION, [])
    if not runs:
        raise ValueError(f"{out}: no finished run of the novel experiment to summarize")
    window = int(base.get("agent", {}).get("gate", {}).get("window", 10))
    cond = summarize_condition(runs, window)
    per_seed = [novel_run(read_metrics(d), novel) for d in runs]

    def mean(key: str) -> float | None:
        vals = [s[key] for s in per_seed if s[key] is not None]
        return float(np.mean(vals)) if vals else None

    last = cond["stages"][-1]
    summary = {
        "seeds": [_seed_of(r) for r in runs],
        "known": list(known),
        "novel": novel,
        "base_config": base,
        "novel_first_trial": [s["first_trial"] for s in per_seed],
        "novel_module_delay_trials": [s["delay_trials"] for s in per_seed],
        "novel_own_module": [s["own_module"] for s in per_seed],
        "novel_modules_added": [s["modules_added"] for s in per_seed],
        "false_alarms_last_stage": [s["false_alarms"] for s in per_seed],
        "final_ari": last["ari_mean"],
        "final_ari_per_seed": last["ari_per_seed"],
        "final_nmi": last["nmi_mean"],
        "final_nmi_per_seed": last["nmi_per_seed"],
        "known_success_before": mean("known_success_before"),
        "known_success_before_per_seed": [s["known_success_before"] for s in per_seed],
        "known_success_after": mean("known_success_after"),
        "known_success_after_per_seed": [s["known_success_after"] for s in per_seed],
        "novel_success": mean("novel_success"),
        "novel_success_per_seed": [s["novel_success"] for s in per_seed],
        **cond,
    }
    with atomic_write(out / "summary.json") as fh:
        fh.write(json.dumps(summary, indent=2).encode("utf-8"))
    plot_curves({NOVEL_CONDITION: runs}, out / "novel.png",
                title=f"Success rate; the last stage brings {novel}, never seen before")  # fmt: skip
    return summary


def novel(base: dict[str, Any], out: Path, *, seeds: int, first_seed: int = 0, known: list[str] | None = None,
          novel: str = NOVEL_NEW, turn_trials: int = 150, random_trials: int = 250, novel_trials: int = 400,
          workers: int = 1, executor: str = "local", on_done: Callable[[JobResult], None] | None = None,
          force: bool = False, on_start: Callable[[int], None] | None = None) -> ExperimentResult:  # fmt: skip
    """K opponents and a novel one: the base config's learner on :func:`novel_schedule` (its own
    schedule replaced), seeds ``first_seed .. first_seed + seeds - 1`` in ``out/multi_sched/seed<N>``
    (kept, resumed or refused as by :func:`run_conditions`); ``out/summary.json`` (:func:`novel_summary`)
    once every run finished, else it is empty and ``signum`` says why."""
    known = list(known or NOVEL_KNOWN)
    schedule = novel_schedule(known, novel, turn_trials=turn_trials, random_trials=random_trials,
                              novel_trials=novel_trials)  # fmt: skip
    data = {**copy.deepcopy(base), "schedule": schedule}
    _, results, signum = run_conditions(data, out, seeds=seeds, conditions=[NOVEL_CONDITION], workers=workers,
                                        executor=executor, on_done=on_done, first_seed=first_seed, force=force,
                                        on_start=on_start)  # fmt: skip
    if signum is not None or any(r.status != "finished" for r in results):
        return ExperimentResult({}, results, signum)
    return ExperimentResult(novel_summary(out, data, known, novel), results, signum)
