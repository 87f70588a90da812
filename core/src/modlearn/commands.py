"""The built-in commands ``plugins``, ``config validate|show|schema``, ``train``, ``eval``, ``replay``,
``plot`` and ``experiment fig7|base|novel``, added to the command line through the plugins' hook
(:func:`modlearn_register_commands`)."""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from modlearn import __version__
from modlearn.cli_common import (
    ExecutorOption,
    ExploreOption,
    KindOption,
    OpponentOption,
    ProgressReport,
    RayAddressOption,
    RerunOption,
    SetOption,
    err,
    fail,
    load_or_exit,
    out,
    print_notes,
)
from modlearn.config import ConfigError, config_schema, read_yaml, validate_any, validate_config
from modlearn.hookspecs import hookimpl
from modlearn.plugins import get_plugins


@hookimpl
def modlearn_register_commands(app: typer.Typer) -> None:
    app.command("plugins")(plugins_command)
    config_app = typer.Typer(help="Check and describe experiment configs.", no_args_is_help=True)
    config_app.command("validate")(config_validate)
    config_app.command("show")(config_show)
    config_app.command("schema")(config_schema_command)
    app.add_typer(config_app, name="config")
    app.command("train")(train_command)
    app.command("eval")(eval_command)
    app.command("replay")(replay_command)
    app.command("plot")(plot_command)
    experiment_app = typer.Typer(help="Reproduce the paper's experiments.", no_args_is_help=True)
    experiment_app.command("fig7")(fig7_command)
    experiment_app.command("base")(base_command)
    experiment_app.command("novel")(novel_command)
    app.add_typer(experiment_app, name="experiment")


def plugins_command(as_json: Annotated[bool, typer.Option("--json", help="machine-readable output")] = False) -> None:
    """List the plugins found, their versions, what they registered, and load errors."""
    plugins = get_plugins()
    rows = [pi.as_dict() for pi in plugins.info.values()]
    if as_json:
        print(json.dumps({"modlearn": __version__, "plugins": rows}, indent=2))
        return
    table = Table(title=f"modlearn {__version__} plugins")
    for col in ("name", "distribution", "version", "status", "components"):
        table.add_column(col, overflow="fold")  # wrap long names instead of cutting them off
    for r in rows:
        status = r["status"] if not r["error"] else f"{r['status']} (below)"
        table.add_row(r["name"], r["distribution"] or "-", r["version"] or "-", status, "\n".join(r["components"]))
    out.print(table)
    for r in rows:  # whole, on their own lines: a reason cut off by the table's width is no reason
        if r["error"]:
            out.print(f"{r['name']} {r['status']}: {r['error']}", markup=False, soft_wrap=True)


def config_validate(
    file: Annotated[Path, typer.Argument(help="a training (train, experiment) or deploy YAML file")],
    set_: SetOption = None,
    kind: KindOption = None,
) -> None:
    """Validate FILE against the schema of the loaded plugins (a training or a deploy config)."""
    from modlearn.config import apply_overrides, config_models, guess_kind

    registry = get_plugins().registry
    data, root = read_yaml(file)
    kind = kind or guess_kind(data)
    model = config_models(registry).get(kind)
    notes: list[str] = []
    data, applied = apply_overrides(data, set_ or [], model, notes)
    kind, cfg = validate_any(data, registry, kind=kind, source=str(file), root=root, overrides=applied)
    print_notes(notes)
    if kind == "deploy":
        out.print(f"{file}: valid deploy config (drive {cfg.drive.kind}, perception {cfg.perception.kind}, "
                  f"{cfg.rate_hz:g} Hz)", markup=False, soft_wrap=True)  # fmt: skip
        return
    out.print(f"{file}: valid ({cfg.environment.kind}, {cfg.agent.predictor.kind}/{cfg.agent.planner.kind}, "
              f"gate {cfg.agent.gate.kind}, {sum(s.trials for s in cfg.schedule)} trials)", markup=False, soft_wrap=True)  # fmt: skip


def config_show(
    file: Annotated[Path, typer.Argument(help="a training (train, experiment) or deploy YAML file")],
    set_: SetOption = None,
    kind: KindOption = None,
) -> None:
    """Print FILE's config as it is run, in YAML: the --set overrides applied, validated, every
    default filled in (for a training config, what a run writes to its config.yaml)."""
    import yaml

    from modlearn.config import apply_overrides, config_models, guess_kind

    registry = get_plugins().registry
    data, root = read_yaml(file)
    kind = kind or guess_kind(data)
    notes: list[str] = []
    data, applied = apply_overrides(data, set_ or [], config_models(registry).get(kind), notes)
    _, cfg = validate_any(data, registry, kind=kind, source=str(file), root=root, overrides=applied)
    print_notes(notes)
    from modlearn.training import config_to_data

    sys.stdout.write(yaml.safe_dump(config_to_data(cfg), sort_keys=False))


def config_schema_command(kind: KindOption = None) -> None:
    """Print the JSON Schema of configs (every loaded plugin's components included): of one kind,
    or by default of any config the command line takes."""
    print(json.dumps(config_schema(get_plugins().registry, kind), indent=2))


def train_command(
    config: Annotated[Path | None, typer.Argument(help="experiment YAML (not needed with --resume)")] = None,
    set_: SetOption = None,
    seed: Annotated[
        int | None, typer.Option("--seed", min=0, help="the run's seed, instead of the config's (and of any --set seed=)")
    ] = None,
    run_dir: Annotated[
        Path | None,
        typer.Option("--out", "-o", "--run-dir",
                     help="the run directory to write (default: a new folder under the config's output_dir); "
                          "--run-dir is the same option under its older name"),
    ] = None,  # fmt: skip
    resume: Annotated[Path | None, typer.Option("--resume", help="continue the run in this directory")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="no progress on stderr")] = False,
    max_trials: Annotated[
        int | None, typer.Option("--max-trials", min=0, help="stop after this many trials (resume later to finish)")
    ] = None,
) -> None:
    """Train the modular learner in simulation per CONFIG. Progress goes to stderr (a bar with an
    ETA on a terminal, plain lines otherwise), the run's summary to stdout. SIGINT (Ctrl-C) or
    SIGTERM stops at the end of the current trial with a checkpoint (exit 130 / 143); --resume
    continues exactly."""
    from modlearn.training import CONFIG, TrainingInterrupted, checkpoint_folder, load_run_config, read_metrics, train

    plugins = get_plugins()
    if resume is not None:
        if config is not None or set_ or run_dir is not None or seed is not None:
            given = ", ".join(x for x, v in (("CONFIG", config), ("--set", set_), ("--out", run_dir), ("--seed", seed))
                              if v is not None and v != [])  # fmt: skip
            fail(f"--resume continues a run with the config it was started with ({resume / CONFIG}): {given} cannot "
                 "be given with it; start a new run to change the config")  # fmt: skip
        if not (resume / CONFIG).is_file():
            fail(f"{resume}: not a run directory (no {CONFIG})")
        try:
            cfg = load_run_config(resume, plugins)
        except ConfigError as exc:
            fail(str(exc))
        target = resume
    elif config is None:
        fail("train needs a CONFIG file or --resume RUN_DIR")
        return
    else:
        overrides = [*(set_ or []), *([f"seed={seed}"] if seed is not None else [])]
        cfg, target = load_or_exit(config, overrides), run_dir
    total = sum(s.trials for s in cfg.schedule)
    start = 0
    folder = checkpoint_folder(resume) if resume is not None else None
    if folder is not None:  # where the count starts; the checkpoint itself is checked by train()
        try:
            start = int(json.loads((folder / "progress.json").read_text())["trials_done"])
        except (OSError, ValueError, KeyError, TypeError):
            start = 0
    with ProgressReport(f"{cfg.name} seed {cfg.seed}", total, completed=start, enabled=not quiet) as progress:

        def on_trial(rec, recent) -> None:
            rate = sum(recent) / len(recent)
            progress.update(rec["trial"] + 1, f"success(last {len(recent)}) {rate:.2f}  modules {rec['modules']}  "
                                              f"{rec['opponent']}")  # fmt: skip

        def notify(message: str) -> None:
            print(f"modlearn: {message}", file=sys.stderr, flush=True)

        try:
            run = train(cfg, run_dir=target, resume=resume is not None, plugins=plugins, on_trial=on_trial,
                        stop_after=max_trials, notify=notify)  # fmt: skip
        except TrainingInterrupted as exc:
            progress.stop()
            fail(exc.message, exc.exit_code)
        except ConfigError as exc:
            fail(str(exc))
        except ValueError as exc:
            fail(f"error: {exc}")
        except OSError as exc:
            where = exc.filename or (target if target is not None else cfg.output_dir)
            message = f"error: {where}: {exc.strerror or exc}"
            # the run the failed write belongs to: its checkpoint stands
            found = [d for d in Path(where).parents[:3] if (d / CONFIG).is_file() and checkpoint_folder(d)]
            if found:
                try:
                    done = json.loads((checkpoint_folder(found[0]) / "progress.json").read_text())["trials_done"]
                    message += f"; the checkpoint after trial {done} stands"
                except (OSError, ValueError, KeyError, TypeError):
                    message += "; the last checkpoint stands"
                message += f": continue with modlearn train --resume {found[0]} once the cause is fixed"
            fail(message, 1)
        except KeyboardInterrupt:
            fail("interrupted; the last checkpoint stands: continue with --resume", 130)
    recs = read_metrics(run.directory)
    last = recs[-50:]
    out.print(f"run: {run.directory}  trials {len(recs)}/{total}  success(last {len(last)}) "
              f"{sum(r['success'] for r in last) / max(1, len(last)):.2f}  modules {recs[-1]['modules'] if recs else 1}",
              markup=False, highlight=False, soft_wrap=True)  # fmt: skip


def eval_command(
    run_dir: Annotated[Path, typer.Argument(help="a run directory")],
    trials: Annotated[int, typer.Option(min=1, help="trials per opponent policy")] = 50,
    opponent: OpponentOption = None,
    explore: ExploreOption = False,
    output: Annotated[Path | None, typer.Option("--out", "-o", help="also write the result to this JSON file")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the result as JSON")] = False,
    greedy: Annotated[bool, typer.Option("--greedy", hidden=True, help="the default now; kept for old scripts")] = False,
) -> None:
    """Evaluate a run's policy (gate included, learning off) against each opponent policy: greedy
    unless --explore. Writes nothing unless --out FILE.json is given."""
    from modlearn.training import evaluate

    if greedy and explore:
        fail("--greedy and --explore contradict each other: evaluation is greedy by default (--greedy is no longer "
             "needed); --explore keeps the planners' exploration")  # fmt: skip
    if not (run_dir / "config.yaml").exists():
        fail(f"{run_dir}: not a run directory (no config.yaml)")
    if output is not None:  # checked before the evaluation runs, so that a bad place loses no result
        if output.is_dir():
            fail(f"--out {output}: is a folder; give a file name ending in .json")
        if output.suffix != ".json":
            fail(f"--out {output}: the result is JSON: give a file name ending in .json")
        output.parent.mkdir(parents=True, exist_ok=True)
    try:
        result = evaluate(run_dir, trials=trials, greedy=not explore, opponents=opponent or None)
    except (ConfigError, ValueError) as exc:
        where = "--opponent: " if opponent and "opponent policy" in str(exc) else ""
        fail(f"error: {where}{exc}")
    if output is not None:
        from modlearn.io import atomic_write

        with atomic_write(output) as fh:
            fh.write((json.dumps(result, indent=2) + "\n").encode("utf-8"))
    if as_json:
        print(json.dumps(result, indent=2))
        return
    mode = "exploring" if explore else "greedy"
    out.print(f"{run_dir}: {result['trials_trained']} trials trained, {result['modules']} modules, {mode}",
              markup=False, highlight=False, soft_wrap=True)  # fmt: skip
    for policy, r in result["policies"].items():
        out.print(f"  {policy:>14}: success {r['success']:.2f}  (95% CI {r['ci95'][0]:.2f}-{r['ci95'][1]:.2f}, "
                  f"{r['trials']} trials)", markup=False, highlight=False, soft_wrap=True)  # fmt: skip
    if output is not None:
        out.print(f"wrote {output}", markup=False, highlight=False, soft_wrap=True)


def replay_command(
    run_dir: Annotated[Path, typer.Argument(help="a run directory")],
    output: Annotated[Path, typer.Option("--out", "-o", help="the video to write: FILE.mp4 or FILE.gif")],
    trials: Annotated[int, typer.Option(min=1, help="trials per opponent policy")] = 1,
    opponent: OpponentOption = None,
    explore: ExploreOption = False,
) -> None:
    """Watch a run's agent (its last checkpoint, learning off) play in its environment: every
    simulated frame to an mp4 or gif, a band below with the trial, opponent, selected module,
    action and the gate's signal per module. Needs the extra modlearn\\[video]."""
    from modlearn.replay import replay
    from modlearn.training import CONFIG

    if not (run_dir / CONFIG).is_file():
        fail(f"{run_dir}: not a run directory (no {CONFIG})")
    try:
        result = replay(run_dir, output, trials=trials, opponents=opponent or None, explore=explore,
                        on_trial=lambda r: err.print(f"{r['opponent']}: {r['outcome']} after {r['steps']} steps, "
                                                     f"{r['frames']} frames", markup=False, highlight=False,
                                                     soft_wrap=True))  # fmt: skip
    except (ConfigError, ValueError, ImportError) as exc:
        fail(str(exc) if str(exc).startswith("error") else f"error: {exc}")
    out.print(f"wrote {result['out']}: {len(result['trials'])} trials, {result['frames']} frames at "
              f"{result['fps']:.3g} fps", markup=False, highlight=False, soft_wrap=True)  # fmt: skip


def plot_command(
    run_dirs: Annotated[list[Path], typer.Argument(help="run directories (or folders of them)")],
    output: Annotated[
        Path | None, typer.Option("--out", "-o", help="PNG file (default: success.png, with --switching switching.png)")
    ] = None,
    window: Annotated[int, typer.Option(min=1, help="success rate over this many trials")] = 50,
    switching: Annotated[
        bool, typer.Option("--switching", help="one run's module switching per step (cf. paper Fig. 6): each "
                                               "module's gating signal, the selected module, the true opponent")
    ] = False,  # fmt: skip
    trials: Annotated[
        str | None, typer.Option("--trials", help="with --switching: trials A:B, a Python slice (248:256 is trials "
                                                  "248-255; default: the whole run)")
    ] = None,  # fmt: skip
) -> None:
    """Fig. 7-style success-rate curves of runs (runs under one folder are averaged, with a 95%
    band over them), or with --switching the module switching of one run."""
    from modlearn.analysis import parse_trial_range

    if trials is not None and not switching:
        fail("--trials chooses the trials of --switching; the success curves show every trial")
    if output is not None and output.suffix.lower() != ".png":
        fail(f"--out {output}: the plot is a PNG: give a file name ending in .png")
    try:
        import matplotlib  # noqa: F401
        import scipy  # noqa: F401
    except ImportError as exc:
        fail(f"plotting needs the 'plot' extra ({exc.name} is not installed): pip install 'modlearn[plot]'")
    if switching:
        from modlearn.plots import plot_switching
        from modlearn.training import read_metrics

        if len(run_dirs) != 1 or not (run_dirs[0] / "metrics.jsonl").exists():
            fail(f"--switching plots one run: give one run directory (with a metrics.jsonl), not "
                 f"{', '.join(map(str, run_dirs))}")  # fmt: skip
        run = run_dirs[0]
        try:
            n = len(read_metrics(run))
        except ValueError as exc:
            fail(f"error: {exc}")
        if n == 0:
            fail(f"{run}: metrics.jsonl holds no trial yet")
        try:
            first, stop = parse_trial_range(trials, n) if trials is not None else (0, n)
        except ValueError as exc:
            fail(f"--trials {exc}")
        output = output or Path("switching.png")
        try:
            plot_switching(run, output, first=first, stop=stop)
        except ValueError as exc:
            fail(f"{run}: {exc}")
        out.print(f"wrote {output} (trials {first}-{stop - 1})", markup=False, highlight=False, soft_wrap=True)
        return
    from modlearn.plots import plot_curves

    groups: dict[str, list[Path]] = {}
    for d in run_dirs:
        if (d / "metrics.jsonl").exists():
            groups.setdefault(d.name, []).append(d)
        else:
            subs = sorted(p.parent for p in d.glob("*/metrics.jsonl"))
            if not subs:
                fail(f"{d}: no metrics.jsonl in it or its sub-folders")
            groups[d.name] = subs
    output = output or Path("success.png")
    plot_curves(groups, output, window=window)
    out.print(f"wrote {output}", markup=False, highlight=False, soft_wrap=True)


def _experiment_base(config: Path, set_: list[str] | None) -> dict[str, Any]:
    """An experiment's base config: CONFIG with the --set overrides, validated (notes printed)."""
    from modlearn.config import apply_overrides, experiment_model

    registry = get_plugins().registry
    base, root = read_yaml(config)
    notes: list[str] = []
    base, applied = apply_overrides(base, set_ or [], experiment_model(registry), notes)
    validate_config(base, registry, source=str(config), root=root, overrides=applied)
    print_notes(notes)
    return base

def fig7_command(
    config: Annotated[Path, typer.Option("--config", help="base config")] = Path("examples/passing.yaml"),
    seeds: Annotated[int, typer.Option(min=1, help="seeds per condition")] = 10,
    first_seed: Annotated[int, typer.Option(min=0, help="the first seed (seeds first .. first + N - 1)")] = 0,
    output: Annotated[Path, typer.Option("--out", help="output folder")] = Path("runs/fig7"),
    conditions: Annotated[str, typer.Option(help="comma list of conditions")] = (
        "multi_sched,mono_sched,multi_nosched,oracle_sched,multi_sched_bayes,multi_nosched_bayes,multi_sched_paper"
    ),
    workers: Annotated[int, typer.Option(min=1, help="parallel processes")] = os.cpu_count() or 1,
    executor: ExecutorOption = "local",
    ray_address: RayAddressOption = None,
    set_: SetOption = None,
    force: RerunOption = False,
) -> None:
    """The paper's Fig. 7: multi-module vs monolithic, with and without the schedule, plus the oracle.

    Rerunning into the same --out keeps the finished runs and resumes the unfinished ones; Ctrl-C
    or SIGTERM starts no new run and stops the running ones at a trial boundary with a checkpoint.
    """
    import shlex

    from modlearn.experiment import fig7

    base = _experiment_base(config, set_)
    _check_executor(executor, ray_address)
    names = [c.strip() for c in conditions.split(",") if c.strip()]
    total = len(names) * seeds
    prog = ProgressReport("fig7", total, unit="runs")
    try:
        result = fig7(base, output, seeds=seeds, conditions=names, workers=workers, executor=executor,
                      on_done=lambda res: prog.advance() if res.status == "finished" else None,
                      first_seed=first_seed, force=force, on_start=lambda _: prog.start())  # fmt: skip
    finally:
        prog.stop()
    for name, c in result.summary["conditions"].items():
        stages = "  ".join(f"{s['success_mean']:.2f}" for s in c["stages"])
        acc = c["stage3_selection_accuracy"]
        out.print(f"{name:>20}: stage success {stages}  modules {c['final_modules']}  "
                  f"sel.acc {'-' if acc is None else f'{acc:.2f}'}", markup=False, soft_wrap=True)  # fmt: skip
    n_runs = sum(len(c["run_dirs"]) for c in result.summary["conditions"].values())
    out.print(f"wrote {output / 'summary.json'} and {output / 'fig7.png'} ({n_runs} finished runs)", markup=False,
              soft_wrap=True)  # fmt: skip
    for res in result.with_status("failed"):
        err.print(f"{res.run_dir}: failed: {res.error}", markup=False, soft_wrap=True)
    if result.signum is not None or result.with_status("failed"):
        again = ["modlearn", "experiment", "fig7", "--config", str(config), "--seeds", str(seeds), "--first-seed",
                 str(first_seed), "--out", str(output), "--conditions", ",".join(names), "--workers", str(workers),
                 "--executor", executor]  # fmt: skip
        for assignment in set_ or []:
            again += ["--set", assignment]
        stopped = result.with_status("interrupted")
        at = ", ".join(f"{Path(r.run_dir).parent.name}/{Path(r.run_dir).name} at trial {r.trials_done}" for r in stopped)
        finished, waiting = len(result.with_status("finished")), len(result.with_status("cancelled"))
        pending = total - finished - len(result.with_status("failed"))
        what = (f"interrupted by {signal.Signals(result.signum).name}" if result.signum is not None
                else f"{len(result.with_status('failed'))} run(s) failed")  # fmt: skip
        err.print(f"{what}: {finished} of {total} runs finished" + (f", {len(stopped)} stopped with a checkpoint ({at})"
                  if stopped else "") + (f", {waiting} not started" if waiting else "")
                  + (f"; continue ({pending} to go) with: {shlex.join(again)}" if pending else ""),
                  markup=False, soft_wrap=True)  # fmt: skip
        raise typer.Exit(128 + result.signum if result.signum is not None else 1)


def _check_executor(executor: str, ray_address: str | None) -> None:
    """``--executor`` checked before anything is written; ``--ray-address``: the cluster Ray
    connects to (what ``RAY_ADDRESS`` says otherwise)."""
    from modlearn.experiment import check_executor

    try:
        check_executor(executor)
    except ValueError as exc:
        fail(str(exc))
    if ray_address:
        os.environ["RAY_ADDRESS"] = ray_address


def _stop_if_unfinished(result: Any) -> None:
    """An experiment's failed runs, one line each, and, if any failed or a signal stopped it, the
    message that no summary was written and the exit (128 + the signal, else 1)."""
    for res in result.with_status("failed"):
        err.print(f"{res.run_dir}: failed: {res.error}", markup=False, soft_wrap=True)
    if result.signum is not None or result.with_status("failed"):
        what = (f"interrupted by {signal.Signals(result.signum).name}" if result.signum is not None
                else f"{len(result.with_status('failed'))} run(s) failed")  # fmt: skip
        err.print(f"{what}: no summary written; the same command continues the unfinished runs", markup=False,
                  soft_wrap=True)  # fmt: skip
        raise typer.Exit(128 + result.signum if result.signum is not None else 1)


def base_command(
    config: Annotated[Path, typer.Option("--config", help="base config")] = Path("examples/passing.yaml"),
    seeds: Annotated[int, typer.Option(min=1, help="seeds per opponent")] = 10,
    first_seed: Annotated[int, typer.Option(min=0, help="the first seed (seeds first .. first + N - 1)")] = 0,
    output: Annotated[Path, typer.Option("--out", help="output folder")] = Path("runs/base"),
    opponents: Annotated[
        str | None, typer.Option(help="comma list of opponent policies (default: those of the config's schedule)")
    ] = None,
    trials: Annotated[int, typer.Option(min=1, help="trials per run")] = 250,
    window: Annotated[int, typer.Option(min=1, help="success is measured over the last this many trials")] = 100,
    threshold: Annotated[float, typer.Option(min=0.0, max=1.0, help="a run learns if its success reaches this")] = 0.9,
    workers: Annotated[int, typer.Option(min=1, help="parallel processes")] = 1,
    executor: ExecutorOption = "local",
    ray_address: RayAddressOption = None,
    set_: SetOption = None,
) -> None:
    """The base learner: one module against each opponent alone; the fraction of (seed, opponent)
    runs whose success over the last WINDOW trials reaches THRESHOLD.

    Rerunning into the same --out keeps the finished runs and resumes the unfinished ones."""
    from modlearn.experiment import base_learner, schedule_policies

    base = _experiment_base(config, set_)
    _check_executor(executor, ray_address)
    if window > trials:
        fail(f"--window {window} must be between 1 and --trials ({trials})")
    names = [c.strip() for c in opponents.split(",") if c.strip()] if opponents else schedule_policies(base["schedule"])
    prog = ProgressReport("base", seeds * len(names), unit="runs")
    try:
        prog.start()
        result = base_learner(base, output, seeds=seeds, first_seed=first_seed, opponents=names, trials=trials,
                              window=window, threshold=threshold, workers=workers, executor=executor,
                              on_done=lambda res: prog.advance() if res.status == "finished" else None)  # fmt: skip
    finally:
        prog.stop()
    _stop_if_unfinished(result)
    summary = result.summary
    opps = list(summary["per_opponent"])
    table = Table(title=f"success over trials {summary['window'][0]}-{summary['window'][1]}")
    table.add_column("seed")
    for o in opps:
        table.add_column(o)
    cell = {(r["seed"], r["opponent"]): r for r in summary["runs"]}
    for seed in range(first_seed, first_seed + seeds):
        table.add_row(str(seed), *(f"{cell[seed, o]['success']:.2f}{' *' if cell[seed, o]['learned'] else ''}"
                                   for o in opps))  # fmt: skip
    out.print(table)
    for name, f in [*summary["per_opponent"].items(), ("all", summary["all"])]:
        lo, hi = f["fraction_ci95"]
        out.print(f"{name:>12}: {f['learned']}/{f['runs']} runs reach {threshold} (fraction {f['fraction']:.2f}, "
                  f"95% CI {lo:.2f}-{hi:.2f}), mean success {f['success_mean']:.2f}", markup=False,
                  soft_wrap=True)  # fmt: skip
    out.print(f"wrote {output / 'summary.json'}", markup=False, soft_wrap=True)


def novel_command(
    config: Annotated[Path, typer.Option("--config", help="base config (its schedule is replaced)")] = Path(
        "examples/passing.yaml"
    ),
    seeds: Annotated[int, typer.Option(min=1, help="seeds")] = 10,
    first_seed: Annotated[int, typer.Option(min=0, help="the first seed (seeds first .. first + N - 1)")] = 0,
    output: Annotated[Path, typer.Option("--out", help="output folder")] = Path("runs/novel"),
    known: Annotated[
        str, typer.Option(help="comma list of the known opponent policies")
    ] = "block_left,block_right,mark_passer",
    novel: Annotated[str, typer.Option(help="the opponent policy that comes in the last stage")] = "chase_ball",
    turn_trials: Annotated[int, typer.Option(min=1, help="trials of each known opponent alone")] = 150,
    random_trials: Annotated[int, typer.Option(min=1, help="trials random among the known ones")] = 250,
    novel_trials: Annotated[
        int, typer.Option(min=1, help="trials random among the known ones and the novel one")
    ] = 400,
    workers: Annotated[int, typer.Option(min=1, help="parallel processes")] = 1,
    executor: ExecutorOption = "local",
    ray_address: RayAddressOption = None,
    set_: SetOption = None,
    force: RerunOption = False,
) -> None:
    """K opponents and a novel one: each known opponent alone in turn, then random among them, then
    random among them and a novel one; when the novel one got a module, the adjusted Rand index of
    modules and opponents, the success against the known ones before and after.

    Rerunning into the same --out keeps the finished runs and resumes the unfinished ones."""
    from modlearn.experiment import novel as novel_experiment

    base = _experiment_base(config, set_)
    _check_executor(executor, ray_address)
    names = [c.strip() for c in known.split(",") if c.strip()]
    prog = ProgressReport("novel", seeds, unit="runs")
    try:
        result = novel_experiment(base, output, seeds=seeds, first_seed=first_seed, known=names, novel=novel.strip(),
                                  turn_trials=turn_trials, random_trials=random_trials, novel_trials=novel_trials,
                                  workers=workers, executor=executor, force=force, on_start=lambda _: prog.start(),
                                  on_done=lambda res: prog.advance() if res.status == "finished" else None)  # fmt: skip
    finally:
        prog.stop()
    _stop_if_unfinished(result)
    s = result.summary

    def num(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}"

    table = Table(title=f"novel opponent {s['novel']} after {', '.join(s['known'])}")
    for col in ("seed", "first trial", "delay (its trials)", "own module", "false alarms", "known before",
                "known after", "final ARI"):  # fmt: skip
        table.add_column(col)
    for i, seed in enumerate(s["seeds"]):
        delay = s["novel_module_delay_trials"][i]
        table.add_row(str(seed), str(s["novel_first_trial"][i]), "never" if delay is None else str(delay),
                      str(s["novel_own_module"][i]), str(s["false_alarms_last_stage"][i]),
                      num(s["known_success_before_per_seed"][i]), num(s["known_success_after_per_seed"][i]),
                      num(s["final_ari_per_seed"][i]))  # fmt: skip
    out.print(table)
    stages = "  ".join(f"{st['success_mean']:.2f}" for st in s["stages"])
    out.print(f"stage success {stages}; final ARI {num(s['final_ari'])}, NMI {num(s['final_nmi'])}; known "
              f"opponents' success {num(s['known_success_before'])} before, {num(s['known_success_after'])} after",
              markup=False, soft_wrap=True)  # fmt: skip
    out.print(f"wrote {output / 'summary.json'} and {output / 'novel.png'}", markup=False, soft_wrap=True)
