"""How long the loop's thread, and the machine, waited for a CPU: Linux's run-queue and pressure counters.

A thread that is runnable but not running (every core busy with others) waits in the run queue; the kernel
adds that time up per thread (``/proc/thread-self/schedstat``, second field, ns; kernels with
``CONFIG_SCHED_INFO``). Pressure stall information (``/proc/pressure/cpu``, "some" total, µs; kernels with
``CONFIG_PSI``, which mainstream distributions and Raspberry Pi OS enable) adds up the time at least one task
of the machine waited. The tick-rate governor uses both to tell a saturated machine from a busy one: a late
tick says the loop missed its time; these say how much of the time the thread, and anything at all on the
machine, could not run (docs/benchmarks.md, step 9).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

SCHEDSTAT = "/proc/thread-self/schedstat"
PRESSURE = "/proc/pressure/cpu"


@dataclass(frozen=True)
class CpuWait:
    """Running totals (s of the caller's clock) of the time the loop's thread waited for a CPU and of the
    time some task of the machine did; None where the kernel does not say."""

    thread_s: float | None
    machine_s: float | None


def _schedstat_wait_s(text: bytes) -> float:
    return int(text.split()[1]) * 1e-9


def _pressure_some_s(text: bytes) -> float:
    some = text.split(b"\n", 1)[0]
    return int(some.rsplit(b"total=", 1)[1]) * 1e-6


class _Counter:
    """One kernel counter file, opened on the first read and kept open (a ``pread`` costs ≈ 1–2 µs); once
    unreadable, None for good (not retried at every tick)."""

    def __init__(self, path: str, parse: Callable[[bytes], float]) -> None:
        self._path = path
        self._parse = parse
        self._fd: int | None = None
        self._unavailable = False

    def read(self) -> float | None:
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


class CpuWaitMeter:
    """``meter()`` → ``CpuWait`` so far, in wall seconds times ``scale`` (the companion's time scale: wall
    seconds → its clock's). The thread counter measures the thread that calls first (``thread-self`` is
    resolved when the file is opened): call it from the loop's thread only."""

    def __init__(self, scale: float = 1.0, thread_path: str = SCHEDSTAT, machine_path: str = PRESSURE) -> None:
        self.scale = scale
        self._thread = _Counter(thread_path, _schedstat_wait_s)
        self._machine = _Counter(machine_path, _pressure_some_s)

    def __call__(self) -> CpuWait:
        thread_s, machine_s = self._thread.read(), self._machine.read()
        return CpuWait(None if thread_s is None else thread_s * self.scale,
                       None if machine_s is None else machine_s * self.scale)

    def close(self) -> None:
        self._thread.close()
        self._machine.close()
