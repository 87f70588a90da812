"""``modlearn experiment base``: one module against each opponent alone, the fraction of runs that learn."""

import json

import yaml
from conftest import TOY_CONFIG
from test_training import cli

from modlearn.analysis import wilson_interval
from modlearn.experiment import base_learner, schedule_policies
from modlearn.training import read_metrics


def test_schedule_policies_in_order_of_appearance():
    sched = [{"trials": 3, "opponent": "b"}, {"trials": 3, "opponent": "a"},
             {"trials": 3, "opponent": "random", "choices": ["a", "c"]}]  # fmt: skip
    assert schedule_policies(sched) == ["b", "a", "c"]


def test_base_learner_runs_one_module_per_opponent_and_counts_the_runs_that_learn(toy_registry, tmp_path):
    base = yaml.safe_load(TOY_CONFIG)
    result = base_learner(base, tmp_path / "b", seeds=2, first_seed=5, trials=12, window=4, threshold=0.75)
    summary = result.summary
    assert [r.status for r in result.results] == ["finished"] * 4 and result.signum is None
    runs = summary["runs"]
    assert [(r["seed"], r["opponent"]) for r in runs] == [(5, "push"), (6, "push"), (5, "pull"), (6, "pull")]
    assert summary["window"] == [8, 11]
    for r in runs:
        recs = read_metrics(r["run_dir"])
        # one stage against that opponent alone, one module throughout
        assert [x["trial"] for x in recs] == list(range(12))
        assert {x["opponent"] for x in recs} == {r["opponent"]} and {x["modules"] for x in recs} == {1}
        last = [x["success"] for x in recs[8:]]
        assert r["success"] == sum(last) / 4 and r["learned"] == (r["success"] >= 0.75)
        cfg = yaml.safe_load((tmp_path / "b" / r["opponent"] / f"seed{r['seed']}" / "config.yaml").read_text())
        assert cfg["agent"]["max_modules"] == 1 and cfg["agent"]["new_module"]["enabled"] is False
        assert cfg["seed"] == r["seed"] and len(cfg["schedule"]) == 1
    k = sum(r["learned"] for r in runs)
    assert summary["all"]["learned"] == k and summary["all"]["fraction"] == k / 4
    assert summary["all"]["fraction_ci95"] == list(wilson_interval(k, 4))
    assert summary["per_opponent"]["push"]["runs"] == 2
    assert json.loads((tmp_path / "b" / "summary.json").read_text()) == summary
    assert base == yaml.safe_load(TOY_CONFIG)  # the base is not modified
    # never destructive: a second call keeps and skips the finished runs and gives the same summary
    again = base_learner(base, tmp_path / "b", seeds=2, first_seed=5, trials=12, window=4, threshold=0.75)
    assert again.summary == summary and [r.status for r in again.results] == ["finished"] * 4
    # a run of another config is refused, naming it
    import pytest
    from modlearn.config import ConfigError

    with pytest.raises(ConfigError, match="push/seed5 was run with another config"):
        base_learner(base, tmp_path / "b", seeds=1, first_seed=5, trials=13, window=4)  # another schedule
    assert json.loads((tmp_path / "b" / "summary.json").read_text()) == summary  # nothing was changed


def test_cli_experiment_base_quick(toy_dist, tmp_path):
    cfg = tmp_path / "toy.yaml"
    cfg.write_text(TOY_CONFIG)
    res = cli(["experiment", "base", "--config", str(cfg), "--seeds", "2", "--trials", "6", "--window", "3",
               "--out", "b", "--opponents", "pull"], toy_dist, tmp_path)  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert list(summary["per_opponent"]) == ["pull"] and summary["all"]["runs"] == 2
    assert "pull: " in res.stdout and "runs reach 0.9" in res.stdout
    res = cli(["experiment", "base", "--config", str(cfg), "--trials", "6", "--window", "9"], toy_dist, tmp_path)
    assert res.returncode == 2 and "--window 9" in res.stderr and "Traceback" not in res.stderr
    res = cli(["experiment", "base", "--config", str(cfg), "--trials", "6", "--window", "3", "--opponents", "nobody"],
              toy_dist, tmp_path)  # fmt: skip
    assert res.returncode == 2 and "nobody" in res.stderr and "Traceback" not in res.stderr


def test_base_learner_on_the_passing_task_quick(modlearn_plugins, tmp_path):
    from pathlib import Path

    base = yaml.safe_load((Path(__file__).parents[2] / "examples" / "passing.yaml").read_text())
    summary = base_learner(base, tmp_path / "b", seeds=1, trials=2, window=1).summary
    assert list(summary["per_opponent"]) == ["block_right", "block_left"] and summary["all"]["runs"] == 2
    for r in summary["runs"]:
        assert len(read_metrics(r["run_dir"])) == 2 and r["success"] in (0.0, 1.0)


def test_paper_conditions_are_the_paper_s_agent_and_the_ablations_change_one_part():
    from pathlib import Path

    from modlearn.experiment import condition_config

    base = {"agent": {"gate": {"kind": "fit", "min_known": 3, "outcome_alarm": 20.0},
                      "planner": {"kind": "dp_robust", "gamma": 0.99, "epsilon": 0.0, "return_weight": 1.0},
                      "opening": {"action": 13, "min_modules": 2}, "new_module": {"hold_doubtful": 0}},
            "schedule": [{"trials": 4, "opponent": "a"}, {"trials": 4, "opponent": "b"}]}  # fmt: skip
    paper = {"planner": {"kind": "dp", "gamma": 0.99, "epsilon": 0.0}, "gate": {"kind": "paper"},
             "opening": {"action": None, "min_modules": 2}, "new_module": {"hold_doubtful": 0}}  # fmt: skip
    for cond, plain in [("multi_sched_paper", "multi_sched"), ("oracle_sched_paper", "oracle_sched"),
                        ("mono_sched_paper", "mono_sched"), ("multi_nosched_paper", "multi_nosched")]:  # fmt: skip
        a, b = condition_config(base, cond, 1, Path("o")), condition_config(base, plain, 1, Path("o"))
        changed = ("planner", "opening", "new_module") + (("gate",) if cond != "oracle_sched_paper" else ())
        assert {k: a["agent"].pop(k) for k in changed} == {k: paper[k] for k in changed} | (
            {"new_module": {"hold_doubtful": 0, **b["agent"]["new_module"]}} if "mono" in cond else {})
        for k in changed:
            b["agent"].pop(k)
        assert (a["agent"], a["schedule"]) == (b["agent"], b["schedule"])
    for cond, (section, key, value) in [("multi_sched_without_returns", ("planner", "return_weight", 0.0)),
                                        ("multi_sched_without_outcome_run", ("gate", "outcome_alarm", None)),
                                        ("multi_sched_without_opening", ("opening", "action", None))]:  # fmt: skip
        a = condition_config(base, cond, 1, Path("o"))["agent"]
        assert a[section] == {**base["agent"][section], key: value}
        assert {k: v for k, v in a.items() if k != section} == {k: v for k, v in base["agent"].items() if k != section}
