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


def test_a_failed_plugin_is_unregistered_and_its_hooks_do_not_run(tmp_path):
    calls = []

    class Broken:
        @hookimpl
        def modlearn_register_components(self, registry):
            raise RuntimeError("boom")

        @hookimpl
        def modlearn_trial_finished(self, run_dir, record):
            calls.append(record)

    plugins = load_plugins({"broken": Broken()})
    assert plugins.info["broken"].status == "failed"
    assert plugins.pm.get_plugin("broken") is None
    assert plugins.call_each("modlearn_trial_finished", run_dir="r", record={}) == [] and calls == []


def test_a_misspelt_hook_is_a_load_error_naming_plugin_and_hook():
    class Misspelt:
        @hookimpl
        def modlearn_register_component(self, registry):  # the hook is modlearn_register_components
            pass

    class Fine:
        @hookimpl
        def modlearn_register_components(self, registry):
            from toys import ToyEnv

            registry.add(ToyEnv)

    plugins = load_plugins({"misspelt": Misspelt(), "fine": Fine()})
    info = plugins.info["misspelt"]
    assert info.status == "failed"
    assert "unknown hook 'modlearn_register_component'" in info.error
    assert "Did you mean 'modlearn_register_components'?" in info.error
    assert plugins.pm.get_plugin("misspelt") is None
    assert plugins.info["fine"].status == "loaded" and "toy_corridor" in plugins.registry.kinds("environment")


def test_a_hook_without_the_marker_is_reported():
    class Unmarked:
        def modlearn_register_components(self, registry):
            pass

    info = load_plugins({"unmarked": Unmarked()}).info["unmarked"]
    assert info.status == "failed" and "not marked with @modlearn.hookimpl" in info.error


def test_commands_of_a_plugin_that_fails_are_not_added(tmp_path):
    src = '''
from modlearn import hookimpl

@hookimpl
def modlearn_register_commands(app):
    @app.command("half")
    def half():
        print("should not run")
    raise RuntimeError("second command broke")

@hookimpl
def modlearn_run_started(run_dir, config):
    print("run hook of a failed plugin")
'''
    make_fake_distribution(tmp_path, "halfplug", src)
    res = run_cli(["half"], tmp_path)
    assert res.returncode == 2 and "should not run" not in res.stdout
    assert "plugin 'halfplug' failed to add its commands: RuntimeError: second command broke" in res.stderr
    res = run_cli(["plugins", "--json"], tmp_path)
    rows = {r["name"]: r for r in json.loads(res.stdout)["plugins"]}
    assert rows["halfplug"]["status"] == "failed" and "second command broke" in rows["halfplug"]["error"]


def test_misspelt_hook_via_cli_listing(tmp_path):
    src = "from modlearn import hookimpl\n\n@hookimpl\ndef modlearn_register_comands(app):\n    pass\n"
    make_fake_distribution(tmp_path, "typoplug", src)
    res = run_cli(["plugins", "--json"], tmp_path)
    assert res.returncode == 0, res.stderr
    row = {r["name"]: r for r in json.loads(res.stdout)["plugins"]}["typoplug"]
    assert row["status"] == "failed" and "unknown hook 'modlearn_register_comands'" in row["error"]
    assert "Did you mean 'modlearn_register_commands'?" in row["error"]
