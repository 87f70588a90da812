"""Experiments: many runs of a base config under named conditions and seeds (paper Fig. 7)."""

from __future__ import annotations

import copy
import json
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from modlearn.analysis import mean_ci95, success_curve, summarize_run
from modlearn.config import validate_config
from modlearn.gates import FitConfig
from modlearn.plugins import get_plugins
from modlearn.training import read_metrics, train

MONO = {"agent": {"max_modules": 1, "new_module": {"enabled": False}}}
#: the ``*_noopening`` conditions: acting from a trial's first step and putting every trial into its
#: module's model at once (section 3's agent; the rest of the base config unchanged)
NO_OPENING = {"agent": {"opening": {"action": None}, "new_module": {"hold_doubtful": 0}}}
#: the ``*_dither`` conditions: epsilon-greedy exploration (0.1, fading with the state's visits) on top
#: of the model's own (a pair never tried is worth ``unknown_value``)
DITHER = {"agent": {"planner": {"epsilon": 0.1, "epsilon_visits": 100}}}
ORACLE = {"agent": {"gate": {"kind": "oracle"}}}


def _bayes(base: dict[str, Any]) -> dict[str, Any]:
    """The ``bayes`` gate in place of the base's, with the base's settings of the new-module
    evidence that both gates share (:class:`modlearn.gates.FitConfig`)."""
    gate = base.get("agent", {}).get("gate", {})
    return {"agent": {"gate": {"kind": "bayes", **{k: v for k, v in gate.items() if k in FitConfig.model_fields}}}}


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


#: Fig. 7's conditions as changes to the base config (``None`` = the schedule is replaced).
FIG7_CONDITIONS: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {
    "multi_sched": lambda base: {},
    "mono_sched": lambda base: MONO,
    "multi_nosched": _no_schedule,
    "mono_nosched": lambda base: _merge(_no_schedule(base), MONO),
    "oracle_sched": lambda base: ORACLE,
    "oracle_step_sched": lambda base: {"agent": {"gate": {"kind": "oracle", "before_first_action": False}}},
    "multi_sched_noopening": lambda base: NO_OPENING,
    "mono_sched_noopening": lambda base: _merge(NO_OPENING, MONO),
    "oracle_sched_noopening": lambda base: _merge(NO_OPENING, ORACLE),
    "multi_sched_dither": lambda base: DITHER,
    "mono_sched_dither": lambda base: _merge(DITHER, MONO),
    "oracle_sched_dither": lambda base: _merge(DITHER, ORACLE),
    "multi_sched_selfloops": lambda base: {"agent": {"gate": {"state_changes": False}}},
    "multi_sched_bayes": _bayes,
    "multi_nosched_bayes": lambda base: _merge(_no_schedule(base), _bayes(base)),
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


def _job(data: dict[str, Any], run_dir: str) -> str:
    plugins = get_plugins()
    cfg = validate_config(data, plugins.registry, source=f"{run_dir}/config")
    train(cfg, run_dir=Path(run_dir), plugins=plugins)
    return run_dir


def run_jobs(jobs: list[tuple[dict[str, Any], str]], *, workers: int, executor: str = "local",
             on_done: Callable[[str], None] | None = None) -> list[str]:  # fmt: skip
    """Run ``(config, run_dir)`` jobs on local processes or a Ray cluster."""
    if executor == "ray":
        import ray  # optional dependency: pip install "modlearn[ray]"

        if not ray.is_initialized():
            ray.init(address=os.environ.get("RAY_ADDRESS") or None, num_cpus=None if os.environ.get("RAY_ADDRESS") else workers)
        remote = ray.remote(num_cpus=1)(_job)
        refs = [remote.remote(d, r) for d, r in jobs]
        done = []
        for ref in refs:
            done.append(ray.get(ref))
            if on_done:
                on_done(done[-1])
        return done
    if executor != "local":
        raise ValueError(f"unknown executor '{executor}'; use 'local' or 'ray'")
    if workers <= 1:
        done = []
        for d, r in jobs:
            done.append(_job(d, r))
            if on_done:
                on_done(done[-1])
        return done
    done = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(_job, d, r) for d, r in jobs]
        for fut in as_completed(futures):
            done.append(fut.result())
            if on_done:
                on_done(done[-1])
    return done


def summarize_condition(run_dirs: list[Path], window: int) -> dict[str, Any]:
    per_seed = [summarize_run(read_metrics(d), window=window) for d in run_dirs]
    n_stages = len(per_seed[0]["stages"])
    stages = []
    for i in range(n_stages):
        vals = [s["stages"][i]["success"] for s in per_seed]
        lo, hi = mean_ci95(vals)
        stages.append({"trials": per_seed[0]["stages"][i]["trials"], "success_mean": float(np.mean(vals)),
                       "success_ci95": [lo, hi], "success_per_seed": vals})  # fmt: skip

    def mean_of(key: str) -> float | None:
        vals = [s[key] for s in per_seed if s[key] is not None]
        return float(np.mean(vals)) if vals else None

    return {
        "stages": stages,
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


def plot_curves(groups: dict[str, list[Path]], path: Path, *, window: int = 50, title: str = "",
                panels: list[list[str]] | None = None) -> None:  # fmt: skip
    """Success rate over the last ``window`` trials, mean over runs with a 95% band (Fig. 7);
    ``panels``: the group names of each side-by-side panel (default: all in one)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [p for p in (panels or [list(groups)]) if p]
    colors = plt.get_cmap("tab20" if len(groups) > 10 else "tab10")
    style = {name: (colors(i % colors.N), "-" if i < colors.N else "--") for i, name in enumerate(groups)}
    fig, axes = plt.subplots(1, len(panels), figsize=(8 * len(panels), 4.5), squeeze=False, sharey=True)
    for ax, names in zip(axes[0], panels, strict=True):
        for name in names:
            dirs = groups[name]
            curves = [success_curve(read_metrics(d), window) for d in dirs]
            n = min(len(c) for c in curves)
            arr = np.stack([c[:n] for c in curves])
            mean = arr.mean(axis=0)
            x = np.arange(1, n + 1)
            color, line = style[name]
            ax.plot(x, mean, color=color, linestyle=line, label=f"{name} (n={len(dirs)})")
            if len(dirs) > 1:
                half = 1.96 * arr.std(axis=0, ddof=1) / np.sqrt(len(dirs))
                ax.fill_between(x, mean - half, mean + half, color=color, alpha=0.12)
        ax.set_xlabel("trial")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    axes[0][0].set_ylabel(f"success rate (last {window} trials)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig7(base: dict[str, Any], out: Path, *, seeds: int, conditions: list[str], workers: int,
         executor: str = "local", on_done: Callable[[str], None] | None = None,
         first_seed: int = 0) -> dict[str, Any]:  # fmt: skip
    """Run the conditions x seeds ``first_seed .. first_seed + seeds - 1``, write ``out/summary.json``
    and ``out/fig7.png``."""
    out.mkdir(parents=True, exist_ok=True)
    plugins = get_plugins()
    jobs, groups = [], {}
    for cond in conditions:
        if cond not in FIG7_CONDITIONS:
            raise ValueError(f"unknown condition '{cond}'; known: {', '.join(FIG7_CONDITIONS)}")
        for seed in range(first_seed, first_seed + seeds):
            data = condition_config(base, cond, seed, out)
            validate_config(data, plugins.registry, source=f"condition {cond}")
            run_dir = out / cond / f"seed{seed}"
            if (run_dir / "metrics.jsonl").exists():
                import shutil

                shutil.rmtree(run_dir)
            jobs.append((data, str(run_dir)))
            groups.setdefault(cond, []).append(run_dir)
    run_jobs(jobs, workers=workers, executor=executor, on_done=on_done)
    window = int(base.get("agent", {}).get("gate", {}).get("window", 10))
    summary = {
        "seeds": seeds,
        "first_seed": first_seed,
        "base_config": base,
        "conditions": {c: summarize_condition(d, window) for c, d in groups.items()},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    paper = [c for c in PAPER_CONDITIONS if c in groups]
    others = [c for c in groups if c not in paper]
    reference = [c for c in ("multi_sched", "oracle_sched") if c in paper] if others else []
    side = [reference + others[i : i + PANEL_SIZE] for i in range(0, len(others), PANEL_SIZE)]
    plot_curves(groups, out / "fig7.png", title="Success rate during learning (cf. paper Fig. 7)",
                panels=[paper, *side] if paper and others else None)  # fmt: skip
    return summary
