"""The component registry: which classes plug into which slot under which ``kind`` name."""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from typing import Any, Literal

from pydantic import create_model

from modlearn.interfaces import Component, ComponentConfig

#: The slots the core knows; plugins may add more (each slot is just a name).
CORE_SLOTS = ("environment", "predictor", "planner", "gate", "drive", "perception")


class RegistryError(LookupError):
    """A lookup or registration failed; the message names the slot, the kind and the choices."""


def did_you_mean(name: str, choices: list[str] | tuple[str, ...]) -> str:
    """``" Did you mean 'x'?"`` for the closest of ``choices``, or ``""``."""
    close = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.5)
    return f" Did you mean '{close[0]}'?" if close else ""


@dataclass
class Entry:
    slot: str
    kind: str
    obj: Any
    plugin: str
    config_model: type[ComponentConfig] | None = None


@dataclass
class Registry:
    """Slot -> kind -> registered class (or object). Filled by ``modlearn_register_components``."""

    entries: dict[str, dict[str, Entry]] = field(default_factory=dict)
    current_plugin: str = "<direct>"

    def add(self, cls: type[Component]) -> type[Component]:
        """Register a component class under ``cls.slot`` / ``cls.kind``; returns ``cls``."""
        for attr in ("slot", "kind"):
            if not isinstance(getattr(cls, attr, None), str):
                raise RegistryError(f"{cls.__qualname__} has no string '{attr}' class attribute")
        base = getattr(cls, "Config", ComponentConfig)
        if not (isinstance(base, type) and issubclass(base, ComponentConfig)):
            raise RegistryError(f"{cls.__qualname__}.Config must subclass modlearn.ComponentConfig")
        if "kind" in base.model_fields:
            raise RegistryError(f"{cls.__qualname__}.Config must not declare 'kind'; the registry adds it")
        model = create_model(
            f"{cls.__name__}Config",
            __base__=base,
            __module__=base.__module__,
            kind=(Literal[cls.kind], cls.kind),  # type: ignore[valid-type]
        )
        self._put(Entry(cls.slot, cls.kind, cls, self.current_plugin, model))
        return cls

    def add_object(self, slot: str, name: str, obj: Any) -> None:
        """Register a named object that is not a component (e.g. an opponent policy)."""
        self._put(Entry(slot, name, obj, self.current_plugin))

    def _put(self, entry: Entry) -> None:
        kinds = self.entries.setdefault(entry.slot, {})
        if entry.kind in kinds:
            other = kinds[entry.kind].plugin
            raise RegistryError(
                f"{entry.slot} '{entry.kind}' is registered by plugin '{other}' already"
                f" (plugin '{entry.plugin}' tried again)"
            )
        kinds[entry.kind] = entry

    def drop_plugin(self, plugin: str) -> None:
        """Remove everything ``plugin`` registered (a plugin that failed)."""
        for kinds in self.entries.values():
            for kind in [k for k, e in kinds.items() if e.plugin == plugin]:
                del kinds[kind]

    def kinds(self, slot: str) -> list[str]:
        return sorted(self.entries.get(slot, {}))

    def entry(self, slot: str, kind: str) -> Entry:
        kinds = self.entries.get(slot, {})
        if kind not in kinds:
            names = sorted(kinds)
            raise RegistryError(
                f"no {slot} named '{kind}'; registered: {', '.join(names) or '(none)'}."
                + did_you_mean(kind, names)
            )
        return kinds[kind]

    def get(self, slot: str, kind: str) -> Any:
        return self.entry(slot, kind).obj

    def config_model(self, slot: str, kind: str) -> type[ComponentConfig]:
        model = self.entry(slot, kind).config_model
        if model is None:
            raise RegistryError(f"{slot} '{kind}' is an object, not a configurable component")
        return model

    def build(self, config: ComponentConfig | dict[str, Any], slot: str, **context: Any) -> Any:
        """Construct the component that ``config`` (a validated model or a dict with ``kind``) names."""
        if isinstance(config, dict):
            if "kind" not in config:
                raise RegistryError(f"{slot} config has no 'kind'; registered: {', '.join(self.kinds(slot))}")
            config = self.config_model(slot, config["kind"]).model_validate(config)
        cls = self.get(slot, config.kind)  # type: ignore[attr-defined]
        return cls(config, **context)

    def by_plugin(self) -> dict[str, list[str]]:
        out: dict[str, list[str]] = {}
        for slot, kinds in sorted(self.entries.items()):
            for kind, e in sorted(kinds.items()):
                out.setdefault(e.plugin, []).append(f"{slot}:{kind}")
        return out
