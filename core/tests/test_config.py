import pytest
from modlearn.config import ConfigError, apply_override, load_config, validate_config

GOOD = """\
seed: 3
environment: {kind: toy_corridor, length: 4}
agent:
  predictor: {kind: toy_counts}
  planner: {kind: toy_vi, gamma: 0.8}
  gate: {kind: paper, window: 5}
schedule:
  - {trials: 4, opponent: push}
  - {trials: 4, opponent: random}
"""


def write(tmp_path, text, name="c.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def error_of(path, registry, overrides=()):
    with pytest.raises(ConfigError) as info:
        load_config(path, registry, overrides)
    return str(info.value)


def test_good_config_loads(tmp_path, toy_registry):
    cfg = load_config(write(tmp_path, GOOD), toy_registry)
    assert cfg.seed == 3
    assert cfg.environment.length == 4
    assert cfg.agent.gate.window == 5
    assert [s.opponent for s in cfg.schedule] == ["push", "random"]


def test_unknown_key_names_line_path_and_suggestion(tmp_path, toy_registry):
    msg = error_of(write(tmp_path, GOOD.replace("window: 5", "windw: 5")), toy_registry)
    assert "line 6" in msg and "agent.gate.windw" in msg
    assert "unknown key 'windw'" in msg and "Did you mean 'window'?" in msg
    assert str(tmp_path / "c.yaml") in msg


def test_unknown_kind_lists_registered(tmp_path, toy_registry):
    msg = error_of(write(tmp_path, GOOD.replace("kind: paper", "kind: papr")), toy_registry)
    assert "agent.gate" in msg and "unknown kind 'papr'" in msg
    assert "paper" in msg and "oracle" in msg and "Did you mean 'paper'?" in msg


def test_wrong_type_and_range(tmp_path, toy_registry):
    msg = error_of(write(tmp_path, GOOD.replace("gamma: 0.8", "gamma: 1.5").replace("seed: 3", "seed: x")), toy_registry)
    assert "agent.planner.gamma" in msg and "less than 1" in msg
    assert "line 1, seed" in msg


def test_missing_file_and_yaml_syntax(tmp_path, toy_registry):
    assert "no such file" in error_of(tmp_path / "nope.yaml", toy_registry)
    msg = error_of(write(tmp_path, "seed: [1, 2\nagent: 3\n"), toy_registry)
    assert "YAML syntax error" in msg and "line" in msg


def test_top_level_must_be_mapping(toy_registry):
    with pytest.raises(ConfigError, match="mapping"):
        validate_config([1, 2], toy_registry)


def test_override_sets_and_validates(tmp_path, toy_registry):
    path = write(tmp_path, GOOD)
    cfg = load_config(path, toy_registry, ["agent.gate.window=20", "schedule.1.trials=7"])
    assert cfg.agent.gate.window == 20 and cfg.schedule[1].trials == 7
    msg = error_of(path, toy_registry, ["agent.gate.window=-1"])
    assert "agent.gate.window" in msg
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        apply_override({}, "agent.gate.window")
    with pytest.raises(ConfigError, match="not an index"):
        apply_override({"schedule": []}, "schedule.3.trials=1")


def test_schema_includes_plugin_configs(toy_registry):
    from modlearn.config import config_schema

    text = str(config_schema(toy_registry))
    assert "toy_corridor" in text and "paper" in text and "window" in text
