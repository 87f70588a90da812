"""Every command of the command line, built-in and plugin alike, with bad arguments: one message,
exit 2 (bad input) or 1 (an OS error), never a traceback.

The commands are enumerated from the typer app, so a new command is covered without a change
here: each one is run with no arguments, with an unknown option, and with each of its parameters
in turn set to a bad value (the others good where this file knows a good value, left at their
defaults otherwise)."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest
import typer
from typer.core import TyperOption
from modlearn.cli import build_app, main

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
TINY = "schedule=[{trials: 2, opponent: block_right}]"


class CaseTimeout(BaseException):
    """A case ran too long: a bad argument was accepted (not an Exception, so no handler eats it)."""


def commands() -> list[tuple[tuple[str, ...], object]]:
    """Every leaf command of the app as ``(path, command)``, plugin commands included."""
    found = []

    def walk(cmd, path: tuple[str, ...]) -> None:
        subs = getattr(cmd, "commands", None)
        if subs:
            for name, sub in sorted(subs.items()):
                walk(sub, (*path, name))
        else:
            found.append((path, cmd))

    walk(typer.main.get_command(build_app()), ())
    return found


@pytest.fixture(scope="module")
def places(tmp_path_factory):
    """Good values (a tiny trained run, the shipped configs) and bad ones (a file where a folder
    is needed, a garbage file)."""
    root = tmp_path_factory.mktemp("cli_errors")
    run = root / "run"
    code, _, err = invoke(["train", str(EXAMPLES / "passing.yaml"), "--set", TINY, "--run-dir", str(run), "--quiet"])
    assert code == 0, err
    garbage = root / "garbage.bin"
    garbage.write_bytes(b"\x00\xff\xfe not yaml: [")
    return {"root": root, "run": run, "garbage": garbage, "under_a_file": garbage / "sub" / "x.yaml"}


def invoke(argv: list[str], seconds: float = 60.0) -> tuple[int, str, str]:
    """Run the command line in this process; (exit code, stdout, stderr)."""
    import contextlib
    import io

    def expire(signum, frame):
        raise CaseTimeout(f"still running after {seconds} s: {argv}")

    out, err = io.StringIO(), io.StringIO()
    old = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                main(argv)
                code = 0
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    return code, out.getvalue(), err.getvalue()


def good_values(path: tuple[str, ...], places) -> dict[str, list[str]]:
    """Arguments that are right for this command (by parameter name), so that the bad one is the
    reason it fails; and for long-running commands, settings that keep an accepted value short."""
    run, deploy = str(places["run"]), str(EXAMPLES / "deploy_can_hil.yaml")
    by_command = {
        ("train",): {"config": [str(EXAMPLES / "passing.yaml")], "set_": ["--set", TINY], "quiet": ["--quiet"]},
        ("experiment", "fig7"): {"config": ["--config", str(EXAMPLES / "passing.yaml")], "set_": ["--set", TINY],
                                 "seeds": ["--seeds", "1"], "conditions": ["--conditions", "multi_sched"],
                                 "workers": ["--workers", "1"], "output": ["--out", str(places["root"] / "f7")]},
        ("deploy",): {"config": [deploy], "run": ["--run", run], "emulate": ["--emulate"], "quiet": ["--quiet"],
                      "duration": ["--duration", "0.5"], "episodes": ["--episodes", "1"]},
        ("can", "monitor"): {"duration": ["--duration", "0.2"], "interface": ["--interface", "virtual"]},
        ("can", "emulate"): {"duration": ["--duration", "0.2"], "interface": ["--interface", "virtual"]},
        ("config", "validate"): {"file": [str(EXAMPLES / "passing.yaml")]},
        ("eval",): {"run_dir": [run], "trials": ["--trials", "1"]},
        ("plot",): {"run_dirs": [run], "output": ["--out", str(places["root"] / "p.png")]},
        ("plugin", "new"): {"name": ["my_gate"], "directory": ["--dir", str(places["root"] / "plugins")]},
        ("sim", "render"): {"out": ["--out", str(places["root"] / "r.png")]},
        ("sim", "record"): {"out": ["--out", str(places["root"] / "r.gif")]},
    }
    return by_command.get(path, {})


def base_type(param) -> type | None:
    """The value type of a typer parameter (``Path | None`` -> Path, ``list[Path]`` -> Path)."""
    import enum
    import typing

    t = param.type_descriptor.annotation
    while typing.get_args(t):
        args = [a for a in typing.get_args(t) if a is not type(None)]
        t = args[0]
    return t if isinstance(t, type) and not issubclass(t, enum.Enum) else enum.Enum if isinstance(t, type) else None


def bad_values(param, places) -> list[str]:
    """Values no command should accept for a parameter of this type."""
    import enum

    t = base_type(param)
    if getattr(param, "is_flag", False) or t is bool:
        return []  # flags take no value
    if t is enum.Enum:
        return ["nope"]
    if t is Path:
        return [str(places["under_a_file"]), str(places["garbage"])]
    if t is int:
        return ["-1", "x"]
    if t is float:
        return ["-1", "nan", "x"]
    return []  # free text: no value is wrong for every command (names, interfaces, ...)


def option_flag(param) -> str | None:
    return next((o for o in param.opts if o.startswith("--")), None) if isinstance(param, TyperOption) else None


def cases(places) -> list[tuple[str, list[str]]]:
    out = []
    for path, cmd in commands():
        good = good_values(path, places)
        if any(p.required for p in cmd.params):  # without arguments a command may simply run
            out.append((" ".join(path) + " (no arguments)", [*path]))
        out.append((" ".join(path) + " --no-such-option", [*path, "--no-such-option"]))
        for param in cmd.params:
            if param.name in ("help",) or option_flag(param) == "--help":
                continue
            for value in bad_values(param, places):
                argv = list(path)
                for other in cmd.params:
                    if other is param or other.name not in good:
                        continue
                    argv += good[other.name]
                flag = option_flag(param)
                argv += [flag, value] if flag else [value]
                out.append((" ".join(path) + f" {flag or param.name}={value!r}", argv))
    return out


#: the failures the issue found, each by its command line
NAMED = [
    ("eval --trials 0", lambda p: ["eval", str(p["run"]), "--trials", "0"]),
    ("plot --window 0", lambda p: ["plot", str(p["run"]), "--window", "0", "--out", str(p["root"] / "w.png")]),
    ("sim record x.avi", lambda p: ["sim", "record", "--out", str(p["root"] / "x.avi")]),
    ("sim render --opponent nobody", lambda p: ["sim", "render", "--opponent", "nobody", "--out", str(p["root"] / "n.png")]),
    ("sim record --side middle", lambda p: ["sim", "record", "--side", "middle", "--out", str(p["root"] / "m.gif")]),
    ("can monitor --profile foo", lambda p: ["can", "monitor", "--profile", "foo", "--duration", "0.2"]),
    ("can monitor --interface socketcan (no device)",
     lambda p: ["can", "monitor", "--interface", "socketcan", "--channel", "nosuchcan0", "--duration", "0.2"]),
    ("config validate a folder", lambda p: ["config", "validate", str(p["root"])]),
    ("eval into a read-only place", lambda p: ["eval", str(p["under_a_file"]), "--trials", "1"]),
    ("plot --out under a file", lambda p: ["plot", str(p["run"]), "--out", str(p["under_a_file"])]),
    ("experiment --out is a file", lambda p: ["experiment", "fig7", "--config", str(EXAMPLES / "passing.yaml"), "--set",
                                             TINY, "--seeds", "1", "--conditions", "multi_sched", "--workers", "1",
                                             "--out", str(p["garbage"])]),
    ("experiment --seeds 0", lambda p: ["experiment", "fig7", "--config", str(EXAMPLES / "passing.yaml"), "--seeds", "0",
                                       "--out", str(p["root"] / "f0")]),
    ("experiment unknown condition", lambda p: ["experiment", "fig7", "--config", str(EXAMPLES / "passing.yaml"),
                                               "--conditions", "multi_shed", "--out", str(p["root"] / "f1")]),
    ("deploy a training config", lambda p: ["deploy", str(EXAMPLES / "passing.yaml"), "--run", str(p["run"])]),
]


def assert_clean(label: str, code: int, out: str, err: str) -> None:
    text = out + err
    assert "Traceback" not in text, f"{label}: a traceback\n{text[-3000:]}"
    assert "internal error" not in text, f"{label}: an unexpected exception\n{text[-2000:]}"
    assert code in (1, 2), f"{label}: exit {code}, expected 1 or 2\n{text[-2000:]}"
    assert err.strip() or "Usage" in out, f"{label}: no message on stderr\n{out[-1000:]}"


def test_the_command_list_includes_plugin_commands():
    paths = {p for p, _ in commands()}
    assert {("train",), ("eval",), ("plot",), ("experiment", "fig7"), ("deploy",), ("config", "validate"),
            ("sim", "render"), ("can", "monitor")} <= paths  # fmt: skip


def test_every_command_with_bad_arguments_gives_one_message(places, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # defaults that write files (passing.png, runs/) land here
    all_cases = cases(places)
    assert len(all_cases) > 40
    failures = []
    for label, argv in all_cases:
        code, out, err = invoke(argv)
        try:
            assert_clean(label, code, out, err)
        except AssertionError as exc:
            failures.append(str(exc).split("\nassert")[0])
    assert not failures, f"{len(failures)} of {len(all_cases)} cases:\n" + "\n".join(failures)


@pytest.mark.parametrize("label,make", NAMED, ids=[n for n, _ in NAMED])
def test_the_reported_failures_are_messages(places, tmp_path, monkeypatch, label, make):
    monkeypatch.chdir(tmp_path)
    code, out, err = invoke(make(places))
    assert_clean(label, code, out, err)


def test_the_error_handler_turns_exceptions_into_one_message(capfd, monkeypatch):
    """The root group's handler, on a command app of its own: input errors exit 2, OS errors exit 1
    naming the path, anything else one line saying it is a bug (MODLEARN_TRACEBACK=1 shows it)."""
    from modlearn.cli import _Group, _refuse_non_finite
    from modlearn.config import ConfigError
    from pydantic import BaseModel, Field

    class M(BaseModel):
        n: int = Field(ge=0)

    raises = {
        "config": ConfigError("c.yaml: invalid config (1 problem)\n  line 2, seed: wrong"),
        "value": ValueError("the run has no checkpoint"),
        "pydantic": None,
        "full": OSError(28, "No space left on device", "/runs/r/metrics.jsonl"),
        "denied": PermissionError(13, "Permission denied", "/runs/r"),
        "bug": ZeroDivisionError("division by zero"),
    }
    demo = typer.Typer(cls=_Group)
    for name, exc in raises.items():

        def command(exc=exc) -> None:
            if exc is None:
                M(n=-1)
            raise exc

        demo.command(name)(command)

    @demo.command("rate")
    def rate(hz: float = 1.0) -> None:
        print(hz)

    expected = {"config": (2, "line 2, seed: wrong"), "value": (2, "error: the run has no checkpoint"),
                "pydantic": (2, "n: Input should be greater than or equal to 0 (got -1)"),
                "full": (1, "error: No space left on device: /runs/r/metrics.jsonl"),
                "denied": (1, "error: Permission denied: /runs/r"), "bug": (1, "internal error: ZeroDivisionError")}  # fmt: skip
    command = _refuse_non_finite(typer.main.get_command(demo))
    for name, (code, text) in expected.items():
        with pytest.raises(SystemExit) as info:
            command.main(args=[name], prog_name="demo")
        out, err = capfd.readouterr()
        assert info.value.code == code, (name, err)
        assert text in err and "Traceback" not in out + err, (name, err)
        assert len(err.strip().splitlines()) <= 2, (name, err)  # one message
    with pytest.raises(SystemExit) as info:
        command.main(args=["rate", "--hz", "nan"], prog_name="demo")
    assert info.value.code == 2 and "not a finite number" in capfd.readouterr().err
    monkeypatch.setenv("MODLEARN_TRACEBACK", "1")
    with pytest.raises(ZeroDivisionError):
        command.main(args=["bug"], prog_name="demo")
