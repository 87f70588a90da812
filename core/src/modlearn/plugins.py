"""Finding and loading plugins (entry-point group ``modlearn``), built-in and third-party alike."""

from __future__ import annotations

import os
import traceback
from dataclasses import dataclass, field
from importlib import metadata
from types import ModuleType
from typing import Any

import pluggy

from modlearn import hookspecs
from modlearn.registry import Registry

ENTRY_POINT_GROUP = "modlearn"
DISABLE_ENV = "MODLEARN_DISABLE_PLUGINS"


@dataclass
class PluginInfo:
    """What ``modlearn plugins`` shows for one plugin."""

    name: str
    distribution: str | None
    version: str | None
    status: str = "loaded"  # loaded | failed | disabled
    error: str | None = None
    components: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "distribution": self.distribution,
            "version": self.version,
            "status": self.status,
            "error": self.error,
            "components": self.components,
        }


@dataclass
class Plugins:
    """The loaded plugin manager, the registry it filled, and what happened to each plugin."""

    pm: pluggy.PluginManager
    registry: Registry
    info: dict[str, PluginInfo]

    @property
    def hook(self) -> Any:
        return self.pm.hook

    def call_each(self, hook_name: str, **kwargs: Any) -> list[tuple[str, str]]:
        """Call ``hook_name`` on each plugin separately; return ``[(plugin, error)]`` for those
        that raised (the others still run)."""
        errors = []
        for impl in getattr(self.pm.hook, hook_name).get_hookimpls():
            try:
                impl.function(**{k: kwargs[k] for k in impl.argnames})
            except Exception as exc:  # a broken plugin must not take the others down
                errors.append((impl.plugin_name, f"{type(exc).__name__}: {exc}"))
        return errors


def new_plugin_manager() -> pluggy.PluginManager:
    pm = pluggy.PluginManager(ENTRY_POINT_GROUP)
    pm.add_hookspecs(hookspecs)
    return pm


def disabled_plugins() -> set[str]:
    return {n.strip() for n in os.environ.get(DISABLE_ENV, "").split(",") if n.strip()}


def _short_error(exc: BaseException) -> str:
    last = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    where = f" ({last[0].filename}:{last[0].lineno})" if last else ""
    return f"{type(exc).__name__}: {exc}{where}"


def load_plugins(extra: dict[str, ModuleType | object] | None = None, *, entry_points: bool = True) -> Plugins:
    """Load every plugin of the ``modlearn`` entry-point group (unless disabled by
    ``MODLEARN_DISABLE_PLUGINS``) plus ``extra`` (name -> plugin object), then let each register
    its components. Import errors and hook errors are recorded per plugin, never raised."""
    pm = new_plugin_manager()
    info: dict[str, PluginInfo] = {}
    disabled = disabled_plugins()
    if entry_points:
        for ep in sorted(metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
            dist = ep.dist.metadata["Name"] if ep.dist is not None else None
            version = ep.dist.version if ep.dist is not None else None
            pi = PluginInfo(ep.name, dist, version)
            info[ep.name] = pi
            if ep.name in disabled:
                pi.status = "disabled"
                continue
            try:
                pm.register(ep.load(), name=ep.name)
            except Exception as exc:
                pi.status, pi.error = "failed", f"import failed: {_short_error(exc)}"
    for name, obj in (extra or {}).items():
        info[name] = PluginInfo(name, None, None)
        pm.register(obj, name=name)

    registry = Registry()
    for impl in pm.hook.modlearn_register_components.get_hookimpls():
        registry.current_plugin = impl.plugin_name
        try:
            impl.function(registry=registry)
        except Exception as exc:
            pi = info[impl.plugin_name]
            pi.status, pi.error = "failed", f"modlearn_register_components raised {_short_error(exc)}"
            for kinds in registry.entries.values():  # drop what the failed plugin half-registered
                for kind in [k for k, e in kinds.items() if e.plugin == impl.plugin_name]:
                    del kinds[kind]
    registry.current_plugin = "<direct>"
    for plugin, comps in registry.by_plugin().items():
        if plugin in info:
            info[plugin].components = comps
    return Plugins(pm, registry, info)


_loaded: Plugins | None = None


def get_plugins() -> Plugins:
    """The process-wide plugins, loaded on first use."""
    global _loaded
    if _loaded is None:
        _loaded = load_plugins()
    return _loaded


def get_registry() -> Registry:
    return get_plugins().registry


def set_plugins(plugins: Plugins | None) -> Plugins | None:
    """Replace the process-wide plugins (tests); returns the previous ones."""
    global _loaded
    previous, _loaded = _loaded, plugins
    return previous
