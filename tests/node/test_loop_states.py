"""The fixed-rate loop on a virtual clock, and the flight-state rules."""

from __future__ import annotations

import asyncio
from itertools import pairwise

import pytest

from companion.node.clock import VirtualClock
from companion.node.loop import FixedRateLoop
from companion.node.states import FlightState, accept, stagger_altitude_m, status_mode


def test_loop_ticks_on_the_grid_and_passes_dt() -> None:
    clock = VirtualClock()
    loop = FixedRateLoop(clock, 10.0)
    seen: list[tuple[float, float]] = []

    async def main() -> None:
        await loop.run(lambda now, dt: seen.append((now, dt)), asyncio.Event(), max_ticks=20)

    asyncio.run(main())
    assert len(seen) == 20
    assert [round(t, 9) for t, _ in seen] == [round(0.1 * (k + 1), 9) for k in range(20)]
    assert all(dt == pytest.approx(0.1) for _, dt in seen)
    assert loop.stats.overruns == 0
    assert loop.stats.rate_hz() == pytest.approx(10.0)


def test_an_overrun_skips_grid_points_instead_of_bursting() -> None:
    clock = VirtualClock()
    loop = FixedRateLoop(clock, 10.0)
    times: list[float] = []

    def tick(now: float, dt: float) -> None:
        times.append(now)
        if len(times) == 3:
            clock.advance(0.35)  # this tick took 350 ms

    asyncio.run(loop.run(tick, asyncio.Event(), max_ticks=6))
    gaps = [b - a for a, b in pairwise(times)]
    assert loop.stats.overruns == 3
    assert min(gaps) == pytest.approx(0.1)  # never two ticks back to back after the overrun
    assert times[3] == pytest.approx(0.7)


def test_loop_stops_on_event() -> None:
    clock = VirtualClock()
    loop = FixedRateLoop(clock, 50.0)
    stop = asyncio.Event()

    def tick(now: float, dt: float) -> None:
        if loop.stats.ticks >= 4:
            stop.set()

    asyncio.run(loop.run(tick, stop, max_ticks=1000))
    assert loop.stats.ticks == 5


def test_command_rules() -> None:
    assert accept(FlightState.CONNECTING, "start", False)[0] is False
    assert accept(FlightState.READY, "start", False) == (True, "starting")
    assert accept(FlightState.READY, "start", True)[0] is False
    assert accept(FlightState.COVERING, "start", False) == (True, "already covering")
    assert accept(FlightState.TAKEN_OVER, "start", False)[0] is True  # the operator's explicit start
    assert accept(FlightState.COVERING, "hold", True)[0] is True  # hold always wins
    assert accept(FlightState.COVERING, "land", False)[0] is True
    assert accept(FlightState.COVERING, "selfdestruct", False)[0] is False
    assert status_mode(FlightState.COVERING, False) == "coverage"
    assert status_mode(FlightState.COVERING, True) == "paused"
    assert status_mode(FlightState.READY, False) == "idle"


def test_stagger_altitudes_differ_per_rank() -> None:
    alts = [stagger_altitude_m(20.0, 5.0, r) for r in range(4)]
    assert alts == [20.0, 25.0, 30.0, 35.0]
