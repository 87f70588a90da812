"""The "modlearn" logger: -v / -q on stderr, a run's train.log; run.loggers checked by name and by
what each logger needs."""

import logging

import pytest
import yaml
from conftest import TOY_CONFIG
from modlearn import hookimpl
from modlearn.config import ConfigError, validate_config
from modlearn.training import train

STARTED = "started run"  # DEBUG at a run's start
INFO = "INFO-for-the-test"  # what the toys' plugin below logs at INFO when a run starts


class InfoAtStart:
    @hookimpl
    def modlearn_run_started(self, run_dir, config):
        logging.getLogger("modlearn").info(INFO)


@pytest.fixture
def info_plugin(modlearn_plugins, toy_registry):
    modlearn_plugins.register(InfoAtStart(), name="info_at_start")


def toy_yaml(tmp_path, trials=3, **run):
    data = yaml.safe_load(TOY_CONFIG)
    data["schedule"] = [{"trials": trials, "opponent": "push"}]
    data["run"].update(run)
    path = tmp_path / "toy.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def cli(args, cwd, monkeypatch):
    """The command line in this process (the toys are the process-wide plugins: ``toy_registry``)."""
    import modlearn.commands  # noqa: F401  (the commands join the app)
    from modlearn.cli import app
    from typer.testing import CliRunner

    monkeypatch.chdir(cwd)
    return CliRunner().invoke(app, list(args))


def test_verbose_quiet_and_the_run_log(info_plugin, tmp_path, monkeypatch):
    cfg = toy_yaml(tmp_path)
    runs = {}
    for name, flags in (("default", []), ("verbose", ["-v"]), ("quiet", ["-q"])):
        res = cli([*flags, "train", str(cfg), "--quiet", "--run-dir", name], tmp_path, monkeypatch)
        assert res.exit_code == 0, res.stderr
        runs[name] = (res.stderr, (tmp_path / name / "train.log").read_text())
    err, log = runs["default"]
    assert f"modlearn: {INFO}" in err and STARTED not in err
    err, log = runs["verbose"]
    assert f"modlearn: {INFO}" in err and f"modlearn: {STARTED} verbose: trials 0 to 3" in err
    err, log = runs["quiet"]
    assert err == ""
    for name, (_, log) in runs.items():  # -v and -q are about stderr: the run's log is whole
        assert f" DEBUG modlearn: {STARTED} {name}: trials 0 to 3" in log and f" INFO modlearn: {INFO}" in log
        assert " DEBUG modlearn: provenance: " in log and "ended: completed after 3 trials" in log


def test_root_quiet_silences_the_progress_too(info_plugin, tmp_path, monkeypatch):
    cfg = toy_yaml(tmp_path)
    loud = cli(["train", str(cfg), "--run-dir", "loud"], tmp_path, monkeypatch)
    quiet = cli(["-q", "train", str(cfg), "--run-dir", "quiet"], tmp_path, monkeypatch)
    assert loud.exit_code == 0 and quiet.exit_code == 0, (loud.stderr, quiet.stderr)
    assert "trials" in loud.stderr and quiet.stderr == ""  # the progress lines name the trials
    assert (tmp_path / "quiet" / "metrics.jsonl").read_text().count("\n") == 3


def test_verbose_and_quiet_together_is_a_usage_error(toy_registry, tmp_path, monkeypatch):
    res = cli(["-v", "-q", "plugins"], tmp_path, monkeypatch)
    assert res.exit_code == 2 and "-v/--verbose and -q/--quiet cannot be given together" in res.stderr


def test_a_resume_appends_to_the_run_log(toy_registry, tmp_path):
    data = yaml.safe_load(TOY_CONFIG)
    data["schedule"] = [{"trials": 4, "opponent": "push"}]
    cfg = validate_config(data, toy_registry)
    train(cfg, run_dir=tmp_path / "r", stop_after=2)
    train(cfg, run_dir=tmp_path / "r", resume=True)
    log = (tmp_path / "r" / "train.log").read_text()
    assert log.count(STARTED) == 1 and log.count("resumed run") == 1 and log.count("ended: ") == 2


def test_an_unknown_logger_is_one_config_error(toy_registry, modlearn_plugins, tmp_path):
    modlearn_plugins.registry.add_object("logger", "dashboard", lambda: None)
    data = yaml.safe_load(TOY_CONFIG)
    data["run"]["loggers"] = ["dashbord"]
    with pytest.raises(ConfigError) as exc:
        validate_config(data, toy_registry, source="toy.yaml")
    assert "run.loggers.0: unknown logger 'dashbord'; known: " in str(exc.value)
    assert "dashboard" in str(exc.value) and "Did you mean 'dashboard'?" in str(exc.value)


def test_an_unknown_logger_on_the_command_line(toy_registry, tmp_path, monkeypatch):
    cfg = toy_yaml(tmp_path, loggers=["nope"])
    res = cli(["train", str(cfg), "--quiet"], tmp_path, monkeypatch)
    assert res.exit_code == 2 and "Traceback" not in res.stderr
    line = cfg.read_text().splitlines().index("  - nope") + 1
    assert f"line {line}, run.loggers.0: unknown logger 'nope'; known: " in res.stderr, res.stderr
    assert not (tmp_path / "runs").exists()


def test_a_logger_that_cannot_run_stops_the_run_before_it_starts(modlearn_plugins, toy_registry, tmp_path):
    modlearn_plugins.registry.add_object("logger", "needy", lambda: "the needy package is not installed")
    data = yaml.safe_load(TOY_CONFIG)
    data["run"]["loggers"] = ["needy"]
    cfg = validate_config(data, toy_registry)  # the config is valid: a run's config stays readable
    with pytest.raises(ConfigError, match="run.loggers: logger 'needy' cannot run: the needy package is not installed"):
        train(cfg, run_dir=tmp_path / "r")
    assert not (tmp_path / "r").exists()
