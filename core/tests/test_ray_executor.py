"""``modlearn experiment --executor ray`` on a local Ray with 2 CPUs gives the same runs as local
processes for the same seeds."""

import os
import subprocess
import sys

import pytest
from conftest import TOY_CONFIG
from modlearn.training import read_metrics
from test_training import cli

pytest.importorskip("ray", reason="Ray is an optional dependency: pip install 'modlearn[ray]'")


def outcomes(run_dir):
    return [(r["trial"], r["outcome"], r["selected"], r["modules"]) for r in read_metrics(run_dir)]


def test_ray_executor_matches_local_processes(toy_dist, tmp_path):
    cfg = tmp_path / "toy.yaml"
    cfg.write_text(TOY_CONFIG)
    common = ["experiment", "fig7", "--config", str(cfg), "--seeds", "2", "--workers", "2",
              "--conditions", "multi_sched,mono_sched"]  # fmt: skip
    res = cli(common + ["--out", "local"], toy_dist, tmp_path)
    assert res.returncode == 0, res.stderr
    env_ray = dict(os.environ, RAY_ADDRESS="", RAY_DISABLE_USAGE_STATS="1")
    res = subprocess.run(
        [sys.executable, "-c", "from modlearn.cli import main; main()", *common, "--out", "ray", "--executor", "ray"],
        capture_output=True, text=True, cwd=tmp_path, timeout=300,
        env=dict(env_ray, PYTHONPATH=str(toy_dist)),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    for cond in ("multi_sched", "mono_sched"):
        for seed in (0, 1):
            local = outcomes(tmp_path / "local" / cond / f"seed{seed}")
            remote = outcomes(tmp_path / "ray" / cond / f"seed{seed}")
            assert local and local == remote


def test_sigint_stops_ray_runs_at_a_checkpoint_and_they_resume(toy_dist, tmp_path):
    """Ctrl-C with the Ray executor: queued runs are cancelled, running ones stop at a trial
    boundary with a checkpoint (Ray's cancel reaches the training loop's SIGINT handler), and a
    rerun (here on local processes) finishes them."""
    import signal
    import time

    from modlearn.experiment import trials_done
    from test_experiment_resume import ARGS, CONFIG, TOTAL, lines

    (tmp_path / "toy.yaml").write_text(CONFIG)
    env = dict(os.environ, RAY_ADDRESS="", RAY_DISABLE_USAGE_STATS="1", PYTHONPATH=str(toy_dist))
    proc = subprocess.Popen([sys.executable, "-c", "from modlearn.cli import main; main()", *ARGS, "--out", "rayout",
                             "--executor", "ray"], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    first = tmp_path / "rayout" / "multi_sched" / "seed0" / "metrics.jsonl"
    deadline = time.monotonic() + 240
    while lines(first) < 20 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()[1][-2000:]
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted by SIGINT" in err and "Traceback" not in err
    runs = sorted((tmp_path / "rayout").glob("*/seed*"))
    stopped = [r for r in runs if 0 < (trials_done(r) or 0) < TOTAL]
    assert stopped and all(lines(r / "metrics.jsonl") == trials_done(r) for r in stopped)
    res = cli(ARGS + ["--out", "rayout"], toy_dist, tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    assert {trials_done(r) for r in (tmp_path / "rayout").glob("*/seed*")} == {TOTAL}
