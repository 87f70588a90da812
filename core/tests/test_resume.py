"""A run stopped and resumed anywhere is the uninterrupted run, trial for trial: on the real
simulator at the paper's size (61,952 states: counts keys past 2**31), around the module that is
added and each stage switch, after trials written past the checkpoint and a torn last line, and
after SIGTERM / SIGINT through the command line."""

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
from modlearn.config import validate_config
from modlearn.plugins import get_plugins
from modlearn.training import TrainingInterrupted, read_metrics, train

ROOT = Path(__file__).resolve().parents[2]
MODLEARN = [sys.executable, "-c", "from modlearn.cli import main; main()"]
STAGES = (30, 30, 20)


def short_config(gate: str = "fit") -> dict:
    """examples/passing.yaml with a short schedule in which a module is added within a few trials
    of the first switch (a judged module after 10 trials, one feed trial)."""
    data = yaml.safe_load((ROOT / "examples" / "passing.yaml").read_text())
    data["agent"]["new_module"]["feed_trials"] = 1
    if gate == "bayes":
        data["agent"]["gate"] = {"kind": "bayes", "min_known": 3}
    data["agent"]["gate"]["min_trials"] = 10
    data["schedule"] = [{"trials": STAGES[0], "opponent": "block_right"}, {"trials": STAGES[1], "opponent": "block_left"},
                        {"trials": STAGES[2], "opponent": "random", "choices": ["block_left", "block_right"]}]  # fmt: skip
    data["run"] = {"checkpoint_every": 7}
    data["name"] = f"resume_{gate}"
    return data


def strip(records: list[dict]) -> list[dict]:
    """Every field but the timings."""
    return [{k: v for k, v in r.items() if k != "seconds"} for r in records]


_FULL: dict[str, list[dict]] = {}


def full_run(tmp_path_factory, gate: str) -> list[dict]:
    """The uninterrupted run (once per gate for the module)."""
    if gate not in _FULL:
        cfg = validate_config(short_config(gate), get_plugins().registry)
        run_dir = tmp_path_factory.mktemp(f"full_{gate}") / "run"
        _FULL[gate] = read_metrics(train(cfg, run_dir=run_dir).directory)
    return _FULL[gate]


def add_trial(records: list[dict]) -> int:
    return next(r["trial"] for r in records if r["added_module_at_step"])


@pytest.mark.parametrize("gate", ["fit", "bayes"])
def test_resumed_at_13_points_is_the_uninterrupted_run(tmp_path, tmp_path_factory, gate):
    full = full_run(tmp_path_factory, gate)
    total = sum(STAGES)
    assert len(full) == total
    t_add = add_trial(full)
    assert STAGES[0] <= t_add < STAGES[0] + STAGES[1]  # the second stage's module is added ...
    assert full[-1]["modules"] == 2
    b1, b2 = STAGES[0], STAGES[0] + STAGES[1]
    # ... and the run is stopped right before and after it, around both switches, and elsewhere
    points = sorted({0, 5, b1 - 1, b1, b1 + 1, t_add, t_add + 1, t_add + 2, b2 - 1, b2, b2 + 1, 75, total - 1})
    assert len(points) >= 10
    cfg = validate_config(short_config(gate), get_plugins().registry)
    run_dir = tmp_path / "run"
    train(cfg, run_dir=run_dir, stop_after=points[0])
    notes: list[str] = []
    for k, (here, there) in enumerate(zip(points, points[1:] + [total], strict=True)):
        assert [r["trial"] for r in read_metrics(run_dir)] == list(range(here))
        if k % 3 == 1:  # trials written after the checkpoint (a crash before the next one) and a torn line
            with open(run_dir / "metrics.jsonl", "a") as fh:
                fh.write("".join(json.dumps(r) + "\n" for r in full[here : here + 2]) + '{"trial": ')
        train(cfg, run_dir=run_dir, resume=True, stop_after=there - here, notify=notes.append)
    assert strip(read_metrics(run_dir)) == strip(full)
    assert any("torn" in n for n in notes) and any("dropping 2 line" in n for n in notes)
    # the paper's size: the counts model saw states whose keys overflow int32
    from modlearn.training import build, load_run_config, read_checkpoint

    plugins = get_plugins()
    _, agent, _ = build(load_run_config(run_dir, plugins), plugins)
    assert read_checkpoint(run_dir, agent) == total
    assert max(int(m.predictor.experience()["s"].max()) for m in agent.modules) > 1283


def _start(cfg_file: Path, run_dir: Path) -> subprocess.Popen:
    return subprocess.Popen(MODLEARN + ["train", str(cfg_file), "--run-dir", str(run_dir), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip


def _lines(path: Path) -> int:
    try:
        return path.read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_checkpoints_at_the_trial_boundary_and_the_resume_is_exact(tmp_path, tmp_path_factory, signum):
    full = full_run(tmp_path_factory, "fit")
    cfg_file = tmp_path / "short.yaml"
    cfg_file.write_text(yaml.safe_dump(short_config("fit")))
    run_dir = tmp_path / "run"
    proc = _start(cfg_file, run_dir)
    deadline = time.monotonic() + 120
    while _lines(run_dir / "metrics.jsonl") < 4 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)  # polling, not a timed wait
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signum, err
    done = len(read_metrics(run_dir))
    assert 4 <= done < sum(STAGES)
    assert json.loads((run_dir / "checkpoint" / "progress.json").read_text())["trials_done"] == done
    name = signal.Signals(signum).name
    assert f"interrupted by {name} after trial {done}" in err and f"modlearn train --resume {run_dir}" in err
    assert "Traceback" not in err
    res = subprocess.run(MODLEARN + ["train", "--resume", str(run_dir), "--quiet"], capture_output=True, text=True,
                         timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert strip(read_metrics(run_dir)) == strip(full)


def test_training_interrupted_in_process(tmp_path, tmp_path_factory, monkeypatch):
    """The signal handler's path without a subprocess: the request is honoured after the trial."""
    cfg = validate_config(short_config("fit"), get_plugins().registry)
    calls = []

    def on_trial(rec, recent):
        calls.append(rec["trial"])
        if rec["trial"] == 8:
            os.kill(os.getpid(), signal.SIGTERM)

    with pytest.raises(TrainingInterrupted) as exc:
        train(cfg, run_dir=tmp_path / "run", on_trial=on_trial)
    assert exc.value.trials_done == 9 and exc.value.exit_code == 143 and calls[-1] == 8
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handlers are given back
    train(cfg, run_dir=tmp_path / "run", resume=True)
    assert strip(read_metrics(tmp_path / "run")) == strip(full_run(tmp_path_factory, "fit"))


def test_a_second_signal_stops_at_once_and_the_last_checkpoint_stands(tmp_path, tmp_path_factory):
    cfg = validate_config(short_config("fit"), get_plugins().registry)

    def on_trial(rec, recent):
        if rec["trial"] == 10:  # checkpoints every 7 trials: the last one covers 7
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGTERM)

    with pytest.raises(TrainingInterrupted) as exc:
        train(cfg, run_dir=tmp_path / "run", on_trial=on_trial)
    assert exc.value.at_once and exc.value.trials_done == 7 and exc.value.exit_code == 143
    assert "second SIGTERM" in exc.value.message and "after trial 7 stands" in exc.value.message
    assert len(read_metrics(tmp_path / "run")) == 11  # the metrics went further than the checkpoint
    train(cfg, run_dir=tmp_path / "run", resume=True)
    assert strip(read_metrics(tmp_path / "run")) == strip(full_run(tmp_path_factory, "fit"))
