"""``modlearn plugins``: each plugin's version and components; a failing plugin shows as failed,
with the reason, in the table and in ``--json``."""

import json

from conftest import make_fake_distribution
from test_plugins import run_cli

GOOD = """
from typing import ClassVar
from modlearn import ComponentConfig, hookimpl
from modlearn.gates import OracleGate

class NamedOracle(OracleGate):
    kind: ClassVar[str] = "listed_oracle"

@hookimpl
def modlearn_register_components(registry):
    registry.add(NamedOracle)
    registry.add_object("opponent_policy", "listed_policy", object)
"""

RAISES = """
from modlearn import hookimpl

@hookimpl
def modlearn_register_components(registry):
    raise RuntimeError("calibration file missing")
"""


def test_table_and_json_show_versions_components_and_failures(tmp_path):
    make_fake_distribution(tmp_path, "goodplug", GOOD)
    make_fake_distribution(tmp_path, "importfails", "import numpy\nraise ImportError('needs libfoo')\n")
    make_fake_distribution(tmp_path, "hookfails", RAISES)

    res = run_cli(["plugins", "--json"], tmp_path)
    assert res.returncode == 0, res.stderr
    rows = {r["name"]: r for r in json.loads(res.stdout)["plugins"]}
    assert rows["goodplug"]["status"] == "loaded" and rows["goodplug"]["version"] == "1.2.3"
    assert rows["goodplug"]["components"] == ["gate:listed_oracle", "opponent_policy:listed_policy"]
    assert rows["importfails"]["status"] == "failed" and "ImportError: needs libfoo" in rows["importfails"]["error"]
    assert rows["hookfails"]["status"] == "failed"
    assert "modlearn_register_components raised RuntimeError: calibration file missing" in rows["hookfails"]["error"]

    res = run_cli(["plugins"], tmp_path, {"COLUMNS": "200"})
    row = next(line for line in res.stdout.splitlines() if " goodplug " in line)
    assert "1.2.3" in row and "loaded" in row and "gate:listed_oracle" in row

    res = run_cli(["plugins"], tmp_path, {"COLUMNS": "80"})  # a narrow terminal cuts no reason off
    assert res.returncode == 0, res.stderr
    text = res.stdout
    assert "importfails failed: import failed: ImportError: needs libfoo" in text
    assert "hookfails failed: modlearn_register_components raised RuntimeError: calibration file missing" in text
