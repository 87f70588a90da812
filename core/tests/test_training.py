import json
import os
import subprocess
import sys
from pathlib import Path

import yaml
from conftest import TOY_CONFIG
from modlearn.analysis import summarize_run
from modlearn.config import validate_config
from modlearn.training import Schedule, evaluate, read_metrics, train

MODLEARN = [sys.executable, "-c", "from modlearn.cli import main; main()"]


def toy_cfg(registry, **changes):
    data = yaml.safe_load(TOY_CONFIG)
    data.update(changes)
    return validate_config(data, registry)


def test_schedule_stages_and_random_is_deterministic(toy_registry):
    cfg = toy_cfg(toy_registry)
    sched = Schedule(cfg.schedule, ("push", "pull"), seed=1)
    assert sched.n_trials == 70
    assert [sched.opponent(t) for t in (0, 19)] == ["push", "push"]
    assert [sched.opponent(t) for t in (20, 39)] == ["pull", "pull"]
    third = [sched.opponent(t) for t in range(40, 70)]
    assert set(third) == {"push", "pull"}
    assert third == [Schedule(cfg.schedule, ("push", "pull"), seed=1).opponent(t) for t in range(40, 70)]


def test_multi_module_learner_adds_a_module_at_the_switch(toy_registry, tmp_path):
    run = train(toy_cfg(toy_registry), run_dir=tmp_path / "run")
    recs = read_metrics(run.directory)
    assert len(recs) == 70 and [r["trial"] for r in recs] == list(range(70))
    s = summarize_run(recs, window=4)
    assert s["final_modules"] == 2
    assert s["new_module_delay_trials"] is not None and s["new_module_delay_trials"] <= 2
    assert s["stages"][2]["success"] > 0.8
    assert s["last_stage_selection_accuracy"] > 0.9


def test_monolithic_baseline_never_adds(toy_registry, tmp_path):
    cfg = toy_cfg(toy_registry, agent={**yaml.safe_load(TOY_CONFIG)["agent"], "max_modules": 1})
    recs = read_metrics(train(cfg, run_dir=tmp_path / "mono").directory)
    assert {r["modules"] for r in recs} == {1}


def test_resume_continues_without_loss_or_duplication(toy_registry, tmp_path):
    cfg = toy_cfg(toy_registry)
    full = read_metrics(train(cfg, run_dir=tmp_path / "full").directory)
    part = tmp_path / "part"
    train(cfg, run_dir=part, stop_after=27)  # stops, writes a checkpoint at 27
    with open(part / "metrics.jsonl", "a") as fh:  # a trial written after the checkpoint
        fh.write(json.dumps({**full[27], "trial": 27}) + "\n")
    train(cfg, run_dir=part, resume=True)
    resumed = read_metrics(part)
    assert [r["trial"] for r in resumed] == list(range(70))
    strip = lambda rs: [{k: v for k, v in r.items() if k != "seconds"} for r in rs]  # noqa: E731
    assert strip(resumed) == strip(full)


def test_same_seed_same_run(toy_registry, tmp_path):
    cfg = toy_cfg(toy_registry)
    a = read_metrics(train(cfg, run_dir=tmp_path / "a").directory)
    b = read_metrics(train(cfg, run_dir=tmp_path / "b").directory)
    assert [(r["outcome"], r["selected"]) for r in a] == [(r["outcome"], r["selected"]) for r in b]


def test_refuses_to_overwrite_a_run(toy_registry, tmp_path):
    cfg = toy_cfg(toy_registry)
    train(cfg, run_dir=tmp_path / "r", stop_after=3)
    import pytest

    with pytest.raises(ValueError, match="--resume"):
        train(cfg, run_dir=tmp_path / "r")


def test_corrupt_checkpoint_is_a_clear_error(toy_registry, tmp_path):
    cfg = toy_cfg(toy_registry)
    run = train(cfg, run_dir=tmp_path / "r", stop_after=12)
    (run.directory / "checkpoint" / "agent.json").write_text("{not json")
    import pytest

    with pytest.raises(ValueError, match="agent.json"):
        train(cfg, run_dir=run.directory, resume=True)


def test_eval_reports_each_policy(toy_registry, tmp_path):
    run = train(toy_cfg(toy_registry), run_dir=tmp_path / "r")
    result = evaluate(run.directory, trials=10)
    assert set(result["policies"]) == {"push", "pull"}
    for r in result["policies"].values():
        assert 0 <= r["ci95"][0] <= r["success"] <= r["ci95"][1] <= 1
    assert result["policies"]["push"]["success"] > 0.5


def cli(args, toy_dist, cwd):
    env = dict(os.environ, PYTHONPATH=str(toy_dist))
    return subprocess.run(MODLEARN + args, capture_output=True, text=True, env=env, cwd=cwd, timeout=300)


def test_cli_train_eval_plot_experiment(toy_dist, tmp_path):
    cfg = tmp_path / "toy.yaml"
    cfg.write_text(TOY_CONFIG)
    res = cli(["train", str(cfg), "--run-dir", "r1", "--set", "agent.gate.window=5", "--quiet"], toy_dist, tmp_path)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "r1" / "metrics.jsonl").exists()
    assert yaml.safe_load((tmp_path / "r1" / "config.yaml").read_text())["agent"]["gate"]["window"] == 5
    res = cli(["eval", "r1", "--trials", "5", "--json"], toy_dist, tmp_path)
    assert res.returncode == 0, res.stderr
    assert set(json.loads(res.stdout)["policies"]) == {"push", "pull"}
    res = cli(["plot", "r1", "--out", "p.png"], toy_dist, tmp_path)
    assert res.returncode == 0, res.stderr and (tmp_path / "p.png").stat().st_size > 1000
    res = cli(["experiment", "fig7", "--config", str(cfg), "--seeds", "2", "--first-seed", "3", "--out", "f7",
               "--workers", "2", "--conditions", "multi_sched,mono_sched,oracle_sched,multi_sched_bayes"],
              toy_dist, tmp_path)  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "f7" / "summary.json").read_text())
    assert summary["seeds"] == 2 and summary["first_seed"] == 3
    assert set(summary["conditions"]) == {"multi_sched", "mono_sched", "oracle_sched", "multi_sched_bayes"}
    assert sorted(p.name for p in (tmp_path / "f7" / "oracle_sched").iterdir()) == ["seed3", "seed4"]
    oracle = summary["conditions"]["oracle_sched"]
    assert oracle["final_modules"] == [2, 2] and len(oracle["stages"]) == 3
    assert (tmp_path / "f7" / "fig7.png").exists()
    res = cli(["train", str(cfg), "--set", "agent.gate.windw=5"], toy_dist, tmp_path)
    assert res.returncode == 2 and "Did you mean 'window'?" in res.stderr


def test_fig7_conditions_are_changes_of_the_base_config():
    from modlearn.experiment import condition_config

    base = {"agent": {"gate": {"kind": "fit", "window": 10, "min_known": 3, "state_changes": True},
                      "planner": {"kind": "dp", "epsilon": 0.0}},
            "schedule": [{"trials": 4, "opponent": "a"}, {"trials": 4, "opponent": "b"}]}  # fmt: skip
    bayes = condition_config(base, "multi_sched_bayes", 7, Path("out"))
    # the gate is replaced, keeping the new-module evidence settings both gates share
    assert bayes["agent"]["gate"] == {"kind": "bayes", "min_known": 3} and bayes["seed"] == 7
    nosched = condition_config(base, "multi_nosched_bayes", 0, Path("out"))
    assert nosched["schedule"] == [{"trials": 8, "opponent": "random", "choices": ["a", "b"]}]
    mono = condition_config(base, "mono_nosched", 0, Path("out"))["agent"]
    assert mono["max_modules"] == 1 and mono["new_module"] == {"enabled": False} and mono["gate"] == base["agent"]["gate"]
    assert base["agent"]["gate"]["state_changes"] is True  # the base is not modified
