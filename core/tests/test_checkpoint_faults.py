"""A corpus of damaged, inconsistent and half-written checkpoints, each resumed through the
command line (`modlearn train --resume DIR`): every case ends in exit 2 with one message naming
the file and the field, leaving every file byte-identical, or in an exact resume. Also the OS
errors of `train` (a full disk, a read-only folder, --run-dir that is a file): exit 1 naming the
path, the checkpoint intact."""

from __future__ import annotations

import errno
import hashlib
import json
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml
from modlearn.config import validate_config
from modlearn.io import file_sha256, read_arrays, write_arrays
from modlearn.learner import PLANNER_FILE_FORMAT, PLANNER_FILE_VERSION
from modlearn.plugins import get_plugins
from modlearn.training import read_metrics, train
from test_resume import short_config, strip
from typer.testing import CliRunner

AT, MORE = 40, 2  # the checkpoint covers 40 trials (two modules by then); the resume runs 2 more


def cli(*args: str):
    import modlearn.commands  # noqa: F401  (the commands join the app)
    from modlearn.cli import app

    return CliRunner().invoke(app, list(args))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A run checkpointed after AT trials, the uninterrupted run's first AT + MORE trials, and a
    run of another seed (for a file of another run)."""
    root = tmp_path_factory.mktemp("faults")
    registry = get_plugins().registry
    cfg = validate_config(short_config("fit"), registry)
    train(cfg, run_dir=root / "base", stop_after=AT)
    reference = strip(read_metrics(train(cfg, run_dir=root / "ref", stop_after=AT + MORE).directory))
    other = validate_config({**short_config("fit"), "seed": 1}, registry)
    train(other, run_dir=root / "other", stop_after=AT)
    assert read_metrics(root / "base")[-1]["modules"] == 2
    return root, reference


def tree_digest(run_dir: Path) -> dict[str, str]:
    """Every file and folder under the run, with its SHA-256 (folders: '-')."""
    return {str(p.relative_to(run_dir)): (file_sha256(p) if p.is_file() else "-") for p in sorted(run_dir.rglob("*"))}


def edit_json(name: str, change: Callable[[dict], None]) -> Callable[[Path], None]:
    def apply(run: Path) -> None:
        path = run / "checkpoint" / name
        data = json.loads(path.read_text())
        change(data)
        path.write_text(json.dumps(data))

    return apply


def setter(*keys_value):
    *keys, value = keys_value

    def change(d):
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value

    return change


def truncate(name: str, keep: float = 0.5) -> Callable[[Path], None]:
    def apply(run: Path) -> None:
        path = run / name
        data = path.read_bytes()
        path.write_bytes(data[: int(len(data) * keep)])

    return apply


def tear(name: str, keep: float = 0.5) -> Callable[[Path], None]:
    """Cut the text file ``name`` at ``keep`` of its length, inside a line (its first 4 characters
    kept): a write torn in the middle of a key, whatever the file's length."""

    def apply(run: Path) -> None:
        path = run / name
        data = path.read_bytes()
        start = data.rfind(b"\n", 0, int(len(data) * keep)) + 1
        path.write_bytes(data[: start + 4])

    return apply


def flip(name: str) -> Callable[[Path], None]:
    def apply(run: Path) -> None:
        path = run / name
        data = bytearray(path.read_bytes())
        data[len(data) // 2] ^= 0x10
        path.write_bytes(bytes(data))

    return apply


def swap(a: str, b: str) -> Callable[[Path], None]:
    def apply(run: Path) -> None:
        pa, pb, tmp = run / a, run / b, run / "swap.tmp"
        pa.rename(tmp)
        pb.rename(pa)
        tmp.rename(pb)

    return apply


def delete(name: str) -> Callable[[Path], None]:
    def apply(run: Path) -> None:
        path = run / name
        shutil.rmtree(path) if path.is_dir() else path.unlink()

    return apply


def edit_metrics(change: Callable[[list[str]], list[str]]) -> Callable[[Path], None]:
    def apply(run: Path) -> None:
        path = run / "metrics.jsonl"
        path.write_text("".join(change(path.read_text().splitlines(keepends=True))))

    return apply


def flip_success(lines: list[str]) -> list[str]:
    rec = json.loads(lines[10])
    rec["success"] = not rec["success"]
    return lines[:10] + [json.dumps(rec) + "\n"] + lines[11:]


def rehash(ck: Path, name: str) -> None:
    """Make agent.json's digest of module file ``name`` and progress.json's of agent.json match."""
    agent = json.loads((ck / "agent.json").read_text())
    agent["files"][name] = file_sha256(ck / name)
    (ck / "agent.json").write_text(json.dumps(agent, indent=1))
    progress = json.loads((ck / "progress.json").read_text())
    progress["agent_sha256"] = file_sha256(ck / "agent.json")
    (ck / "progress.json").write_text(json.dumps(progress))


def other_runs_predictor(root: Path) -> Callable[[Path], None]:
    """module0.predictor of a run of another seed, with every digest made to match it: only the
    file's own contents can tell."""

    def apply(run: Path) -> None:
        ck = run / "checkpoint"
        shutil.copy(root / "other" / "checkpoint" / "module0.predictor", ck / "module0.predictor")
        rehash(ck, "module0.predictor")

    return apply


def planner_file(write: Callable[[Path, dict, dict], None]) -> Callable[[Path], None]:
    """module1.planner rewritten by ``write(path, meta, state)`` from what it holds, with every
    digest made to match: only the file's own contents can tell."""

    def apply(run: Path) -> None:
        ck = run / "checkpoint"
        meta, state = read_arrays(ck / "module1.planner", PLANNER_FILE_FORMAT, PLANNER_FILE_VERSION)
        write(ck / "module1.planner", meta, state)
        rehash(ck, "module1.planner")

    return apply


def planner_container(meta_change: dict, drop: str = "") -> Callable[[Path, dict, dict], None]:
    def write(path: Path, meta: dict, state: dict) -> None:
        state = {k: v for k, v in state.items() if k != drop}
        write_arrays(path, PLANNER_FILE_FORMAT, PLANNER_FILE_VERSION, {**meta, **meta_change}, state)

    return write


REFUSED = {
    # name: (fault, words the one message must hold: the file and the field)
    "agent_truncated": (truncate("checkpoint/agent.json"), ["agent.json", "not a JSON file"]),
    "agent_flipped": (flip("checkpoint/agent.json"), ["agent.json"]),
    "predictor_truncated": (truncate("checkpoint/module0.predictor"), ["module0.predictor", "SHA-256"]),
    "predictor_flipped": (flip("checkpoint/module1.predictor"), ["module1.predictor", "SHA-256"]),
    "planner_flipped": (flip("checkpoint/module1.planner"), ["module1.planner", "SHA-256"]),
    "predictors_swapped": (swap("checkpoint/module0.predictor", "checkpoint/module1.predictor"),
                           ["module0.predictor", "swapped"]),  # fmt: skip
    "planners_swapped": (swap("checkpoint/module0.planner", "checkpoint/module1.planner"), ["module0.planner"]),
    "predictor_deleted": (delete("checkpoint/module1.predictor"), ["module1.predictor", "missing"]),
    "folder_deleted": (delete("checkpoint"), ["checkpoint", "missing", "metrics.jsonl"]),
    "progress_deleted": (delete("checkpoint/progress.json"), ["progress.json", "missing"]),
    "agent_deleted": (delete("checkpoint/agent.json"), ["agent.json", "cannot read"]),
    "progress_truncated": (truncate("checkpoint/progress.json"), ["progress.json", "not a JSON file"]),
    "trials_done_900": (edit_json("progress.json", setter("trials_done", 900)), ["progress.json", "trials_done"]),
    "trials_done_5000": (edit_json("progress.json", setter("trials_done", 5000)), ["progress.json", "trials_done"]),
    "trials_done_-5": (edit_json("progress.json", setter("trials_done", -5)), ["progress.json", "trials_done"]),
    "trials_done_60": (edit_json("progress.json", setter("trials_done", 60)), ["progress.json", "trials_done 60",
                                                                               "40 complete lines"]),  # fmt: skip
    "trials_done_39": (edit_json("progress.json", setter("trials_done", 39)), ["progress.json", "trials_done 39"]),
    "trials_done_text": (edit_json("progress.json", setter("trials_done", "forty")), ["progress.json", "trials_done"]),
    "progress_version": (edit_json("progress.json", setter("version", 1)), ["progress.json", "version 1"]),
    "agent_version": (edit_json("agent.json", setter("version", 1)), ["agent.json", "version 1"]),
    "agent_foreign": (edit_json("agent.json", setter("format", "something")), ["agent.json", "format"]),
    "n_modules_3": (edit_json("agent.json", setter("n_modules", 3)), ["agent.json", "n_modules"]),
    "n_modules_1": (edit_json("agent.json", setter("n_modules", 1)), ["agent.json", "n_modules"]),
    "n_modules_9": (edit_json("agent.json", setter("n_modules", 9)), ["agent.json", "n_modules"]),
    "gate_empty": (edit_json("agent.json", setter("gate", {})), ["agent.json", "gate.n_modules"]),
    "gate_selected_9": (edit_json("agent.json", setter("gate", "selected", 9)), ["agent.json", "gate.selected"]),
    "gate_coverage": (edit_json("agent.json", setter("gate", "fit", "coverage", [0.5])),
                      ["agent.json", "gate.fit.coverage"]),  # fmt: skip
    "gate_kind": (edit_json("agent.json", setter("gate_kind", "bayes")), ["agent.json", "gate_kind"]),
    "active_7": (edit_json("agent.json", setter("active", 7)), ["agent.json", "active"]),
    "feed_left_-1": (edit_json("agent.json", setter("feed_left", -1)), ["agent.json", "feed_left"]),
    "steps_selected": (edit_json("agent.json", setter("steps_selected", [1])), ["agent.json", "steps_selected"]),
    "held_bad": (edit_json("agent.json", setter("held", [[[[99999999, 0, 0, 0.0, False]]], []])),
                 ["agent.json", "held.0.0"]),  # fmt: skip
    "predictor_kind": (edit_json("agent.json", setter("predictor_kind", "nn")), ["agent.json", "predictor_kind"]),
    "agent_edited": (edit_json("agent.json", setter("feed_left", 3)), ["agent.json", "agent_sha256"]),
    "files_missing": (edit_json("agent.json", setter("files", {})), ["agent.json", "files"]),
    "metrics_changed": (edit_metrics(flip_success), ["metrics.jsonl", "trials_done 40"]),
    "metrics_cut": (edit_metrics(lambda ls: ls[:30]), ["metrics.jsonl", "30 complete lines"]),
    "metrics_torn_inside": (edit_metrics(lambda ls: ls[:39] + [ls[39][:20]]), ["metrics.jsonl", "torn"]),
    "metrics_deleted": (delete("metrics.jsonl"), ["metrics.jsonl", "0 complete lines"]),
    "config_deleted": (delete("config.yaml"), ["config.yaml"]),
    "config_truncated": (tear("config.yaml", 0.3), ["config.yaml"]),
    "checkpoint_a_file": (lambda run: (delete("checkpoint")(run), (run / "checkpoint").write_text("x")),
                          ["checkpoint", "not a folder"]),  # fmt: skip
    "agent_a_folder": (lambda run: (delete("checkpoint/agent.json")(run), (run / "checkpoint" / "agent.json").mkdir()),
                       ["agent.json", "cannot read"]),  # fmt: skip
    "older_checkpoint": (lambda run: (run / "checkpoint" / "progress.json").write_text(json.dumps({"trials_done": AT})),
                         ["progress.json", "version 1", "older modlearn"]),  # fmt: skip
    "older_predictor": (lambda run: (run / "checkpoint" / "module0.predictor").write_bytes(b"MLCOUNTS" + bytes(40)),
                        ["module0.predictor", "SHA-256"]),  # fmt: skip
    # version 2 (each planner wrote its own file) is refused before any file is read
    "progress_version_2": (edit_json("progress.json", setter("version", 2)), ["progress.json", "version 2"]),
    "agent_version_2": (edit_json("agent.json", setter("version", 2)), ["agent.json", "version 2", "older modlearn"]),
    "planner_of_version_2": (planner_file(lambda path, meta, state: write_arrays(path, "modlearn-planner_dp", 2, meta,
                                                                                 state)),
                             ["module1.planner", "it holds 'modlearn-planner_dp'"]),  # fmt: skip
    "planner_file_kind": (planner_file(planner_container({"kind": "dp"})),  # the run's planner is dp_robust
                          ["module1.planner", "kind: 'dp'", "'dp_robust'"]),  # fmt: skip
    "planner_file_size": (planner_file(planner_container({"n_states": 5})), ["module1.planner", "n_states: 5"]),
    "planner_state_missing": (planner_file(planner_container({}, drop="qrow")), ["module1.planner", "qrow"]),
}


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_a_bad_checkpoint_is_refused_naming_file_and_field_and_nothing_changes(runs, tmp_path, name):
    root, _ = runs
    run = tmp_path / "run"
    shutil.copytree(root / "base", run)
    fault, words = REFUSED[name]
    fault(run)
    before = tree_digest(run)
    res = cli("train", "--resume", str(run), "--quiet", "--max-trials", str(MORE))
    assert res.exit_code == 2, (res.exit_code, res.output)
    message = res.stderr.strip()
    assert "Traceback" not in res.output and len(message.splitlines()) == 1, message
    for word in words:
        assert word in message, (word, message)
    assert tree_digest(run) == before  # a refused resume changes no file


def test_a_module_file_of_another_run_is_refused_by_its_contents(runs, tmp_path):
    root, _ = runs
    run = tmp_path / "run"
    shutil.copytree(root / "base", run)
    other_runs_predictor(root)(run)
    before = tree_digest(run)
    res = cli("train", "--resume", str(run), "--quiet", "--max-trials", str(MORE))
    assert res.exit_code == 2 and "module0.predictor" in res.stderr and "seed" in res.stderr, res.output
    assert tree_digest(run) == before


def torn_tail(run: Path) -> None:
    with open(run / "metrics.jsonl", "a") as fh:
        fh.write('{"trial": 40, "oppon')


def later_trials(reference: list[dict]) -> Callable[[Path], None]:
    def apply(run: Path) -> None:
        with open(run / "metrics.jsonl", "a") as fh:  # trials after the checkpoint, then a torn one
            fh.write("".join(json.dumps(r) + "\n" for r in reference[AT : AT + 2]) + "{")

    return apply


def garbage_after(run: Path) -> None:
    with open(run / "metrics.jsonl", "ab") as fh:
        fh.write(b"\xff\xfe not a trial\n")


def between_renames(run: Path) -> None:
    (run / "checkpoint").rename(run / "checkpoint.old")  # a crash between write_checkpoint's renames


def stale_tmp(run: Path) -> None:
    shutil.copytree(run / "checkpoint", run / "checkpoint.tmp")  # a crash while writing the next one
    (run / "checkpoint.tmp" / "agent.json").write_text("{")


@pytest.mark.parametrize("name", ["untouched", "torn_tail", "later_trials", "garbage_after", "between_renames",
                                  "stale_tmp"])  # fmt: skip
def test_a_repairable_run_resumes_exactly(runs, tmp_path, name):
    root, reference = runs
    run = tmp_path / "run"
    shutil.copytree(root / "base", run)
    fault = {"untouched": lambda r: None, "torn_tail": torn_tail, "later_trials": later_trials(reference),
             "garbage_after": garbage_after, "between_renames": between_renames, "stale_tmp": stale_tmp}[name]  # fmt: skip
    fault(run)
    res = cli("train", "--resume", str(run), "--quiet", "--max-trials", str(MORE))
    assert res.exit_code == 0, res.output
    assert strip(read_metrics(run)) == reference
    if name in ("torn_tail", "later_trials"):
        assert "torn" in res.stderr
    if name == "later_trials":
        assert "dropping 2 line(s)" in res.stderr
    assert not (run / "checkpoint.tmp").exists() and (run / "checkpoint").is_dir()


def test_set_or_a_config_with_resume_is_refused(runs, tmp_path):
    root, _ = runs
    run = tmp_path / "run"
    shutil.copytree(root / "base", run)
    before = tree_digest(run)
    for extra in (["--set", "seed=3"], [str(run / "config.yaml")], ["--run-dir", str(tmp_path / "x")]):
        res = cli("train", "--resume", str(run), *extra)
        assert res.exit_code == 2 and "--resume" in res.stderr, res.output
    assert tree_digest(run) == before


# --- OS errors ------------------------------------------------------------------------------


def test_a_full_disk_is_one_message_naming_the_file_and_the_checkpoint_stands(runs, tmp_path, monkeypatch):
    root, reference = runs
    run = tmp_path / "run"
    shutil.copytree(root / "base", run)
    import modlearn.training as training

    def full(fh, line, path):
        fh.write(line[:7])  # part of the line reached the disk
        fh.flush()
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(training, "_write_line", full)
    checkpoint = tree_digest(run / "checkpoint")
    res = cli("train", "--resume", str(run), "--quiet", "--max-trials", str(MORE))
    assert res.exit_code == 1, res.output
    assert res.stderr.strip().splitlines() == [
        f"error: {run / 'metrics.jsonl'}: No space left on device; the checkpoint after trial {AT} stands: "
        f"continue with modlearn train --resume {run} once the cause is fixed"
    ]
    assert tree_digest(run / "checkpoint") == checkpoint
    monkeypatch.undo()  # space again: the torn line is repaired and the run goes on exactly
    res = cli("train", "--resume", str(run), "--quiet", "--max-trials", str(MORE))
    assert res.exit_code == 0 and "torn" in res.stderr, res.output
    assert strip(read_metrics(run)) == reference


def test_a_full_disk_while_checkpointing_keeps_the_previous_checkpoint(runs, tmp_path, monkeypatch):
    root, reference = runs
    run = tmp_path / "run"
    shutil.copytree(root / "base", run)
    from modlearn import learner

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(learner, "write_arrays", full)  # the first planner file of the next checkpoint fails
    checkpoint = tree_digest(run / "checkpoint")
    res = cli("train", "--resume", str(run), "--quiet", "--max-trials", str(MORE))
    assert res.exit_code == 1, res.output
    assert "No space left on device" in res.stderr and str(run / "checkpoint.tmp") in res.stderr
    assert tree_digest(run / "checkpoint") == checkpoint and not (run / "checkpoint.tmp").exists()
    monkeypatch.undo()
    res = cli("train", "--resume", str(run), "--quiet", "--max-trials", str(MORE))
    assert res.exit_code == 0 and "dropping 2 line(s)" in res.stderr, res.output
    assert strip(read_metrics(run)) == reference


def test_a_read_only_run_dir_and_a_run_dir_that_is_a_file(runs, tmp_path, monkeypatch):
    root, _ = runs
    cfg_file = tmp_path / "short.yaml"
    cfg_file.write_text(yaml.safe_dump(short_config("fit")))
    afile = tmp_path / "afile"
    afile.write_text("x")
    res = cli("train", str(cfg_file), "--run-dir", str(afile), "--quiet")
    assert res.exit_code == 1 and res.stderr.strip() == f"error: {afile}: exists and is not a folder", res.output
    assert afile.read_text() == "x"
    # read-only: the tests may run as root, for whom no mode bit is read-only, so the refusal is
    # the OS's answer to a write, simulated where every file of a run is created
    run = tmp_path / "run"
    shutil.copytree(root / "base", run)
    import modlearn.io

    real = modlearn.io.tempfile.mkstemp

    def read_only(*args, dir=None, **kwargs):
        if dir is not None and Path(dir).resolve().is_relative_to(run.resolve()):
            raise PermissionError(errno.EACCES, "Permission denied", str(Path(dir) / "file"))
        return real(*args, dir=dir, **kwargs)

    monkeypatch.setattr(modlearn.io.tempfile, "mkstemp", read_only)
    before = tree_digest(run)
    res = cli("train", "--resume", str(run), "--quiet", "--max-trials", "7")
    assert res.exit_code == 1, res.output
    assert "Permission denied" in res.stderr and str(run) in res.stderr and "Traceback" not in res.output
    assert tree_digest(run / "checkpoint") == before_checkpoint(before)


def before_checkpoint(tree: dict[str, str]) -> dict[str, str]:
    return {k.split("/", 1)[1]: v for k, v in tree.items() if k.startswith("checkpoint/")}


def test_the_tree_digest_sees_any_change(tmp_path):
    (tmp_path / "a").write_text("1")
    d = tree_digest(tmp_path)
    (tmp_path / "a").write_text("2")
    assert tree_digest(tmp_path) != d and hashlib.sha256(b"2").hexdigest() in tree_digest(tmp_path).values()
