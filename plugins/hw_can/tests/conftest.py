"""Shared fixtures of the hw_can tests: a unique virtual channel per test, and a check that
every thread a test started has been joined when it ends."""

from __future__ import annotations

import itertools
import threading
import time

import pytest

_ids = itertools.count()


@pytest.fixture
def channel() -> str:
    return f"hwcan-test-{next(_ids)}"


@pytest.fixture(autouse=True)
def no_thread_left():
    before = threading.active_count()
    yield
    deadline = time.monotonic() + 2.0
    while threading.active_count() > before and time.monotonic() < deadline:
        time.sleep(0.01)
    assert threading.active_count() == before, [t.name for t in threading.enumerate()]
