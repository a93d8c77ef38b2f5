"""The fixed-rate loop phase-locked to its input (``FixedRateLoop.run(phase=...)``), on a virtual clock: the
ticks settle ``PHASE_LEAD`` of a period after the telemetry arrives, never move the grid by more than
``PHASE_STEP`` per tick, and leave the grid alone when there is nothing recent to lock to."""

from __future__ import annotations

import asyncio
import bisect
import random
from collections.abc import Callable
from itertools import pairwise

import pytest

from companion.node.clock import VirtualClock
from companion.node.loop import PHASE_LEAD, PHASE_STEP, FixedRateLoop

PERIOD_S = 0.1


def _run(arrivals: list[float], ticks: int) -> tuple[list[float], list[float | None], FixedRateLoop]:
    """Tick times, and for each tick the arrival it read (the newest one not after the tick), at 10 Hz."""
    clock = VirtualClock()
    loop = FixedRateLoop(clock, 1.0 / PERIOD_S)
    times: list[float] = []
    used: list[float | None] = []

    def tick(now: float, dt: float) -> None:
        k = bisect.bisect_right(arrivals, now)
        used.append(arrivals[k - 1] if k else None)
        times.append(now)

    phase: Callable[[], float | None] = lambda: used[-1] if used else None  # noqa: E731
    asyncio.run(loop.run(tick, asyncio.Event(), max_ticks=ticks, phase=phase))
    return times, used, loop


def _ages(times: list[float], used: list[float | None]) -> list[float]:
    return [t - a for t, a in zip(times, used, strict=True) if a is not None]


@pytest.mark.parametrize("offset_s", [0.003, 0.037, 0.071, 0.0995])
def test_ticks_settle_just_after_the_telemetry_whatever_its_phase(offset_s: float) -> None:
    arrivals = [offset_s + PERIOD_S * k for k in range(200)]
    times, used, loop = _run(arrivals, 120)
    ages = _ages(times, used)[40:]  # after the pull-in (≤ 5 ticks at the step limit, then geometric)
    assert all(ages[k] == pytest.approx(PHASE_LEAD * PERIOD_S, abs=1e-4) for k in range(len(ages))), ages[:5]
    assert loop.stats.phase_error_s == pytest.approx(0.0, abs=1e-4)
    # it still ticks at the nominal rate, and no interval is stretched or squeezed beyond the step limit
    assert all((1 - PHASE_STEP) * PERIOD_S - 1e-9 <= b - a <= (1 + PHASE_STEP) * PERIOD_S + 1e-9
               for a, b in pairwise(times))
    assert (len(times) - 1) / (times[-1] - times[0]) == pytest.approx(10.0, rel=0.02)


def test_without_telemetry_the_grid_runs_free() -> None:
    times, _, loop = _run([], 30)
    assert times == pytest.approx([PERIOD_S * (k + 1) for k in range(30)])
    assert loop.stats.phase_error_s is None


def test_stale_telemetry_does_not_move_the_grid() -> None:
    """Positions stopped at 1 s: from two periods later on the grid keeps its last phase exactly."""
    arrivals = [0.05 + PERIOD_S * k for k in range(10)]
    times, _, loop = _run(arrivals, 60)
    late = [t for t in times if t > arrivals[-1] + 2 * PERIOD_S]
    assert len(late) > 30
    assert all(b - a == pytest.approx(PERIOD_S) for a, b in pairwise(late))
    assert loop.stats.phase_error_s is None


def test_jittered_telemetry_is_never_missed_once_locked() -> None:
    """Arrivals ±3 ms around a 10 Hz grid: each tick reads the position of its own period, 10 ms ± jitter
    after it arrived; one late packet does not drag the grid (the low gain)."""
    rng = random.Random(7)
    arrivals = sorted(0.042 + PERIOD_S * k + rng.uniform(-0.003, 0.003) for k in range(300))
    times, used, _ = _run(arrivals, 250)
    ages = _ages(times, used)[40:]
    assert all(0.004 < a < 0.017 for a in ages), (min(ages), max(ages))


@pytest.mark.parametrize("telemetry_hz", [20.0, 5.0])
def test_telemetry_at_a_multiple_or_a_fraction_of_the_tick_rate(telemetry_hz: float) -> None:
    """At 20 Hz every tick is just after one of the two positions of its period; at 5 Hz every other
    tick is just after a position and the one between reads it a period old."""
    arrivals = [0.023 + k / telemetry_hz for k in range(int(20 * telemetry_hz))]
    times, used, _ = _run(arrivals, 120)
    ages = _ages(times, used)[40:]
    fresh = [a for a in ages if a < PERIOD_S / 2]
    assert all(a == pytest.approx(PHASE_LEAD * PERIOD_S, abs=1e-4) for a in fresh)
    assert len(fresh) == (len(ages) if telemetry_hz > 10 else pytest.approx(len(ages) / 2, abs=1))


@pytest.mark.parametrize("telemetry_hz", [7.0, 15.0])
def test_telemetry_at_a_rate_no_grid_fits_leaves_the_grid_free(telemetry_hz: float) -> None:
    """10 Hz telemetry for a 7 or 15 Hz loop (seen from a 10 Hz loop: 7 and 15 Hz telemetry) is at a
    different age at every tick: chasing it would only jitter the grid, so the grid stays exact."""
    arrivals = [0.013 + k / telemetry_hz for k in range(int(20 * telemetry_hz))]
    times, _, loop = _run(arrivals, 100)
    assert all(b - a == pytest.approx(PERIOD_S) for a, b in pairwise(times[5:]))
    assert loop.stats.phase_error_s is None
