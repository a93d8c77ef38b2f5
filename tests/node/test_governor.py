"""The tick-rate governor (``companion.node.governor``): an overloaded loop steps its rate down through whole
fractions of the nominal rate, never below the floor, ignores a hiccup, comes back up only after a hold
with room to spare, and backs off when the faster rate does not hold; and ``FixedRateLoop`` runs at what
it chooses (virtual clock); the loop thread's wait for a CPU steps it down too, and holds it down."""

from __future__ import annotations

import asyncio
from itertools import pairwise
from pathlib import Path

import pytest

from companion.node.clock import VirtualClock
from companion.node.cpu_load import CpuLoad
from companion.node.governor import (
    BUSY_UP,
    DOWN_WINDOWS,
    LATE_SHARE,
    MAX_HOLD_S,
    SETPOINT_GAP_LATE_S,
    UP_HOLD_S,
    WAIT_SHARE_BUSY,
    WAIT_SHARE_LATE,
    WAIT_SHARE_UP,
    WINDOW_TICKS,
    RateChange,
    RateGovernor,
)
from companion.node.loop import FixedRateLoop


def _feed(gov: RateGovernor, t: float, ticks: int, *, overran: bool | list[bool], busy_s: float = 0.01,
          ) -> tuple[float, list[RateChange]]:
    """``ticks`` ticks at the governor's current period from ``t``; the changes it made."""
    changes = []
    for k in range(ticks):
        late = overran[k % len(overran)] if isinstance(overran, list) else overran
        change = gov.observe(t, busy_s, late=late)
        if change is not None:
            changes.append(change)
        t += gov.period_s
    return t, changes


def _until_change(gov: RateGovernor, t: float, *, overran: bool, limit_ticks: int = 100_000,
                  ) -> tuple[float, RateChange | None]:
    """Ticks (each ``overran`` or not) until the governor changes the rate, at most ``limit_ticks``."""
    for _ in range(limit_ticks):
        change = gov.observe(t, 0.01, late=overran)
        t += gov.period_s
        if change is not None:
            return t, change
    return t, None


def test_sustained_overruns_step_the_rate_down_through_whole_fractions_to_the_floor() -> None:
    gov = RateGovernor(10.0, 2.0)
    _, changes = _feed(gov, 0.0, 10 * WINDOW_TICKS, overran=True)
    assert [round(c.to_hz, 3) for c in changes] == [5.0, 3.333, 2.5, 2.0]
    assert all(c.reason == "late" for c in changes)
    assert gov.rate_hz == 2.0  # and it stays at the floor however late the ticks are


def test_each_step_waits_for_late_windows_in_a_row_at_the_new_rate() -> None:
    gov = RateGovernor(10.0, 2.0)
    need = DOWN_WINDOWS * WINDOW_TICKS
    t, changes = _feed(gov, 0.0, need - 1, overran=True)
    assert changes == []
    t, changes = _feed(gov, t, 1, overran=True)
    assert len(changes) == 1 and gov.rate_hz == 5.0
    t, changes = _feed(gov, t, need - 1, overran=True)
    assert changes == []
    _, changes = _feed(gov, t, 1, overran=True)
    assert len(changes) == 1


def test_a_burst_that_fills_one_window_is_not_overload() -> None:
    """A second or two of stalls (every tick of one window late), then on time: the rate stays."""
    gov = RateGovernor(10.0, 2.0)
    t, changes = _feed(gov, 0.0, WINDOW_TICKS, overran=False)
    for _ in range(10):
        t, burst = _feed(gov, t, WINDOW_TICKS, overran=True)
        t, calm = _feed(gov, t, WINDOW_TICKS, overran=False)
        changes += burst + calm
    assert changes == [] and gov.rate_hz == 10.0


def test_a_hiccup_is_not_overload() -> None:
    late_now_and_then = [True] + [False] * (WINDOW_TICKS // 2 - 1)  # 2 in 20: below LATE_SHARE
    assert sum(late_now_and_then) / len(late_now_and_then) < LATE_SHARE
    gov = RateGovernor(10.0, 2.0)
    _, changes = _feed(gov, 0.0, 50 * WINDOW_TICKS, overran=late_now_and_then)
    assert changes == [] and gov.rate_hz == 10.0


def test_the_rate_comes_back_after_the_hold_when_the_ticks_have_room() -> None:
    gov = RateGovernor(10.0, 2.0)
    t, _ = _feed(gov, 0.0, 2 * DOWN_WINDOWS * WINDOW_TICKS, overran=True)
    assert gov.rate_hz == pytest.approx(10 / 3)
    slow = gov.rate_hz
    changed_at = t
    changes: list[RateChange] = []
    while not changes and t < changed_at + 10 * UP_HOLD_S:
        t, changes = _feed(gov, t, 1, overran=False)
    assert changes and changes[0].reason == "headroom" and changes[0].from_hz == pytest.approx(slow)
    assert UP_HOLD_S <= t - changed_at <= UP_HOLD_S + 2 * WINDOW_TICKS / slow
    # on, step by step, to the nominal rate
    t, _ = _feed(gov, t, int(20 * UP_HOLD_S * 10), overran=False)
    assert gov.rate_hz == 10.0


def test_no_step_up_while_the_ticks_would_not_fit_the_faster_period() -> None:
    gov = RateGovernor(10.0, 2.0)
    t, _ = _feed(gov, 0.0, DOWN_WINDOWS * WINDOW_TICKS, overran=True)
    assert gov.rate_hz == 5.0
    # on time at 5 Hz (0.2 s), but each tick takes 0.07 s: more than half the 10 Hz period
    _, changes = _feed(gov, t, int(5 * UP_HOLD_S * 5), overran=False, busy_s=0.07)
    assert changes == [] and gov.rate_hz == 5.0


def test_a_faster_rate_that_does_not_hold_doubles_the_hold_up_to_the_cap() -> None:
    gov = RateGovernor(10.0, 2.0)
    t, _ = _feed(gov, 0.0, DOWN_WINDOWS * WINDOW_TICKS, overran=True)
    assert gov.rate_hz == 5.0
    holds = []
    for _ in range(8):
        t, up = _until_change(gov, t, overran=False)
        assert up is not None and up.reason == "headroom" and gov.rate_hz == 10.0
        t, down = _until_change(gov, t, overran=True)  # saturated again at once
        assert down is not None and down.reason == "late" and gov.rate_hz == 5.0
        holds.append(gov.hold_s)
    assert holds[:4] == [2 * UP_HOLD_S, 4 * UP_HOLD_S, 8 * UP_HOLD_S, 16 * UP_HOLD_S]
    assert holds[-1] == MAX_HOLD_S
    # a faster rate that held for a window and only later met more load is not a failed probe
    t, up = _until_change(gov, t, overran=False)
    assert up is not None
    t, _ = _feed(gov, t, WINDOW_TICKS, overran=False)
    t, down = _until_change(gov, t, overran=True)
    assert down is not None and gov.hold_s == MAX_HOLD_S
    fresh = RateGovernor(10.0, 2.0)
    t, _ = _feed(fresh, 0.0, DOWN_WINDOWS * WINDOW_TICKS, overran=True)
    t, up = _until_change(fresh, t, overran=False)
    t, _ = _feed(fresh, t, WINDOW_TICKS, overran=False)
    t, down = _until_change(fresh, t, overran=True)
    assert up is not None and down is not None and fresh.hold_s == UP_HOLD_S


def test_a_hole_in_the_setpoint_stream_steps_down_at_once_but_not_twice_for_one_stall() -> None:
    gov = RateGovernor(10.0, 2.0)
    t, _ = _feed(gov, 0.0, WINDOW_TICKS // 2, overran=False)
    assert gov.observe(t, 0.01, late=False, setpoint_gap_s=SETPOINT_GAP_LATE_S - 0.05) is None  # within bounds
    change = gov.observe(t + 0.1, 0.01, late=False, setpoint_gap_s=SETPOINT_GAP_LATE_S + 0.1)
    assert change is not None and change.reason == "setpoint gap" and gov.rate_hz == 5.0
    # the same stall seen again by the next ticks: the new rate gets WINDOW_TICKS // 2 ticks first
    for k in range(WINDOW_TICKS // 2):
        assert gov.observe(t + 0.3 + 0.2 * k, 0.01, late=False, setpoint_gap_s=0.45) is None
    assert gov.observe(t + 3.0, 0.01, late=False, setpoint_gap_s=0.45) is not None
    assert gov.rate_hz == pytest.approx(10 / 3)


def test_the_loop_passes_the_setpoint_gap_to_the_governor() -> None:
    gaps = iter([0.0] * 15 + [0.4] + [0.0] * 100)
    seen: list[RateChange] = []
    loop = FixedRateLoop(VirtualClock(), 10.0, governor=RateGovernor(10.0, 2.0), on_rate_change=seen.append,
                         setpoint_gap=lambda: next(gaps))
    asyncio.run(loop.run(lambda now, dt: None, asyncio.Event(), max_ticks=40))
    assert [(c.from_hz, c.to_hz, c.reason) for c in seen] == [(10.0, 5.0, "setpoint gap")]
    assert loop.period_s == pytest.approx(0.2)


def test_the_floor_must_not_exceed_the_nominal_rate() -> None:
    with pytest.raises(ValueError, match="min_hz"):
        RateGovernor(5.0, 6.0)
    assert RateGovernor(10.0, 10.0).max_divisor == 1  # a floor at the nominal rate: never governed
    assert RateGovernor(7.0, 2.0).max_divisor == 3  # 7, 3.5, 2.33 Hz


def test_the_loop_runs_at_the_governed_rate_and_reports_each_change() -> None:
    """A tick that takes 0.15 s cannot keep 10 Hz (it overruns every time) but fits 5 Hz: the loop settles
    there, on time; once the tick is quick again the rate comes back after the hold."""
    clock = VirtualClock()
    gov = RateGovernor(10.0, 2.0)
    seen: list[RateChange] = []
    loop = FixedRateLoop(clock, 10.0, governor=gov, on_rate_change=seen.append)
    times: list[float] = []
    heavy_until_s = 30.0

    def tick(now: float, dt: float) -> None:
        times.append(now)
        if now < heavy_until_s:
            clock.advance(0.15)

    asyncio.run(loop.run(tick, asyncio.Event(), max_ticks=600))
    assert seen[0].from_hz == 10.0 and seen[0].to_hz == 5.0
    at_5hz = [b - a for a, b in pairwise(times) if 12.0 < a < heavy_until_s - 1]
    assert at_5hz and all(iv == pytest.approx(0.2) for iv in at_5hz)  # on time, no more overruns
    assert seen[-1].to_hz == 10.0 and seen[-1].reason == "headroom"
    tail = [b - a for a, b in pairwise(times[-50:])]
    assert all(iv == pytest.approx(0.1) for iv in tail)
    assert loop.period_s == pytest.approx(0.1)


def test_a_loop_that_wakes_late_is_slowed_too() -> None:
    """Ticks that never overrun but each start 60 ms after their grid point (the process waits for a CPU
    that long) are late as well: the loop goes to 5 Hz, where 60 ms is less than half a period."""

    class LateClock(VirtualClock):
        async def sleep(self, seconds: float) -> None:
            await super().sleep(max(0.0, seconds) + 0.06)

    clock = LateClock()
    seen: list[RateChange] = []
    loop = FixedRateLoop(clock, 10.0, governor=RateGovernor(10.0, 2.0), on_rate_change=seen.append)
    asyncio.run(loop.run(lambda now, dt: None, asyncio.Event(), max_ticks=60))
    assert [(c.from_hz, c.to_hz, c.reason) for c in seen] == [(10.0, 5.0, "late")]
    assert loop.stats.overruns == 0


def test_the_loop_rejects_a_governor_for_another_rate() -> None:
    with pytest.raises(ValueError, match="nominal"):
        FixedRateLoop(VirtualClock(), 10.0, governor=RateGovernor(5.0, 2.0))


def test_the_rate_is_governed_down_to_2_hz_unless_configured_otherwise() -> None:
    from companion.node.app import CompanionApp
    from companion.node.config import ConfigError, parse_config
    from tests.node.helpers import good_config

    cfg = parse_config(good_config(), "d.toml")
    assert cfg.adaptive_rate and cfg.min_rate_hz == 2.0
    gov = CompanionApp(cfg).loop_runner.governor
    assert gov is not None and gov.nominal_hz == cfg.gains.rate_hz and gov.max_divisor == int(cfg.gains.rate_hz / 2)
    off = good_config()
    off["control"] = {"adaptive_rate": False}
    assert CompanionApp(parse_config(off, "d.toml")).loop_runner.governor is None
    slow = good_config()
    slow["control"] = {"rate_hz": 1.5}
    assert parse_config(slow, "d.toml").min_rate_hz == 1.5  # the default floor is never above the rate
    for bad, field in (({"min_rate_hz": 20.0}, "min_rate_hz"), ({"min_rate_hz": 0.5}, "min_rate_hz"),
                       ({"adaptive_rate": "yes"}, "adaptive_rate")):
        table = good_config()
        table["control"] = bad
        with pytest.raises(ConfigError, match=field):
            parse_config(table, "d.toml")


def _feed_waiting(gov: RateGovernor, t: float, load: CpuLoad, ticks: int, share: float,
                  busy: float | None = None) -> tuple[float, CpuLoad, list[RateChange]]:
    """``ticks`` on-time ticks whose thread waited ``share`` of the time for a CPU while the machine's two
    CPUs were ``busy`` (``load`` running totals, as the kernel keeps them); the changes made."""
    changes = []
    for _ in range(ticks):
        change = gov.observe(t, 0.01, late=False, cpu_load=load)
        if change is not None:
            changes.append(change)
        p = gov.period_s
        wait = None if load.thread_wait_s is None else load.thread_wait_s + share * p
        if busy is None or load.cpus_busy_s is None or load.cpus_total_s is None:
            load = CpuLoad(wait, load.cpus_busy_s, load.cpus_total_s)
        else:
            load = CpuLoad(wait, load.cpus_busy_s + busy * 2 * p, load.cpus_total_s + 2 * p)
        t += p
    return t, load, changes


ZERO = CpuLoad(0.0, 0.0, 0.0)


def test_a_thread_that_mostly_waits_for_a_cpu_is_slowed_though_its_ticks_are_on_time() -> None:
    gov = RateGovernor(10.0, 2.0)
    _, _, changes = _feed_waiting(gov, 0.0, CpuLoad(0.0), 10 * DOWN_WINDOWS * WINDOW_TICKS,
                                  share=WAIT_SHARE_LATE + 0.05)
    assert [round(c.to_hz, 3) for c in changes] == [5.0, 3.333, 2.5, 2.0]
    assert all(c.reason == "cpu wait" for c in changes)
    assert gov.wait_share == pytest.approx(WAIT_SHARE_LATE + 0.05) and gov.machine_busy is None


def test_on_a_saturated_machine_a_thread_that_waits_is_slowed_though_its_ticks_are_on_time() -> None:
    """64 drones on 2 cores: at 3.33–5 Hz the ticks come nearly on time and a companion's thread waits as
    little as 0.08–0.45 of the time, but the CPUs are 96 % busy: down, window pair by pair, to the floor."""
    gov = RateGovernor(10.0, 2.0)
    _, _, changes = _feed_waiting(gov, 0.0, ZERO, 10 * DOWN_WINDOWS * WINDOW_TICKS, share=WAIT_SHARE_BUSY + 0.02,
                                  busy=0.96)
    assert [round(c.to_hz, 3) for c in changes] == [5.0, 3.333, 2.5, 2.0]
    assert all(c.reason == "cpu wait" for c in changes)
    assert gov.machine_busy == pytest.approx(0.96)


def test_a_busy_machine_that_leaves_the_thread_a_cpu_keeps_the_rate() -> None:
    """32 drones at 10 Hz on two cores: the thread waits up to 0.39 of the time while the CPUs are 0.73
    busy; a saturated machine whose thread hardly waits (a many-core board, another process busy); and a
    window of heavy waiting between calm ones (a burst): no change, ever."""
    for share, busy in ((0.39, 0.73), (WAIT_SHARE_BUSY - 0.05, 0.99)):
        gov = RateGovernor(10.0, 2.0)
        _, _, changes = _feed_waiting(gov, 0.0, ZERO, 50 * WINDOW_TICKS, share=share, busy=busy)
        assert changes == [] and gov.rate_hz == 10.0
    burst = RateGovernor(10.0, 2.0)
    t, load, changes = _feed_waiting(burst, 0.0, ZERO, WINDOW_TICKS, share=0.1, busy=0.5)
    for _ in range(5):
        t, load, heavy = _feed_waiting(burst, t, load, WINDOW_TICKS, share=0.9, busy=1.0)
        t, load, calm = _feed_waiting(burst, t, load, WINDOW_TICKS, share=0.1, busy=0.5)
        changes += heavy + calm
    assert changes == []


def test_no_step_up_while_the_thread_or_the_machine_is_still_short_of_cpu() -> None:
    """Slowed to 2 Hz, on time, with room in every tick: the rate comes back only once the thread's wait
    is down to WAIT_SHARE_UP and the CPUs are less than BUSY_UP busy."""
    gov = RateGovernor(10.0, 2.0)
    t, load, _ = _feed_waiting(gov, 0.0, ZERO, 10 * DOWN_WINDOWS * WINDOW_TICKS, share=0.8, busy=1.0)
    assert gov.rate_hz == 2.0
    t, load, changes = _feed_waiting(gov, t, load, int(10 * UP_HOLD_S * 2), share=WAIT_SHARE_UP + 0.05,
                                     busy=0.5)
    assert changes == [] and gov.rate_hz == 2.0
    t, load, changes = _feed_waiting(gov, t, load, int(10 * UP_HOLD_S * 2), share=0.05, busy=BUSY_UP + 0.02)
    assert changes == [] and gov.rate_hz == 2.0
    t, load, changes = _feed_waiting(gov, t, load, WINDOW_TICKS + 1, share=0.05, busy=BUSY_UP - 0.1)
    assert [c.reason for c in changes] == ["headroom"] and gov.rate_hz == 2.5


def test_without_a_wait_measure_the_governor_goes_by_late_ticks_alone() -> None:
    for load in (None, CpuLoad(None), CpuLoad(None, 0.0, 0.0)):
        gov = RateGovernor(10.0, 2.0)
        t = 0.0
        for _ in range(10 * WINDOW_TICKS):  # a saturated machine, but the thread's own wait is unknown
            assert gov.observe(t, 0.01, late=False, cpu_load=load) is None
            t += gov.period_s
            if load is not None and load.cpus_total_s is not None and load.cpus_busy_s is not None:
                load = CpuLoad(None, load.cpus_busy_s + 2 * gov.period_s, load.cpus_total_s + 2 * gov.period_s)
        assert gov.wait_share is None and gov.rate_hz == 10.0
        t, _ = _feed(gov, t, DOWN_WINDOWS * WINDOW_TICKS, overran=True)
        t, up = _until_change(gov, t, overran=False)
        assert up is not None and up.reason == "headroom"


def test_the_loop_passes_its_threads_cpu_wait_to_the_governor() -> None:
    clock = VirtualClock()
    reads: list[float] = []

    def cpu_load() -> CpuLoad:
        reads.append(clock.now())
        return CpuLoad(0.6 * clock.now())  # the thread waits 60 % of the time

    seen: list[RateChange] = []
    loop = FixedRateLoop(clock, 10.0, governor=RateGovernor(10.0, 2.0), on_rate_change=seen.append,
                         cpu_load=cpu_load)
    asyncio.run(loop.run(lambda now, dt: None, asyncio.Event(), max_ticks=DOWN_WINDOWS * WINDOW_TICKS + 5))
    assert [(c.from_hz, c.to_hz, c.reason) for c in seen] == [(10.0, 5.0, "cpu wait")]
    assert loop.stats.overruns == 0
    assert len(reads) == 4  # the counters are read where a window opens or closes, not at every tick


def test_the_cpu_load_meter_reads_the_kernels_counters(tmp_path: Path) -> None:
    """The thread's run-queue wait (schedstat, ns; scaled to the caller's clock) and the machine's busy
    and total CPU time (/proc/stat's aggregate line, USER_HZ ticks; steal counts as busy), read afresh
    from the open files; a kernel without one (no file, or a format the meter does not know) gives None
    for it, for good, and never an error."""
    import os

    from companion.node.cpu_load import PROC_STAT, SCHEDSTAT, CpuLoadMeter

    tick_s = 1.0 / os.sysconf("SC_CLK_TCK")
    sched, stat = tmp_path / "schedstat", tmp_path / "stat"
    sched.write_text("20577568 1500000000 7\n")
    # user nice system idle iowait irq softirq steal guest guest_nice
    stat.write_text("cpu  100 20 30 800 10 5 5 30 0 0\ncpu0 50 10 15 400 5 2 3 15 0 0\nintr 1 2 3\n")
    meter = CpuLoadMeter(scale=0.5, thread_path=str(sched), machine_path=str(stat))
    first = meter()
    assert first.thread_wait_s == pytest.approx(0.75)  # 1.5 s of wall time on a half-speed clock
    assert first.cpus_busy_s == pytest.approx(190 * tick_s) and first.cpus_total_s == pytest.approx(1000 * tick_s)
    sched.write_text("20577568 2500000000 9\n")
    assert meter().thread_wait_s == pytest.approx(1.25)
    meter.close()
    assert CpuLoadMeter(thread_path=str(tmp_path / "none"), machine_path=str(tmp_path / "none"))() == \
        CpuLoad(None, None, None)
    stat.write_text("garbage\n")
    broken = CpuLoadMeter(thread_path=str(sched), machine_path=str(stat))
    assert broken().cpus_busy_s is None
    stat.write_text("cpu  1 1 1 1 1 1 1 1 0 0\n")
    assert broken().cpus_total_s is None and broken().thread_wait_s == pytest.approx(2.5)
    broken.close()
    if os.path.exists(SCHEDSTAT) and os.path.exists(PROC_STAT):  # the real ones: running totals
        real = CpuLoadMeter()
        a = real()
        sum(range(200_000))
        b = real()
        real.close()
        for x, y in ((a.thread_wait_s, b.thread_wait_s), (a.cpus_busy_s, b.cpus_busy_s),
                     (a.cpus_total_s, b.cpus_total_s)):
            assert x is not None and y is not None and 0.0 <= x <= y
