"""train.yaml selects this plugin's components; a shortened run trains with them."""

from pathlib import Path

import pytest
from modlearn.config import load_config

TRAIN = Path(__file__).resolve().parents[1] / "train.yaml"


def test_train_yaml_selects_the_example_components(example_plugins, tmp_path):
    registry = example_plugins.registry
    if "pymunk_passing" not in registry.kinds("environment"):
        pytest.skip("the passing simulator plugin (modlearn-sim_pymunk) is not installed")
    cfg = load_config(TRAIN, registry)
    assert cfg.agent.gate.kind == "mosaic"
    opponents = {s.opponent for s in cfg.schedule} | {c for s in cfg.schedule for c in (s.choices or ())}
    assert {"switch_lane", "block_facing"} <= opponents

    from modlearn.training import read_metrics, train

    short = load_config(TRAIN, registry, ["schedule=[{trials: 2, opponent: switch_lane}, "
                                          "{trials: 2, opponent: block_facing}]"])  # fmt: skip
    run = train(short, run_dir=tmp_path / "run")
    recs = read_metrics(run.directory)
    assert [r["opponent"] for r in recs] == ["switch_lane"] * 2 + ["block_facing"] * 2
