"""Shared test helpers: run coroutines in simulated time (fast and deterministic)."""

from __future__ import annotations

import math
from collections.abc import Coroutine
from typing import Any

import pytest

from swarmctl import clock


@pytest.fixture
def run_sim():
    """Run a coroutine on the virtual-time loop at maximum speed (no real waiting)."""

    def runner(coro: Coroutine[Any, Any, Any]) -> Any:
        return clock.run(coro, math.inf)

    return runner
