"""The tick-rate governor: an overloaded companion ticks slower instead of late.

A control loop that cannot keep its rate (a Raspberry-Pi-class board busy with video, or 64 simulated
drones on two cores) overruns: ticks come late and ragged, and on a saturated machine every thread of
the process, the setpoint streamer's included, waits for a CPU, so the setpoint stream gets holes. The
``RateGovernor`` watches the loop's own late ticks and steps its rate down through whole fractions of the
nominal rate (10 Hz → 5 → 3.33 → 2.5 → 2 Hz ...; each still a whole number of 10 Hz telemetry periods, so
the phase lock keeps working), never below ``min_rate_hz``, and back up once the ticks have had room for
a while. The ticks then come on time at the lower rate, the machine gets its slack back, and the streamer
fills the gaps between ticks at its own rate.

* **Down**: when ``DOWN_WINDOWS`` windows of ``WINDOW_TICKS`` ticks in a row were each late: at least
  ``LATE_SHARE`` of its ticks started half a period or more after their grid point (the process waited
  that long for a CPU) or ended after the next one (an overrun); or the loop's thread spent
  ``WAIT_SHARE_LATE`` or more of the window's time waiting for a CPU; or the machine's CPUs were
  ``BUSY_LATE`` or more busy and the thread waited ``WAIT_SHARE_BUSY`` or more (``cpu_load``:
  ``companion.node.cpu_load``). A burst (a machine-wide stall of a second or two, a busy take-off) fills
  one window, not two; a saturated machine fills every one. The machine's load is what keeps a slowed loop
  slow on a saturated machine: there its ticks come nearly on time, yet the machine stays saturated and
  its setpoint stream gets holes.
* **Down at once**: when the setpoint stream had a gap over ``SETPOINT_GAP_LATE_S`` (0.3 s: the stream's
  limit is 0.5 s) and the loop has run ``WINDOW_TICKS // 2`` ticks at its rate. The streamer thread fills
  in at 7 Hz, so such a gap means the whole process went without a CPU that long: the machine is
  saturated, even if the ticks themselves still look nearly on time.
* **Up**: after ``hold_s`` at a rate without any late tick in the last ``WINDOW_TICKS`` ticks, with every
  one of those ticks finished within ``UP_HEADROOM`` of the faster rate's period, the thread's wait share
  in that window at most ``WAIT_SHARE_UP`` and the machine's CPUs less than ``BUSY_UP`` busy.
* **Back-off**: a step down before a single window at the faster rate went without late ticks (the
  faster rate did not hold) doubles ``hold_s``, up to ``MAX_HOLD_S``: a swarm whose companions all probe
  the faster rate does not fall back into saturation every ``UP_HOLD_S``.

Pure and clock-free: the loop passes its own clock's times (seconds).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from companion.node.cpu_load import CpuLoad

#: ticks looked at for either decision
WINDOW_TICKS = 20
#: a window is late when at least this share of its ticks were (3 of 20) ...
LATE_SHARE = 0.15
#: ... and the rate steps down after this many late windows in a row
DOWN_WINDOWS = 2
#: ... or when the loop's thread waited for a CPU this share of the window's time, ...
WAIT_SHARE_LATE = 0.5
#: ... or this share while the machine's CPUs were this busy. Measured in a ``ptzcov sim`` on 2 cores
#: (docs/benchmarks.md, step 9): 32 drones at 10 Hz, thread 0.06–0.39 (median 0.25), CPUs ≈ 0.70–0.73
#: busy; 64 drones at 3.33–5 Hz, thread 0.08–0.55, CPUs ≈ 0.96–0.98; 64 drones at 2 Hz, CPUs ≈ 0.76
WAIT_SHARE_BUSY = 0.1
BUSY_LATE = 0.9
#: step up only if the thread waited at most this share of the last window's time ...
WAIT_SHARE_UP = 0.25
#: ... and the CPUs were less busy than this
BUSY_UP = 0.8
#: a setpoint gap over this (vehicle s) steps the rate down at once
SETPOINT_GAP_LATE_S = 0.3
#: step up only if every tick of the window took at most this fraction of the faster rate's period
UP_HEADROOM = 0.5
#: the first wait at a rate before trying the faster one (s; short, so that a burst that did slow the loop
#: costs little) ...
UP_HOLD_S = 5.0
#: ... doubled each time the faster rate did not hold, up to this (s)
MAX_HOLD_S = 320.0


@dataclass(frozen=True)
class RateChange:
    """A governed rate change: from and to (Hz), and why (``"late"``, ``"cpu wait"``, ``"setpoint gap"`` or
    ``"headroom"``)."""

    from_hz: float
    to_hz: float
    reason: str


class RateGovernor:
    """Chooses the loop's rate: ``nominal_hz / divisor`` for divisor 1, 2, 3, ... down to ``min_hz``."""

    def __init__(self, nominal_hz: float, min_hz: float) -> None:
        if not 0 < min_hz <= nominal_hz:
            raise ValueError(f"min_hz must be in (0, nominal_hz = {nominal_hz}], not {min_hz}")
        self.nominal_hz = nominal_hz
        #: the largest divisor allowed: nominal / max_divisor >= min_hz
        self.max_divisor = max(1, int(nominal_hz / min_hz + 1e-9))
        self.divisor = 1
        self.hold_s = UP_HOLD_S
        self._on_time = 0  # ticks in a row that were not late
        self._window_ticks = 0
        self._window_late = 0
        self._late_windows = 0
        self._busy_s: deque[float] = deque(maxlen=WINDOW_TICKS)
        self._changed_s: float | None = None
        self._probing = False  # stepped up, and no window at this rate has been free of late ticks yet
        self._ticks_at_rate = 0
        self._window_mark: tuple[float, CpuLoad | None] | None = None  # (time, CPU load) the window began at
        #: the share of the last window's time the loop's thread waited for a CPU (None: not measured) ...
        self.wait_share: float | None = None
        #: ... and the share of the machine's CPU time that was busy
        self.machine_busy: float | None = None

    @property
    def rate_hz(self) -> float:
        return self.nominal_hz / self.divisor

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def needs_cpu_load(self) -> bool:
        """The next ``observe`` opens or closes a window, the only ticks whose CPU counters are used: the
        loop reads them then, not at every tick."""
        return self._window_mark is None or self._window_ticks == WINDOW_TICKS - 1

    def observe(self, now_s: float, busy_s: float, late: bool, setpoint_gap_s: float = 0.0,
                cpu_load: CpuLoad | None = None) -> RateChange | None:
        """Book one tick that started at ``now_s`` and took ``busy_s`` (s), whether it was late, the largest
        setpoint gap since the previous tick (vehicle s) and the CPU counters now (running totals, the
        thread's wait in the same clock's s; None if not measured, or not needed: ``needs_cpu_load``).
        Returns the change when the rate changes (the loop then runs at ``rate_hz``)."""
        if self._changed_s is None:
            self._changed_s = now_s
        if self._window_mark is None:
            self._window_mark = (now_s, cpu_load)
        if (setpoint_gap_s > SETPOINT_GAP_LATE_S and self.divisor < self.max_divisor
                and self._ticks_at_rate >= WINDOW_TICKS // 2):
            return self._slow_down(now_s, "setpoint gap")
        self._ticks_at_rate += 1
        self._on_time = 0 if late else self._on_time + 1
        self._busy_s.append(busy_s)
        self._window_ticks += 1
        self._window_late += int(late)
        if self._window_ticks == WINDOW_TICKS:
            self._close_window(now_s, cpu_load)
            ticks_late = self._window_late >= LATE_SHARE * WINDOW_TICKS - 1e-9
            late_window = ticks_late or self._starved()
            self._late_windows = self._late_windows + 1 if late_window else 0
            self._probing = self._probing and late_window
            self._window_ticks = self._window_late = 0
            if self._late_windows >= DOWN_WINDOWS and self.divisor < self.max_divisor:
                return self._slow_down(now_s, "late" if ticks_late else "cpu wait")
        if (self.divisor > 1 and self._on_time >= WINDOW_TICKS and now_s - self._changed_s >= self.hold_s
                and max(self._busy_s) <= UP_HEADROOM * (self.divisor - 1) / self.nominal_hz
                and (self.wait_share is None or self.wait_share <= WAIT_SHARE_UP)
                and (self.machine_busy is None or self.machine_busy < BUSY_UP)):
            change = self._change(now_s, self.divisor - 1, "headroom")
            self._probing = True
            return change
        return None

    def _close_window(self, now_s: float, load: CpuLoad | None) -> None:
        """The share of the window just ended that the thread waited for a CPU, and the share of the machine's
        CPU time that was busy; the next window starts now."""
        assert self._window_mark is not None
        start_s, start = self._window_mark
        self._window_mark = (now_s, load)
        if load is None or start is None:
            self.wait_share = self.machine_busy = None
            return
        self.wait_share = load.wait_share_since(start, now_s - start_s)
        self.machine_busy = load.busy_share_since(start)

    def _starved(self) -> bool:
        """The last window's thread was short of CPU: by itself, or while the machine was saturated."""
        if self.wait_share is None:
            return False
        return self.wait_share >= WAIT_SHARE_LATE or (
            self.machine_busy is not None and self.machine_busy >= BUSY_LATE and self.wait_share >= WAIT_SHARE_BUSY)

    def _slow_down(self, now_s: float, reason: str) -> RateChange:
        if self._probing:  # stepped up, and the faster rate did not hold: wait longer before the next try
            self.hold_s = min(MAX_HOLD_S, 2.0 * self.hold_s)
        return self._change(now_s, self.divisor + 1, reason)

    def _change(self, now_s: float, divisor: int, reason: str) -> RateChange:
        before = self.rate_hz
        self.divisor = divisor
        self._changed_s = now_s
        self._on_time = 0
        self._busy_s.clear()
        self._window_ticks = self._window_late = self._late_windows = self._ticks_at_rate = 0
        self._window_mark = None
        self._probing = False
        return RateChange(before, self.rate_hz, reason)
