"""The example's tests run installed (``pip install ./examples/plugin_example``, as CI does) or
straight from the source tree (the package is then put on ``sys.path`` and registered by hand)."""

import sys
from pathlib import Path

import pytest

try:
    import modlearn_plugin_example  # noqa: F401
except ImportError:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

EXAMPLE = Path(__file__).resolve().parents[1]


@pytest.fixture
def example_plugins(modlearn_plugins):
    """The installed plugins with this one among them (registered here if not installed)."""
    if "plugin_example" not in modlearn_plugins.plugins.info:
        from modlearn_plugin_example import plugin

        modlearn_plugins.register(plugin, name="plugin_example")
    return modlearn_plugins
