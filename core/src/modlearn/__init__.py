"""modlearn: modular model-based reinforcement learning on robots.

Public API for plugins: the component contracts (:mod:`modlearn.interfaces`), the hook markers,
the registry, the config helpers and the contract test kit (:mod:`modlearn.testing`).
"""

from importlib.metadata import PackageNotFoundError, version

from modlearn.hookspecs import hookimpl
from modlearn.interfaces import (
    Component,
    ComponentConfig,
    Environment,
    Gate,
    GateDecision,
    GateInput,
    Outcome,
    Planner,
    PlanningModel,
    Predictor,
    Score,
    StrictModel,
    Transition,
    transition_batch,
)
from modlearn.plugins import get_plugins, get_registry
from modlearn.registry import Registry, RegistryError

try:
    __version__ = version("modlearn")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.0.0"

#: Modules a plugin may import from; everything else in ``modlearn`` is internal.
PUBLIC_MODULES = (
    "modlearn",
    "modlearn.interfaces",
    "modlearn.hookspecs",
    "modlearn.registry",
    "modlearn.config",
    "modlearn.testing",
    "modlearn.hardware",
    "modlearn.io",
)

__all__ = [
    "__version__",
    "hookimpl",
    "Component",
    "ComponentConfig",
    "Environment",
    "Gate",
    "GateDecision",
    "GateInput",
    "Outcome",
    "Planner",
    "PlanningModel",
    "Predictor",
    "Score",
    "StrictModel",
    "Transition",
    "transition_batch",
    "Registry",
    "RegistryError",
    "get_plugins",
    "get_registry",
    "PUBLIC_MODULES",
]
