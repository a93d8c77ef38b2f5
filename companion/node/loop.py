"""A fixed-rate loop on a ``Clock``: ticks on a grid of the period, never bursts to catch up.

``FixedRateLoop(clock, rate_hz).run(tick, stop)`` calls ``tick(now, dt)`` at ``k × period`` for k = 1, 2, ...
(``dt`` is the time since the previous tick, so a late tick integrates the real interval). A tick that
ends after the next grid point counts as an *overrun*; the loop then skips the missed grid points instead
of running them back to back. ``stats`` gives the achieved rate and the overruns.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from companion.node.clock import Clock


@dataclass
class LoopStats:
    """Ticks run, grid points missed (overruns), the largest interval between ticks (s) and the start time."""

    ticks: int = 0
    overruns: int = 0
    max_interval_s: float = 0.0
    started_s: float | None = None
    last_s: float | None = None

    def rate_hz(self) -> float:
        """Achieved tick rate over the run so far (0 before two ticks)."""
        if self.started_s is None or self.last_s is None or self.ticks < 2 or self.last_s <= self.started_s:
            return 0.0
        return (self.ticks - 1) / (self.last_s - self.started_s)


class FixedRateLoop:
    """Runs ``tick(now_s, dt_s)`` at ``rate_hz`` of ``clock`` until ``stop`` is set (or ``max_ticks``)."""

    def __init__(self, clock: Clock, rate_hz: float) -> None:
        if not 0 < rate_hz <= 1000:
            raise ValueError("rate_hz must be in (0, 1000]")
        self.clock = clock
        self.period_s = 1.0 / rate_hz
        self.stats = LoopStats()

    async def run(
        self, tick: Callable[[float, float], Awaitable[None] | None], stop: asyncio.Event,
        max_ticks: int | None = None,
    ) -> None:
        start = self.clock.now()
        next_t = start + self.period_s
        previous = start
        self.stats.started_s = None
        while not stop.is_set() and (max_ticks is None or self.stats.ticks < max_ticks):
            await self.clock.sleep(next_t - self.clock.now())
            if stop.is_set():
                break
            now = self.clock.now()
            dt = now - previous
            previous = now
            result = tick(now, dt)
            if result is not None:
                await result
            st = self.stats
            st.ticks += 1
            st.started_s = now if st.started_s is None else st.started_s
            st.last_s = now
            if st.ticks > 1:
                st.max_interval_s = max(st.max_interval_s, dt)
            next_t += self.period_s
            after = self.clock.now()
            if after > next_t:  # overran: skip to the next grid point ahead instead of bursting
                missed = math.floor((after - next_t) / self.period_s) + 1
                st.overruns += missed
                next_t += missed * self.period_s
