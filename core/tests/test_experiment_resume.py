"""``modlearn experiment`` loses nothing: a real signal to a real experiment stops it with
checkpoints, a rerun into the same ``--out`` finishes it, and the summary equals the uninterrupted
experiment's; finished runs are kept, a different config is refused unless ``--force``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from conftest import TOY_CONFIG
from modlearn.experiment import fig7, trials_done

MODLEARN = [sys.executable, "-c", "from modlearn.cli import main; main()"]
#: the toy task, long enough that a signal comes while runs are going and others wait
CONFIG = TOY_CONFIG.replace("trials: 20, opponent: push", "trials: 60, opponent: push").replace(
    "trials: 20, opponent: pull", "trials: 60, opponent: pull").replace("trials: 30", "trials: 90")  # fmt: skip
TOTAL = 210
ARGS = ["experiment", "fig7", "--config", "toy.yaml", "--seeds", "2", "--conditions", "multi_sched,mono_sched",
        "--workers", "2"]  # fmt: skip


def start(toy_dist, cwd, out):
    env = dict(os.environ, PYTHONPATH=str(toy_dist))
    return subprocess.Popen(MODLEARN + ARGS + ["--out", out], cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip


def finish(proc, timeout=300):
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def lines(path: Path) -> int:
    try:
        return path.read_bytes().count(b"\n")
    except OSError:
        return 0


def interrupt(toy_dist, cwd, out, signum):
    """Start the experiment, send ``signum`` once the first run is 20 trials in (waiting on the
    files it writes, no fixed sleep), and return (exit code, stderr)."""
    proc = start(toy_dist, cwd, out)
    first = cwd / out / "multi_sched" / "seed0" / "metrics.jsonl"
    deadline = time.monotonic() + 120
    while lines(first) < 20 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the experiment ended before it could be interrupted"
    proc.send_signal(signum)
    code, _, err = finish(proc)
    return code, err


def without_paths(summary):
    s = json.loads(json.dumps(summary))
    for c in s["conditions"].values():
        c.pop("run_dirs")
    return s


@pytest.fixture
def workdir(tmp_path):
    (tmp_path / "toy.yaml").write_text(CONFIG)
    return tmp_path


def run_states(root: Path):
    return {str(d.relative_to(root)): trials_done(d) for d in sorted(root.glob("*/seed*"))}


def test_sigint_then_rerun_gives_the_uninterrupted_summary(toy_dist, workdir):
    code, out, err = finish(start(toy_dist, workdir, "ref"))
    assert code == 0, err
    reference = json.loads((workdir / "ref" / "summary.json").read_text())
    assert sorted(reference["conditions"]) == ["mono_sched", "multi_sched"]

    code, err = interrupt(toy_dist, workdir, "part", signal.SIGINT)
    assert code == 130, err
    assert "Traceback" not in err
    assert "interrupted by SIGINT" in err and "continue" in err and "--out part" in err
    states = run_states(workdir / "part")
    stopped = [k for k, v in states.items() if v is not None and 0 < v < TOTAL]
    assert stopped, states  # the running runs checkpointed part-way
    assert len(states) < 4 or any(v is None or v == 0 for v in states.values()), states  # queued ones did not run
    for run in stopped:  # the checkpoint is at a trial boundary that metrics.jsonl holds exactly
        assert lines(workdir / "part" / run / "metrics.jsonl") == states[run]

    code, out, err = finish(start(toy_dist, workdir, "part"))
    assert code == 0, err
    resumed = json.loads((workdir / "part" / "summary.json").read_text())
    assert without_paths(resumed) == without_paths(reference)
    for cond in ("multi_sched", "mono_sched"):  # trial for trial, timings aside
        for seed in (0, 1):
            a, b = ([{k: v for k, v in json.loads(x).items() if k != "seconds"} for x in
                     (workdir / d / cond / f"seed{seed}" / "metrics.jsonl").read_text().splitlines()]
                    for d in ("ref", "part"))  # fmt: skip
            assert a == b, (cond, seed)

    # a third time: every run is finished, kept byte for byte and not run again
    before = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in (workdir / "part").glob("*/seed*/metrics.jsonl")}
    code, out, err = finish(start(toy_dist, workdir, "part"))
    assert code == 0, err
    assert {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in before} == before
    assert without_paths(json.loads((workdir / "part" / "summary.json").read_text())) == without_paths(reference)


def test_sigterm_stops_the_experiment_with_checkpoints(toy_dist, workdir):
    code, err = interrupt(toy_dist, workdir, "term", signal.SIGTERM)
    assert code == 143, err
    assert "interrupted by SIGTERM" in err and "Traceback" not in err
    states = run_states(workdir / "term")
    assert any(v is not None and 0 < v < TOTAL for v in states.values()), states
    code, out, err = finish(start(toy_dist, workdir, "term"))
    assert code == 0, err
    assert set(run_states(workdir / "term").values()) == {TOTAL}


def small_base():
    data = yaml.safe_load(TOY_CONFIG)
    data["schedule"] = [{"trials": 6, "opponent": "push"}, {"trials": 6, "opponent": "pull"}]
    return data


def test_another_config_is_refused_unless_forced_and_nothing_is_deleted(toy_registry, tmp_path):
    from modlearn.config import ConfigError

    base = small_base()
    first = fig7(base, tmp_path, seeds=1, conditions=["multi_sched"], workers=1)
    assert first.signum is None and [r.status for r in first.results] == ["finished"]
    run = tmp_path / "multi_sched" / "seed0"
    kept = (run / "metrics.jsonl").read_bytes()
    other = {**base, "agent": {**base["agent"], "gate": {**base["agent"]["gate"], "window": 3}}}
    with pytest.raises(ConfigError, match=r"another base config \(agent.gate.window: 4 -> 3\).*--force"):
        fig7(other, tmp_path, seeds=1, conditions=["multi_sched"], workers=1)
    assert (run / "metrics.jsonl").read_bytes() == kept
    forced = fig7(other, tmp_path, seeds=1, conditions=["multi_sched"], workers=1, force=True)
    assert [r.status for r in forced.results] == ["finished"]
    assert (tmp_path / "multi_sched" / "seed0.replaced" / "metrics.jsonl").read_bytes() == kept  # set aside
    assert yaml.safe_load((run / "config.yaml").read_text())["agent"]["gate"]["window"] == 3
    assert forced.summary["conditions"]["multi_sched"]["run_dirs"] == [str(run)]


def test_the_summary_holds_every_finished_run_of_the_folder(toy_registry, tmp_path):
    base = small_base()
    fig7(base, tmp_path, seeds=2, conditions=["multi_sched"], workers=2)
    again = fig7(base, tmp_path, seeds=1, conditions=["mono_sched"], workers=1)
    assert [r.status for r in again.results] == ["finished"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert list(summary["conditions"]) == ["multi_sched", "mono_sched"]
    assert summary["seeds"] == {"multi_sched": [0, 1], "mono_sched": [0]}  # they differ: per condition
    assert len(summary["conditions"]["multi_sched"]["run_dirs"]) == 2
    # a rerun of the first call skips its finished runs and gives back the whole summary
    third = fig7(base, tmp_path, seeds=2, conditions=["multi_sched"], workers=2)
    assert {r.status for r in third.results} == {"finished"} and len(third.results) == 2
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
