"""A fixed-rate loop on a ``Clock``: ticks on a grid of the period, never bursts to catch up.

``FixedRateLoop(clock, rate_hz).run(tick, stop)`` calls ``tick(now, dt)`` at ``k × period`` for k = 1, 2, ...
(``dt`` is the time since the previous tick, so a late tick integrates the real interval). A tick that
ends after the next grid point counts as an *overrun*; the loop then skips the missed grid points instead
of running them back to back. ``stats`` gives the achieved rate and the overruns;
``recent_max_interval_s`` the longest recent interval (the companion's barrier plans over it).

With ``phase`` (a callable giving the clock time at which the input the tick just used arrived, e.g. the
kernel's stamp on the position datagram) the grid is *phase-locked* to that input: after each tick the next
grid point moves by a bounded step towards ``PHASE_LEAD`` of a period after the arrival, so a loop and a
telemetry stream at the same rate settle with the tick just after the position, not 0–100 ms after it,
without any extra wake-up. The grid moves by at most ``PHASE_STEP`` of a period per tick (intervals stay
within ±10 %), and not at all when the input is missing or older than two periods, or comes at a rate that
is neither a multiple nor a fraction of the loop's (the grid runs free).

With a ``governor`` (``companion.node.governor.RateGovernor``) the grid loop steps its rate down when its
ticks keep coming late (or ``setpoint_gap`` reports a hole in the setpoint stream, or ``cpu_load`` says its
thread waits for a CPU much of the time, or on a saturated machine) and back up when it has room
again; ``on_rate_change`` hears of each change.

With ``trigger`` (an ``asyncio.Event``, e.g. set when new position telemetry arrives) the loop ticks when
it is set instead of on a grid: never sooner than ``EARLIEST`` of a period after the previous tick, and at
``LATEST`` periods at the latest when nothing triggers (telemetry lost: the tick still runs, sees the stale
data and holds); a tick from that deadline counts as an overrun. ``arm(True)`` is called when the loop
starts waiting for the trigger and ``arm(False)`` when it stops, so whoever sets it need only watch in that
window (the companion reads its MAVLink socket then, not on every datagram). Ticking on arrival removes
the sampling delay between the autopilot's telemetry and the setpoint computed from it: with both at
10 Hz on unsynchronised grids the newest position was 0–100 ms old.
"""

from __future__ import annotations

import asyncio
import math
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from companion.node.clock import Clock
from companion.node.cpu_load import CpuLoad
from companion.node.governor import RateChange, RateGovernor


@dataclass
class LoopStats:
    """Ticks run, grid points missed (overruns), the largest interval between ticks (s) and the start time."""

    ticks: int = 0
    overruns: int = 0
    max_interval_s: float = 0.0
    started_s: float | None = None
    last_s: float | None = None
    #: phase lock: the last tick's offset from where it should be (s; + late), None while not locked
    phase_error_s: float | None = None

    def rate_hz(self) -> float:
        """Achieved tick rate over the run so far (0 before two ticks)."""
        if self.started_s is None or self.last_s is None or self.ticks < 2 or self.last_s <= self.started_s:
            return 0.0
        return (self.ticks - 1) / (self.last_s - self.started_s)


#: a triggered tick waits until this fraction of a period has passed since the previous one ...
EARLIEST = 0.75
#: ... and runs untriggered after this many periods
LATEST = 1.5
#: ``recent_max_interval_s`` looks back this many ticks (2 s at 10 Hz)
RECENT_TICKS = 20
#: phase lock: tick this fraction of a period after the input arrived (room for the input's jitter) ...
PHASE_LEAD = 0.1
#: ... closing this share of the offset per tick (low: one late wake-up barely moves the grid) ...
PHASE_GAIN = 0.3
#: ... by at most this fraction of a period per tick; and only while the input's arrivals seen at
#: successive ticks lie a whole number of periods apart, within this fraction of a period (telemetry at 10 Hz
#: fits a 5, 10 or 20 Hz loop, not a 7 or 15 Hz one, whose ticks would see it at a different age each time)
PHASE_STEP = 0.1
COMMENSURATE_TOLERANCE = 0.1
#: governor: a tick that starts this fraction of a period after its grid point is late (the process waited
#: for a CPU), as is one that ends after the next grid point (an overrun)
LATE_START = 0.5


class FixedRateLoop:
    """Runs ``tick(now_s, dt_s)`` at ``rate_hz`` of ``clock`` until ``stop`` is set (or ``max_ticks``)."""

    def __init__(self, clock: Clock, rate_hz: float, governor: RateGovernor | None = None,
                 on_rate_change: Callable[[RateChange], None] | None = None,
                 setpoint_gap: Callable[[], float] | None = None,
                 cpu_load: Callable[[], CpuLoad] | None = None) -> None:
        if not 0 < rate_hz <= 1000:
            raise ValueError("rate_hz must be in (0, 1000]")
        if governor is not None and governor.nominal_hz != rate_hz:
            raise ValueError("the governor's nominal rate must be the loop's")
        self.clock = clock
        self.period_s = 1.0 / rate_hz
        self.governor = governor
        self._on_rate_change = on_rate_change
        self._setpoint_gap = setpoint_gap  # the governor's: the largest setpoint gap since the last call
        self._cpu_load = cpu_load  # the governor's: this thread's CPU wait and the machine's CPU time so far
        self.stats = LoopStats()
        self._recent: deque[float] = deque(maxlen=RECENT_TICKS)
        self._arrival_s: float | None = None  # phase lock: the input the previous tick read
        self._commensurate = True

    async def run(
        self, tick: Callable[[float, float], Awaitable[None] | None], stop: asyncio.Event,
        max_ticks: int | None = None, trigger: asyncio.Event | None = None,
        arm: Callable[[bool], None] | None = None, phase: Callable[[], float | None] | None = None,
    ) -> None:
        if trigger is not None:
            await self._run_triggered(tick, stop, max_ticks, trigger, arm or (lambda on: None))
            return
        start = self.clock.now()
        next_t = start + self.period_s
        previous = start
        self.stats.started_s = None
        while not stop.is_set() and (max_ticks is None or self.stats.ticks < max_ticks):
            await self.clock.sleep(next_t - self.clock.now())
            if stop.is_set():
                break
            now = self.clock.now()
            woke_late = now - next_t > LATE_START * self.period_s
            dt = now - previous
            previous = now
            result = tick(now, dt)
            if result is not None:
                await result
            st = self._count(now, dt)
            next_t += self.period_s
            if phase is not None:
                next_t += self._phase_step(now, phase())
            after = self.clock.now()
            if self.governor is not None:
                gap = self._setpoint_gap() if self._setpoint_gap is not None else 0.0
                change = self.governor.observe(now, after - now, late=woke_late or after > next_t,
                                               setpoint_gap_s=gap,
                                               cpu_load=self._cpu_load() if self._cpu_load is not None
                                               and self.governor.needs_cpu_load else None)
                if change is not None:
                    self.period_s = self.governor.period_s
                    next_t = now + self.period_s
                    self._arrival_s, self._commensurate = None, True  # the phase lock starts afresh
                    if self._on_rate_change is not None:
                        self._on_rate_change(change)
            if after > next_t:  # overran: skip to the next grid point ahead instead of bursting
                missed = math.floor((after - next_t) / self.period_s) + 1
                st.overruns += missed
                next_t += missed * self.period_s

    async def _run_triggered(
        self, tick: Callable[[float, float], Awaitable[None] | None], stop: asyncio.Event,
        max_ticks: int | None, trigger: asyncio.Event, arm: Callable[[bool], None],
    ) -> None:
        previous = self.clock.now()
        self.stats.started_s = None
        while not stop.is_set() and (max_ticks is None or self.stats.ticks < max_ticks):
            early = previous + EARLIEST * self.period_s - self.clock.now()
            if early > 0:
                await self.clock.sleep(early)
            late = False
            if not trigger.is_set():
                arm(True)
                try:
                    late = not await self._wait(trigger, previous + LATEST * self.period_s - self.clock.now())
                finally:
                    arm(False)
            if stop.is_set():
                break
            trigger.clear()
            now = self.clock.now()
            dt = now - previous
            previous = now
            result = tick(now, dt)
            if result is not None:
                await result
            self._count(now, dt).overruns += int(late)

    def _phase_step(self, tick_s: float, arrived_s: float | None) -> float:
        """How far (s) to move the next grid point so that ticks come ``PHASE_LEAD`` after the input."""
        p = self.period_s
        age = None if arrived_s is None else tick_s - arrived_s
        if arrived_s is not None and self._arrival_s is not None and arrived_s > self._arrival_s:
            periods = (arrived_s - self._arrival_s) / p  # a whole number of periods if the rates fit together
            self._commensurate = abs(periods - round(periods)) <= COMMENSURATE_TOLERANCE
        self._arrival_s = arrived_s
        if age is None or not 0.0 <= age < 2.0 * p or not self._commensurate:
            self.stats.phase_error_s = None  # nothing recent to lock to, or a rate no grid fits: runs free
            return 0.0
        error = (age - PHASE_LEAD * p + 0.5 * p) % p - 0.5 * p  # the input comes every period: wrap
        self.stats.phase_error_s = error
        return max(-PHASE_STEP * p, min(PHASE_STEP * p, -PHASE_GAIN * error))

    def _count(self, now: float, dt: float) -> LoopStats:
        """Book one tick that started at ``now``, ``dt`` after the previous one."""
        st = self.stats
        st.ticks += 1
        st.started_s = now if st.started_s is None else st.started_s
        st.last_s = now
        if st.ticks > 1:
            st.max_interval_s = max(st.max_interval_s, dt)
            self._recent.append(dt)
        return st

    @property
    def rate_hz(self) -> float:
        """The rate the loop runs at now (Hz): the nominal one, or what its governor chose."""
        return 1.0 / self.period_s

    @property
    def recent_max_interval_s(self) -> float:
        """The longest of the last RECENT_TICKS intervals between ticks (clock s; 0 before two ticks): what
        the next interval may be on a loaded machine, where a command can stand longer than a period."""
        return max(self._recent, default=0.0)

    async def _wait(self, trigger: asyncio.Event, timeout_s: float) -> bool:
        """Until ``trigger`` is set (True) or ``timeout_s`` of the clock has passed (False)."""
        if timeout_s <= 0:
            return trigger.is_set()
        waiter = asyncio.ensure_future(trigger.wait())
        sleeper = asyncio.ensure_future(self.clock.sleep(timeout_s))
        try:
            await asyncio.wait((waiter, sleeper), return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in (waiter, sleeper):
                task.cancel()
        return trigger.is_set()
