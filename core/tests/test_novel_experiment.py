"""``modlearn experiment novel``: known opponents in turn, random among them, then a novel one; when
the novel one got a module, the ARI of the last stage, the known opponents' success before and after."""

import inspect
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import TOY_CONFIG
from hypothesis import given, settings
from hypothesis import strategies as st

from modlearn.commands import novel_command
from modlearn.experiment import NOVEL_KNOWN, NOVEL_NEW, novel, novel_run, novel_schedule
from modlearn.training import read_metrics


def test_the_schedule_is_the_known_ones_in_turn_then_random_then_random_with_the_novel_one():
    assert novel_schedule(["a", "b", "c"], "d", turn_trials=5, random_trials=7, novel_trials=9) == [
        {"trials": 5, "opponent": "a"}, {"trials": 5, "opponent": "b"}, {"trials": 5, "opponent": "c"},
        {"trials": 7, "opponent": "random", "choices": ["a", "b", "c"]},
        {"trials": 9, "opponent": "random", "choices": ["a", "b", "c", "d"]},
    ]  # fmt: skip


names = st.text("abcd_", min_size=1, max_size=3)


@settings(max_examples=100, deadline=None)
@given(st.lists(names, max_size=5), names, st.integers(-2, 5), st.integers(-2, 5), st.integers(-2, 5))
def test_a_schedule_or_one_clear_message(known, new, turn, rand, last):
    try:
        schedule = novel_schedule(known, new, turn_trials=turn, random_trials=rand, novel_trials=last)
    except ValueError as exc:
        msg = str(exc)
        if not known or len(set(known)) < len(known):
            assert "known opponents" in msg
        elif new in known:
            assert f"the novel opponent '{new}' is one of the known ones" in msg
        else:
            assert min(turn, rand, last) < 1 and "at least 1" in msg and "_trials: " in msg
        return
    assert known and len(set(known)) == len(known) and new not in known and min(turn, rand, last) >= 1
    assert [s["opponent"] for s in schedule[: len(known)]] == known
    assert schedule[-1]["choices"] == [*known, new]
    assert all(new not in stage.get("choices", [stage["opponent"]]) for stage in schedule[:-1])
    assert sum(s["trials"] for s in schedule) == len(known) * turn + rand + last


def record(t, opponent, *, success=True, modules=2, added=(), module=0):
    return {"trial": t, "stage": 0 if t < 4 else 1, "opponent": opponent, "success": success, "modules": modules,
            "added_module_at_step": list(added), "selected": [[module, 4]]}  # fmt: skip


def test_a_runs_novel_figures_by_hand():
    """Trials 0-3 the stage before (known a, b); 4-11 the last stage, the novel n first at trial 5:
    its first trial adds nothing, its second (trial 7) adds module 2, which runs its later trials;
    a false alarm adds module 3 in b's trial 9."""
    recs = [record(0, "a"), record(1, "b", success=False), record(2, "a"), record(3, "b"),
            record(4, "a"), record(5, "n", success=False), record(6, "b"),
            record(7, "n", success=False, modules=3, added=[2], module=2),
            record(8, "n", modules=3, module=2), record(9, "b", modules=4, added=[1], module=1),
            record(10, "n", modules=4, module=2), record(11, "a", success=False, modules=4)]  # fmt: skip
    r = novel_run(recs, "n")
    assert r == {"first_trial": 5, "delay_trials": 1, "modules_added": [2], "own_module": True, "false_alarms": 1,
                 "known_success_before": 0.75, "known_success_after": 0.75, "novel_success": 0.5}  # fmt: skip
    # never a module in its trials: no delay, not its own
    never = [dict(r, added_module_at_step=[], modules=2, selected=[[0, 4]]) for r in recs]
    assert novel_run(never, "n")["delay_trials"] is None and novel_run(never, "n")["own_module"] is False


def toy_base():
    return yaml.safe_load(TOY_CONFIG)


def test_the_novel_experiment_on_the_toys(toy_registry, tmp_path):
    base = toy_base()
    result = novel(base, tmp_path / "n", seeds=2, first_seed=3, known=["push"], novel="pull", turn_trials=6,
                   random_trials=4, novel_trials=12)  # fmt: skip
    s = result.summary
    assert [r.status for r in result.results] == ["finished"] * 2 and result.signum is None
    assert json.loads((tmp_path / "n" / "summary.json").read_text()) == s
    assert (tmp_path / "n" / "novel.png").stat().st_size > 0
    assert s["seeds"] == [3, 4] and s["known"] == ["push"] and s["novel"] == "pull"
    assert len(s["stages"]) == 3 and [stage["trials"] for stage in s["stages"]] == [[0, 5], [6, 9], [10, 21]]
    for i, run in enumerate(s["run_dirs"]):
        recs = read_metrics(run)
        assert {r["opponent"] for r in recs[:10]} == {"push"} and s["novel_first_trial"][i] == next(
            r["trial"] for r in recs if r["opponent"] == "pull")
        pulls = [r for r in recs if r["opponent"] == "pull"]
        adds = [k for k, r in enumerate(pulls) if r["added_module_at_step"]]
        assert s["novel_module_delay_trials"][i] == (adds[0] if adds else None)
        assert s["final_ari_per_seed"][i] == s["stages"][-1]["ari_per_seed"][i]
    assert s["final_ari"] == pytest.approx(sum(s["final_ari_per_seed"]) / 2)
    assert set(s["stages"][-1]) >= {"ari_mean", "nmi_mean", "ari_per_seed", "nmi_per_seed", "success_mean"}
    assert base == toy_base()  # the base is not modified
    again = novel(base, tmp_path / "n", seeds=2, first_seed=3, known=["push"], novel="pull", turn_trials=6,
                  random_trials=4, novel_trials=12)  # fmt: skip
    assert again.summary == s and [r.status for r in again.results] == ["finished"] * 2  # kept, not rerun


def cli(args, toy_dist, cwd):
    """``modlearn ARGS`` in a fresh process that finds the toys and this checkout's modlearn first."""
    path = os.pathsep.join(p for p in (str(toy_dist), os.environ.get("PYTHONPATH", "")) if p)
    return subprocess.run([sys.executable, "-c", "from modlearn.cli import main; main()", *args], capture_output=True,
                          text=True, env=dict(os.environ, PYTHONPATH=path), cwd=cwd, timeout=300)  # fmt: skip


def test_cli_experiment_novel_quick_and_its_bad_input(toy_dist, tmp_path):
    cfg = tmp_path / "toy.yaml"
    cfg.write_text(TOY_CONFIG)
    args = ["experiment", "novel", "--config", str(cfg), "--seeds", "1", "--turn-trials", "4", "--random-trials", "2",
            "--novel-trials", "6", "--out", "n"]  # fmt: skip
    res = cli([*args, "--known", "push", "--novel", "pull"], toy_dist, tmp_path)
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "n" / "summary.json").read_text())
    assert summary["novel"] == "pull" and "final ARI" in res.stdout
    for known, new, what in (("push", "push", "is one of the known ones"), ("push", "nobody", "nobody")):
        res = cli([*args[:-1], "other", "--known", known, "--novel", new], toy_dist, tmp_path)
        assert res.returncode == 2 and what in res.stderr and "Traceback" not in res.stderr, res.stderr


def test_the_novel_experiment_on_the_passing_task_quick(modlearn_plugins, tmp_path):
    base = yaml.safe_load((Path(__file__).parents[2] / "examples" / "passing.yaml").read_text())
    s = novel(base, tmp_path / "n", seeds=1, turn_trials=1, random_trials=1, novel_trials=4).summary
    assert s["known"] == list(NOVEL_KNOWN) and s["novel"] == NOVEL_NEW and len(s["stages"]) == 5
    params = inspect.signature(novel_command).parameters  # the command's defaults are the experiment's
    assert params["known"].default == ",".join(NOVEL_KNOWN) and params["novel"].default == NOVEL_NEW


@pytest.mark.parametrize("command", ["novel", "base", "fig7"])
def test_each_experiment_takes_the_executor_and_refuses_an_unknown_one_before_writing(toy_dist, tmp_path, command):
    from modlearn.commands import base_command, fig7_command

    for fn in (novel_command, base_command, fig7_command):  # the same two options on each experiment
        params = inspect.signature(fn).parameters
        assert params["executor"].default == "local" and params["ray_address"].default is None
    cfg = tmp_path / "toy.yaml"
    cfg.write_text(TOY_CONFIG)
    res = cli(["experiment", command, "--config", str(cfg), "--seeds", "1", "--out", "out", "--executor", "slurm"],
              toy_dist, tmp_path)  # fmt: skip
    assert res.returncode == 2 and res.stderr.strip() == "unknown executor 'slurm'; use 'local' or 'ray'", res.stderr
    assert not (tmp_path / "out").exists()
