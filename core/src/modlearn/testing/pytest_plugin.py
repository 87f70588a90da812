"""pytest plugin shipped with modlearn (entry point ``pytest11: modlearn``)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from modlearn.plugins import Plugins, load_plugins, set_plugins


class PluginSandbox:
    """Loads the installed plugins plus extra ones, as the process-wide plugins, for one test."""

    def __init__(self) -> None:
        self.extra: dict[str, Any] = {}
        self.plugins: Plugins = load_plugins()
        set_plugins(self.plugins)

    def register(self, plugin: Any, name: str = "test_plugin") -> Plugins:
        """Add ``plugin`` (a module or object with hook implementations) and reload."""
        self.extra[name] = plugin
        self.plugins = load_plugins(self.extra)
        set_plugins(self.plugins)
        return self.plugins

    @property
    def registry(self):  # noqa: ANN201
        return self.plugins.registry


@pytest.fixture
def modlearn_plugins() -> Iterator[PluginSandbox]:
    """The installed plugins; ``modlearn_plugins.register(obj, name)`` adds one for this test."""
    previous = set_plugins(None)
    sandbox = PluginSandbox()
    try:
        yield sandbox
    finally:
        set_plugins(previous)


@pytest.fixture
def modlearn_register(modlearn_plugins: PluginSandbox) -> Callable[..., Plugins]:
    """Shortcut: ``modlearn_register(plugin_obj, name="x")``."""
    return modlearn_plugins.register


@pytest.fixture
def modlearn_no_thread_left() -> Iterator[None]:
    """Fails the test if a thread it started is still alive 2 s after it ends (for drives,
    emulators and loops that must shut down cleanly). Use with ``autouse`` in a conftest."""
    before = threading.active_count()
    yield
    deadline = time.monotonic() + 2.0
    while threading.active_count() > before and time.monotonic() < deadline:
        time.sleep(0.01)
    assert threading.active_count() == before, [t.name for t in threading.enumerate()]
