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
from modlearn.registry import Registry, did_you_mean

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

    def fail(self, name: str, error: str) -> None:
        """Mark plugin ``name`` failed: unregistered from pluggy (none of its hooks runs again, neither
        commands nor run hooks) and its components removed from the registry."""
        pi = self.info.setdefault(name, PluginInfo(name, None, None))
        if pi.status != "failed":
            pi.status, pi.error = "failed", error
        if self.pm.get_plugin(name) is not None:
            self.pm.unregister(name=name)
        self.registry.drop_plugin(name)
        pi.components = []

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


def _hook_names() -> list[str]:
    return sorted(n for n in vars(hookspecs) if n.startswith(f"{ENTRY_POINT_GROUP}_"))


def _unknown_hooks(pm: pluggy.PluginManager) -> list[tuple[str, str]]:
    """``(plugin, message)`` for each hook implementation no hookspec knows (a misspelt name):
    pluggy's ``check_pending``, asked again after each plugin it names is set aside."""
    found: list[tuple[str, str]] = []
    while True:
        try:
            pm.check_pending()
            return found
        except pluggy.PluginValidationError as exc:
            name = pm.get_name(exc.plugin) or repr(exc.plugin)
            hooks = [h for h in vars(pm.hook) if not h.startswith("_") and not getattr(pm.hook, h).has_spec()
                     and any(i.plugin_name == name for i in getattr(pm.hook, h).get_hookimpls())]  # fmt: skip
            for hook in hooks or ["?"]:
                found.append((name, f"unknown hook '{hook}' (no such hookspec; the hooks are {', '.join(_hook_names())})."
                                    + did_you_mean(hook, _hook_names())))  # fmt: skip
            pm.unregister(name=name)


def _unmarked_hooks(plugin: object) -> list[str]:
    """Hook functions of ``plugin`` without ``@modlearn.hookimpl``: pluggy never calls them."""
    marker = f"{ENTRY_POINT_GROUP}_impl"
    names = _hook_names()
    return [n for n in dir(plugin) if n in names and callable(getattr(plugin, n, None))
            and not hasattr(getattr(plugin, n), marker)]  # fmt: skip


def load_plugins(extra: dict[str, ModuleType | object] | None = None, *, entry_points: bool = True) -> Plugins:
    """Load every plugin of the ``modlearn`` entry-point group (unless disabled by
    ``MODLEARN_DISABLE_PLUGINS``) plus ``extra`` (name -> plugin object), then let each register
    its components. Import errors, unknown hook names (pluggy's ``check_pending``) and hook errors
    are recorded per plugin, never raised; a failed plugin is unregistered from pluggy."""
    pm = new_plugin_manager()
    info: dict[str, PluginInfo] = {}
    registry = Registry()
    plugins = Plugins(pm, registry, info)
    disabled = disabled_plugins()
    candidates: list[tuple[str, Any]] = []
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
                candidates.append((ep.name, ep.load()))
            except Exception as exc:
                pi.status, pi.error = "failed", f"import failed: {_short_error(exc)}"
    for name, obj in (extra or {}).items():
        info[name] = PluginInfo(name, None, None)
        candidates.append((name, obj))
    for name, obj in candidates:
        unmarked = _unmarked_hooks(obj)
        if unmarked:
            plugins.fail(name, f"{', '.join(unmarked)} not marked with @modlearn.hookimpl (pluggy would never call it)")
            continue
        try:
            pm.register(obj, name=name)
        except Exception as exc:  # a hook with arguments its hookspec does not have
            plugins.fail(name, f"invalid hook: {exc}")
    for name, error in _unknown_hooks(pm):
        plugins.fail(name, error)

    failed: list[tuple[str, str]] = []
    for impl in pm.hook.modlearn_register_components.get_hookimpls():
        registry.current_plugin = impl.plugin_name
        try:
            impl.function(registry=registry)
        except Exception as exc:
            failed.append((impl.plugin_name, f"modlearn_register_components raised {_short_error(exc)}"))
            registry.drop_plugin(impl.plugin_name)  # what the failed plugin half-registered
    registry.current_plugin = "<direct>"
    for name, error in failed:
        plugins.fail(name, error)
    for plugin, comps in registry.by_plugin().items():
        if plugin in info:
            info[plugin].components = comps
    return plugins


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
