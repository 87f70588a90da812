import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MODLEARN = [sys.executable, "-c", "from modlearn.cli import main; main()"]


def run(*args):
    return subprocess.run(MODLEARN + list(args), capture_output=True, text=True, timeout=120, cwd=ROOT)


def test_version():
    res = run("--version")
    assert res.returncode == 0 and res.stdout.startswith("modlearn ")


def test_schema_is_json():
    res = run("config", "schema")
    assert res.returncode == 0, res.stderr
    schema = json.loads(res.stdout)
    assert "agent" in schema["properties"] and "schedule" in schema["properties"]


def test_validate_bad_file_exits_2_without_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("seed: 1\nagent:\n  gate: {kind: papre}\nschedule: []\nextra_key: 1\n")
    res = run("config", "validate", str(bad))
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert "extra_key" in res.stderr and "line 5" in res.stderr
    assert "unknown kind 'papre'" in res.stderr and "Did you mean 'paper'?" in res.stderr


def test_validate_missing_file():
    res = run("config", "validate", "no/such.yaml")
    assert res.returncode == 2 and "no such file" in res.stderr
