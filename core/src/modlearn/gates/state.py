"""A gate's checkpoint: its ``state_dict`` is checked field by field before anything is restored.

Each reader raises ``ValueError`` whose message starts with the dotted field (``where`` + key), so
that the learner can name it in agent.json.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def field(state: Any, key: str, where: str) -> Any:
    if not isinstance(state, dict):
        raise ValueError(f"{where.rstrip('.')}: expected a mapping, got {type(state).__name__}")
    if key not in state:
        raise ValueError(f"{where}{key}: missing")
    return state[key]


def numbers(state: Any, key: str, where: str, shape: tuple[int, ...], kind: str = "float") -> np.ndarray:
    """``state[key]`` as an array of ``shape`` of floats, non-negative ints or bools."""
    value = field(state, key, where)
    ok = {"float": (int, float), "int": (int,), "bool": (bool,)}[kind]
    try:
        arr = np.array(value, dtype=object)
        flat = arr.ravel().tolist() if arr.shape == shape or (isinstance(value, list) and not value and 0 in shape) else None
    except (ValueError, TypeError):
        flat = None
    if flat is None or any(not isinstance(x, ok) or (kind != "bool" and isinstance(x, bool)) for x in flat):
        raise ValueError(f"{where}{key}: expected {kind}s of shape {shape}, got {str(value)[:80]}")
    if kind == "int" and any(x < 0 for x in flat):
        raise ValueError(f"{where}{key}: a count is negative")
    return np.array(flat, dtype={"float": float, "int": np.int64, "bool": bool}[kind]).reshape(shape)


def index(state: Any, key: str, where: str, n: int, *, none: bool = False) -> int | None:
    value = field(state, key, where)
    if value is None and none:
        return None
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < max(n, 1):
        raise ValueError(f"{where}{key}: {value!r} is not a module index (the gate has {n} modules)")
    return value


def n_modules(state: Any, where: str) -> int:
    n = field(state, "n_modules", where)
    if not isinstance(n, int) or isinstance(n, bool) or n < 0:
        raise ValueError(f"{where}n_modules: {n!r} is not a module count")
    return n


def flag(state: Any, key: str, where: str) -> bool:
    value = field(state, key, where)
    if not isinstance(value, bool):
        raise ValueError(f"{where}{key}: {value!r} is not true or false")
    return value


