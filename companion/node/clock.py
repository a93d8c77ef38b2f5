"""Clocks for the companion: the real monotonic clock scaled by ``--speed K``, and a virtual one for tests.

Every duration the application reasons about (tick period, staleness, stagger waits) is in *simulated*
seconds: ``now()`` is ``K × time.monotonic()``, and ``sleep(s)`` waits ``s / K`` real seconds. With K = 1
this is the drone's real clock.
"""

from __future__ import annotations

import asyncio
import time
from typing import Protocol


class Clock(Protocol):
    """A source of (simulated) seconds that an asyncio task can sleep on."""

    scale: float

    def now(self) -> float:
        """Seconds (simulated) on a monotonic clock."""
        ...

    async def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of this clock's time."""
        ...


class ScaledClock:
    """``time.monotonic()`` × ``scale``: the real clock, or one running K times faster (``--speed K``)."""

    def __init__(self, scale: float = 1.0) -> None:
        if not scale > 0:
            raise ValueError("clock scale must be positive")
        self.scale = scale

    def now(self) -> float:
        return time.monotonic() * self.scale

    def to_real(self, seconds: float) -> float:
        """Real seconds for ``seconds`` of this clock."""
        return seconds / self.scale

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(max(0.0, seconds) / self.scale)


class VirtualClock:
    """A clock that only moves when a sleeper asks it to: ``sleep`` advances time at once (tests)."""

    def __init__(self, start_s: float = 0.0) -> None:
        self.scale = 1.0
        self.t = start_s

    def now(self) -> float:
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += seconds

    async def sleep(self, seconds: float) -> None:
        self.t += max(0.0, seconds)
        await asyncio.sleep(0)
