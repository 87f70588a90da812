import json
import os
import subprocess
import sys

from conftest import make_fake_distribution
from modlearn import hookimpl
from modlearn.plugins import load_plugins

MODLEARN = [sys.executable, "-c", "from modlearn.cli import main; main()"]


def run_cli(args, extra_path=None, env=None):
    e = dict(os.environ)
    if extra_path:
        e["PYTHONPATH"] = os.pathsep.join([str(extra_path), e.get("PYTHONPATH", "")])
    e.update(env or {})
    return subprocess.run(MODLEARN + args, capture_output=True, text=True, env=e, timeout=60)


def test_builtin_gates_load_through_entry_points():
    plugins = load_plugins()
    info = plugins.info["core_gates"]
    assert info.status == "loaded" and info.distribution == "modlearn"
    assert {"gate:paper", "gate:oracle"} <= set(info.components)


def test_raising_hook_is_reported_and_others_load():
    class Broken:
        @hookimpl
        def modlearn_register_components(self, registry):
            from toys import ToyEnv

            registry.add(ToyEnv)
            raise RuntimeError("boom")

    plugins = load_plugins({"broken": Broken()})
    assert plugins.info["broken"].status == "failed"
    assert "boom" in plugins.info["broken"].error
    assert "toy_corridor" not in plugins.registry.kinds("environment")  # half-registration removed
    assert "paper" in plugins.registry.kinds("gate")


def test_failed_import_and_disable_via_cli(tmp_path):
    make_fake_distribution(tmp_path, "badplug", "raise ImportError('needs libfoo')\n")
    res = run_cli(["plugins", "--json"], tmp_path)
    assert res.returncode == 0, res.stderr
    rows = {r["name"]: r for r in json.loads(res.stdout)["plugins"]}
    assert rows["badplug"]["status"] == "failed"
    assert "needs libfoo" in rows["badplug"]["error"]
    assert rows["badplug"]["distribution"] == "badplug" and rows["badplug"]["version"] == "1.2.3"
    assert rows["core_gates"]["status"] == "loaded"

    res = run_cli(["plugins", "--json"], tmp_path, {"MODLEARN_DISABLE_PLUGINS": "badplug, core_gates"})
    rows = {r["name"]: r for r in json.loads(res.stdout)["plugins"]}
    assert rows["badplug"]["status"] == "disabled" and rows["core_gates"]["status"] == "disabled"


def test_third_party_plugin_registers_and_adds_command(tmp_path):
    src = '''
from modlearn import hookimpl

@hookimpl
def modlearn_register_commands(app):
    @app.command("hello")
    def hello():
        print("hello from thirdparty")
'''
    make_fake_distribution(tmp_path, "thirdparty", src)
    res = run_cli(["hello"], tmp_path)
    assert res.returncode == 0, res.stderr
    assert "hello from thirdparty" in res.stdout


def test_plugins_command_does_not_import_heavy_libraries():
    code = (
        "import sys; from modlearn.plugins import load_plugins; load_plugins();"
        "heavy=[m for m in ('torch','pymunk','can','numba','pymavlink','matplotlib') if m in sys.modules];"
        "print(','.join(heavy))"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "", f"loading plugins imported {res.stdout.strip()}"
