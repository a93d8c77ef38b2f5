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


def test_recent_max_interval_remembers_a_slow_tick_for_twenty_ticks_then_forgets_it() -> None:
    """What the companion's barrier plans over: one 0.4 s interval stays the recent worst for RECENT_TICKS
    ticks, so the commands right after a stall are planned for another one."""
    from companion.node.loop import RECENT_TICKS

    clock = VirtualClock()
    loop = FixedRateLoop(clock, 10.0)
    seen: list[float] = []

    def tick(now: float, dt: float) -> None:
        seen.append(loop.recent_max_interval_s)  # as the tick sees it: the intervals before this one
        if len(seen) == 3:
            clock.advance(0.35)  # a starved tick: the next one comes 0.4 s after this one

    asyncio.run(loop.run(tick, asyncio.Event(), max_ticks=4 + RECENT_TICKS + 2))
    assert seen[:2] == [0.0, 0.0] and seen[2:4] == pytest.approx([0.1, 0.1])  # booked after each tick
    assert seen[4:4 + RECENT_TICKS] == pytest.approx([0.4] * RECENT_TICKS)
    assert seen[4 + RECENT_TICKS:] == pytest.approx([0.1, 0.1])


def test_triggered_loop_ticks_on_the_trigger_but_never_faster_than_three_quarters_of_a_period() -> None:
    """Telemetry arriving during a tick (here: every tick sets the trigger) makes the next tick wait for
    EARLIEST of a period, not run back to back."""
    from companion.node.loop import EARLIEST

    clock = VirtualClock()
    loop = FixedRateLoop(clock, 10.0)
    trigger = asyncio.Event()
    times: list[float] = []

    def tick(now: float, dt: float) -> None:
        times.append(now)
        trigger.set()

    async def main() -> None:
        trigger.set()
        await loop.run(tick, asyncio.Event(), max_ticks=10, trigger=trigger)

    asyncio.run(main())
    gaps = [b - a for a, b in pairwise(times)]
    assert gaps == pytest.approx([EARLIEST * 0.1] * 9)
    assert loop.stats.overruns == 0


def test_triggered_loop_without_telemetry_still_ticks_and_counts_each_late_tick() -> None:
    """Telemetry lost: ticks go on at LATEST periods (the tick sees stale data and holds the vehicle)."""
    from companion.node.loop import LATEST

    clock = VirtualClock()
    loop = FixedRateLoop(clock, 10.0)
    times: list[float] = []
    asyncio.run(loop.run(lambda now, dt: times.append(now), asyncio.Event(), max_ticks=5, trigger=asyncio.Event()))
    assert times == pytest.approx([LATEST * 0.1 * (k + 1) for k in range(5)])
    assert loop.stats.overruns == 5


def test_triggered_loop_follows_a_trigger_from_elsewhere() -> None:
    """A trigger set by another task (the MAVLink readable callback) at 9 Hz, on a real clock: one tick per
    trigger, none of them late."""
    from companion.node.clock import ScaledClock

    loop = FixedRateLoop(ScaledClock(1.0), 10.0)
    trigger = asyncio.Event()
    stop = asyncio.Event()
    times: list[float] = []

    async def telemetry() -> None:
        for _ in range(7):
            await asyncio.sleep(1 / 9)
            trigger.set()
        await asyncio.sleep(0.05)
        stop.set()

    async def main() -> None:
        await asyncio.gather(loop.run(lambda now, dt: times.append(now), stop, trigger=trigger), telemetry())

    asyncio.run(main())
    assert len(times) == 7 and loop.stats.overruns == 0
    assert all(0.08 < b - a < 0.15 for a, b in pairwise(times))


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


def test_control_ended_by_the_autopilots_failsafe_is_its_own_state_left_only_by_start() -> None:
    failsafe = FlightState("autopilot_failsafe")
    assert status_mode(failsafe, False) == status_mode(failsafe, True) == "autopilot_failsafe"
    assert accept(failsafe, "start", False) == (True, "starting")  # the operator's explicit start
    assert accept(failsafe, "start", True)[0] is False
    assert accept(failsafe, "land", False)[0] is True and accept(failsafe, "hold", False)[0] is True


def test_stagger_altitudes_differ_per_rank() -> None:
    alts = [stagger_altitude_m(20.0, 5.0, r) for r in range(4)]
    assert alts == [20.0, 25.0, 30.0, 35.0]


def test_tick_on_telemetry_is_off_unless_configured() -> None:
    from companion.node.config import parse_config
    from tests.node.helpers import good_config

    assert not parse_config(good_config(), "d.toml").tick_on_telemetry
    on = good_config()
    on["control"] = {"tick_on_telemetry": True}
    assert parse_config(on, "d.toml").tick_on_telemetry


def test_the_grid_locks_to_telemetry_unless_configured_off() -> None:
    from companion.node.config import ConfigError, parse_config
    from tests.node.helpers import good_config

    assert parse_config(good_config(), "d.toml").lock_to_telemetry
    off = good_config()
    off["control"] = {"lock_to_telemetry": False}
    assert not parse_config(off, "d.toml").lock_to_telemetry
    bad = good_config()
    bad["control"] = {"lock_to_telemetry": "yes"}
    with pytest.raises(ConfigError, match="lock_to_telemetry"):
        parse_config(bad, "d.toml")
