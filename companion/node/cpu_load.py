"""How short of CPU the loop's thread and the machine are: Linux's run-queue and CPU-time counters.

A thread that is runnable but not running (every core busy with others) waits in the run queue; the kernel
adds that time up per thread (``/proc/thread-self/schedstat``, second field, ns; kernels with
``CONFIG_SCHED_INFO``, which mainstream distributions and Raspberry Pi OS enable). ``/proc/stat``'s first
line adds up, over every CPU, the time spent busy and idle. The tick-rate governor uses both to tell a
saturated machine from a busy one: a late tick says the loop missed its time; these say how much of the
time the thread could not run, and how much of the machine was in use (docs/benchmarks.md, step 9).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

SCHEDSTAT = "/proc/thread-self/schedstat"
PROC_STAT = "/proc/stat"


@dataclass(frozen=True)
class CpuLoad:
    """Running totals: the time the loop's thread waited for a CPU (s of the caller's clock), and the CPU time
    of the whole machine spent busy and in all (CPU-seconds summed over its CPUs; steal time, taken by a
    hypervisor, counts as busy); None where the kernel does not say."""

    thread_wait_s: float | None
    cpus_busy_s: float | None = None
    cpus_total_s: float | None = None

    def wait_share_since(self, start: CpuLoad, span_s: float) -> float | None:
        """The share of ``span_s`` (the caller's clock) the thread waited for a CPU since ``start``."""
        if self.thread_wait_s is None or start.thread_wait_s is None or span_s <= 0.0:
            return None
        return max(0.0, self.thread_wait_s - start.thread_wait_s) / span_s

    def busy_share_since(self, start: CpuLoad) -> float | None:
        """The share of the machine's CPU time since ``start`` that was busy."""
        if (self.cpus_busy_s is None or self.cpus_total_s is None or start.cpus_busy_s is None
                or start.cpus_total_s is None or self.cpus_total_s <= start.cpus_total_s):
            return None
        return (self.cpus_busy_s - start.cpus_busy_s) / (self.cpus_total_s - start.cpus_total_s)


#: the unit (s) of /proc/stat and /proc/<pid>/stat CPU times: USER_HZ
CLOCK_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 0.01


def _schedstat_wait_s(text: bytes) -> tuple[float, ...]:
    return (int(text.split()[1]) * 1e-9,)


def _cpu_times_s(text: bytes) -> tuple[float, ...]:
    """(busy, total) from the aggregate "cpu" line: user nice system idle iowait irq softirq steal ..."""
    fields = text.split(b"\n", 1)[0].split()
    if fields[0] != b"cpu":
        raise ValueError("no aggregate cpu line")
    user, nice, system, idle, iowait, irq, softirq, steal = (int(f) for f in fields[1:9])
    busy = user + nice + system + irq + softirq + steal
    return busy * CLOCK_TICK_S, (busy + idle + iowait) * CLOCK_TICK_S


class _Counter:
    """One kernel counter file, opened on the first read and kept open (a ``pread`` costs ≈ 2 µs); once
    unreadable, None for good (not retried at every tick)."""

    def __init__(self, path: str, parse: Callable[[bytes], tuple[float, ...]]) -> None:
        self._path = path
        self._parse = parse
        self._fd: int | None = None
        self._unavailable = False

    def read(self) -> tuple[float, ...] | None:
        if self._unavailable:
            return None
        try:
            if self._fd is None:
                self._fd = os.open(self._path, os.O_RDONLY)
            return self._parse(os.pread(self._fd, 256, 0))
        except (OSError, ValueError, IndexError):
            self.close()
            self._unavailable = True
            return None

    def close(self) -> None:
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)


class CpuLoadMeter:
    """``meter()`` → ``CpuLoad`` so far. The thread's wait is in wall seconds times ``scale`` (the
    companion's time scale: wall seconds → its clock's), and it is the wait of the thread that calls first
    (``thread-self`` is resolved when the file is opened): call it from the loop's thread only."""

    def __init__(self, scale: float = 1.0, thread_path: str = SCHEDSTAT, machine_path: str = PROC_STAT) -> None:
        self.scale = scale
        self._thread = _Counter(thread_path, _schedstat_wait_s)
        self._machine = _Counter(machine_path, _cpu_times_s)

    def __call__(self) -> CpuLoad:
        wait, cpus = self._thread.read(), self._machine.read()
        return CpuLoad(None if wait is None else wait[0] * self.scale,
                       None if cpus is None else cpus[0], None if cpus is None else cpus[1])

    def close(self) -> None:
        self._thread.close()
        self._machine.close()
