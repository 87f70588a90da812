"""Shared fixtures of the hw_can tests: a unique virtual channel per test, and a check that
every thread a test started has been joined when it ends."""

from __future__ import annotations

import itertools

import pytest

_ids = itertools.count()


@pytest.fixture
def channel() -> str:
    return f"hwcan-test-{next(_ids)}"


@pytest.fixture(autouse=True)
def no_thread_left(modlearn_no_thread_left):
    """Every thread a test started must have been joined when it ends (modlearn's test kit)."""
