"""CPU and memory of a process tree from /proc (Linux; no psutil needed)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True)
class ProcSample:
    pid: int
    role: str
    cpu_s: float  # user + system, this process only


def _stat(pid: int) -> tuple[int, float] | None:
    """(parent pid, cpu seconds) or None if the process is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()
    return int(fields[1]), (int(fields[11]) + int(fields[12])) * _TICK_S


def role_of(pid: int) -> str:
    """companion / sitl_mock / router / sim / other, from the command line."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return "gone"
    joined = b" ".join(argv)
    if b" companion --config" in joined:
        return "companion"
    if b"sitl_mock" in joined:
        return "sitl_mock"
    if b"mesh.router" in joined:
        return "router"
    if b" sim " in joined:
        return "sim"
    return "other"


def tree(root: int) -> list[ProcSample]:
    """The root and all its descendants with their CPU time so far."""
    parents: dict[int, list[int]] = {}
    cpu: dict[int, float] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        st = _stat(int(entry))
        if st is None:
            continue
        parents.setdefault(st[0], []).append(int(entry))
        cpu[int(entry)] = st[1]
    out: list[ProcSample] = []
    todo = [root]
    while todo:
        pid = todo.pop()
        if pid in cpu:
            out.append(ProcSample(pid, role_of(pid), cpu[pid]))
        todo.extend(parents.get(pid, []))
    return out


def memory_kb(pid: int) -> tuple[int, int]:
    """(RSS, PSS) in kB from smaps_rollup (0, 0 if gone)."""
    rss = pss = 0
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Rss:"):
                rss = int(line.split()[1])
            elif line.startswith("Pss:"):
                pss = int(line.split()[1])
    except OSError:
        pass
    return rss, pss


def load_average() -> float:
    return float(Path("/proc/loadavg").read_text().split()[0])
