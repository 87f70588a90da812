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
