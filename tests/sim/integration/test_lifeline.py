"""Children die with their parent (companion.sim.lifeline): a tied child runs its module as ``python -m``
would; a parent killed by SIGKILL leaves no child behind, the ``last`` ones stop after the others, a child
deaf to SIGTERM is ended by the backstop; and a real ``ptzcov sim`` killed by SIGKILL frees its ports for the
next run.

Every process a test starts is a ``ChildProcess`` stopped by the test by its pid; a descendant still alive
when a test ends (it failed) is killed by pid, after checking it is still the process the test saw (its
start time)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import time
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import pytest

from companion.sim.lifeline import GRACE_S, tie
from companion.sim.procs import free_port, free_udp_block
from tests.harness import FAST_CLIMB_PX4, ChildProcess, sitl_param_args, wait_until


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (children of each of its threads, recursively), from /proc."""
    out: list[int] = []
    todo = [pid]
    while todo and len(out) < 1000:
        p = todo.pop()
        for f in Path(f"/proc/{p}/task").glob("*/children"):
            with contextlib.suppress(OSError, ValueError):
                kids = [int(x) for x in f.read_text().split()]
                out += kids
                todo += kids
    return out


def running(pid: int) -> bool:
    """Alive and not a zombie (an orphan's zombie waits for whoever adopted it to reap it)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def start_time(pid: int) -> str | None:
    """The process's start time in clock ticks since boot (with the pid, it names one process)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def kill_ours(found: dict[int, str | None]) -> None:
    """SIGKILL, by pid, the processes this test found (pid -> start time) that still run (the same ones:
    a pid reused since has another start time)."""
    for pid, started_at in found.items():
        if started_at is not None and running(pid) and start_time(pid) == started_at:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)


def note(found: dict[int, str | None], pids: Iterable[int]) -> list[int]:
    """Remember ``pids`` (with their start times) for ``kill_ours``; returns them."""
    pids = list(pids)
    found.update((p, start_time(p)) for p in pids)
    return pids


@contextlib.contextmanager
def started(argv: Sequence[str], found: dict[int, str | None], name: str, log_path: Path,
            env: dict[str, str] | None = None, pass_fds: Sequence[int] = ()) -> Iterator[ChildProcess]:
    """A ``ChildProcess`` SIGKILLed by pid on the way out if it still runs (its descendants noted first);
    then whatever of ``found`` (its descendants, as the test found them) still runs is killed by pid."""
    child = ChildProcess(argv, name, log_path, env=env, pass_fds=pass_fds)
    try:
        yield child
    finally:
        if child.alive():
            note(found, descendants(child.pid))
        try:
            child.kill()
        finally:
            kill_ours(found)
            child.stop()


# a parent that starts tied children (companion.sim.procs.Child), prints READY and their pids, then waits
PARENT = """
import json, sys, time
from pathlib import Path
from companion.sim.procs import Child, python_argv
d = Path(sys.argv[1])
specs = json.loads(sys.argv[2])  # name -> (code, last)
kids = [Child(n, python_argv("-c", code, str(d)), d / f"{n}.log", last=last) for n, (code, last) in specs.items()]
time.sleep(0.5)
print("READY", json.dumps({k.name: k.pid for k in kids}), flush=True)
time.sleep(120)
"""

# on SIGTERM: note the time, take a second over the shutdown, note the time again, exit
SLOW = """
import signal, sys, time
from pathlib import Path
out = Path(sys.argv[1]) / "slow.txt"
def bye(*_):
    out.write_text(f"{time.time()}\\n")
    time.sleep(1.0)
    out.write_text(out.read_text() + f"{time.time()}\\n")
    sys.exit(0)
signal.signal(signal.SIGTERM, bye)
while True:
    time.sleep(0.1)
"""

LAST = """
import signal, sys, time
from pathlib import Path
def bye(*_):
    (Path(sys.argv[1]) / "last.txt").write_text(f"{time.time()}\\n")
    sys.exit(0)
signal.signal(signal.SIGTERM, bye)
while True:
    time.sleep(0.1)
"""

DEAF = """
import signal, time
signal.signal(signal.SIGTERM, signal.SIG_IGN)
while True:
    time.sleep(0.1)
"""


@contextlib.contextmanager
def parent_of(tmp_path: Path, specs: dict[str, tuple[str, bool]]) -> Iterator[tuple[ChildProcess, dict[str, int]]]:
    """A parent process with tied children (name -> (code, last)), and the children's pids."""
    found: dict[int, str | None] = {}
    argv = [sys.executable, "-c", PARENT, str(tmp_path), json.dumps(specs)]
    with started(argv, found, "parent", tmp_path / "parent.log") as parent:
        pids: dict[str, int] = json.loads(parent.wait_ready("READY", 30).removeprefix("READY"))
        note(found, pids.values())
        assert set(pids.values()) <= set(descendants(parent.pid))
        yield parent, pids


def test_a_tied_child_runs_the_module_as_python_m_would(tmp_path: Path) -> None:
    """Same pid, argv, exit status and ``__main__`` as ``python -m``; the lifeline's fds not passed on."""
    argv, fds = tie([sys.executable, "-m", "json.tool", "--sort-keys"])
    with started(argv, {}, "json.tool", tmp_path / "json.tool.log", pass_fds=fds) as p:
        assert p.proc.stdin is not None
        p.proc.stdin.write(b'{"b": 1, "a": 2}')
        p.proc.stdin.close()
        code = p.wait_exit(30)
        out = "\n".join(p.snapshot())
        assert code == 0, p.tail()
        assert json.loads(out) == {"a": 2, "b": 1} and out.index('"a"') < out.index('"b"')
    life = fds[0]
    code_c = ("import json, os, sys; print(json.dumps([os.getpid(), sys.argv[1:], __name__,"
              f" os.get_inheritable({life})])); sys.exit(7)")
    argv, fds = tie([sys.executable, "-c", code_c, "x", "y"])
    with started(argv, {}, "tied-c", tmp_path / "tied-c.log", pass_fds=fds) as p:
        code = p.wait_exit(30)
        assert json.loads("\n".join(p.snapshot())) == [p.pid, ["x", "y"], "__main__", False]
        assert code == 7


@pytest.mark.timeout(60)
def test_children_of_a_killed_parent_stop_by_themselves_the_last_after_the_others(tmp_path: Path) -> None:
    """SIGKILL the parent: each child gets SIGTERM from its watcher and runs its own shutdown (the slow one
    takes a second over it); the ``last`` one is told only once the slow one has finished."""
    with parent_of(tmp_path, {"slow": (SLOW, False), "last": (LAST, True)}) as (parent, pids):
        killed = time.time()
        parent.kill()
        wait_until(lambda: not any(running(p) for p in pids.values()), 5.0,
                   message="the children to end after their parent (they outlived it)")
        gone = time.time() - killed
        slow_term, slow_done = (float(v) for v in (tmp_path / "slow.txt").read_text().split())
        last_term = float((tmp_path / "last.txt").read_text())
        assert killed <= slow_term < killed + 1.0  # EOF at once
        assert slow_done - slow_term >= 1.0  # its own shutdown ran to the end
        assert last_term >= slow_done  # the last one after the others
        assert gone < 1.0 + 1.0 + 1.0, gone


@pytest.mark.timeout(60)
def test_a_child_deaf_to_sigterm_is_ended_by_the_backstop(tmp_path: Path) -> None:
    with parent_of(tmp_path, {"deaf": (DEAF, False)}) as (parent, pids):
        killed = time.monotonic()
        parent.kill()
        wait_until(lambda: not running(pids["deaf"]), GRACE_S + 2.0,
                   message="the backstop to end the child deaf to SIGTERM")
        assert time.monotonic() - killed >= GRACE_S - 0.5


# ---------------------------------------------------------------------------------------------- the sim
def _sigterm_and_time(p: ChildProcess, timeout_s: float) -> float:
    """SIGTERM the sim, wait for it (``proc.wait``: not the harness's reader join, which is not the sim's
    time), assert it exited 0; seconds it took."""
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    code = p.proc.wait(timeout=timeout_s)
    stopped_in = time.monotonic() - t0
    assert code == 0, p.tail(2000)
    return stopped_in


def _covering(run_dir: Path, n: int) -> bool:
    recs = list((run_dir / "records").glob("drone-*.jsonl")) if (run_dir / "records").is_dir() else []
    return len(recs) == n and all('"type":"tick"' in r.read_text(errors="replace").replace(" ", "") for r in recs)


def _cmdline(pid: int) -> str:
    with contextlib.suppress(OSError):
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    return ""


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_sim_killed_by_sigkill_leaves_no_child_and_the_next_one_starts_on_the_same_ports(tmp_path: Path) -> None:
    """The vehicle model, the router and the companions of a SIGKILLed ``ptzcov sim`` end within 5 s; a
    second sim on the very same ports (MAVLink, local, control, mesh) starts, covers, and stops promptly on
    SIGTERM."""
    n = 2  # paper-case-1
    ports = ["--base-port", str(free_udp_block(n)), "--local-port-base", str(free_udp_block(n)), "--gcs-port", "0",
             "--control-port", str(free_udp_block(1)), "--mesh-listen", f"tcp/127.0.0.1:{free_port()}"]

    def sim(run_dir: Path) -> list[str]:
        return [sys.executable, "-m", "companion.cli", "sim", "paper-case-1", "--speed", "2", "--duration", "300",
                "--no-stop", *sitl_param_args(FAST_CLIMB_PX4), "--run-dir", str(run_dir), *ports]

    env = {"COLUMNS": "160"}
    first, second = tmp_path / "first", tmp_path / "second"
    found: dict[int, str | None] = {}
    with started(sim(first), found, "first-sim", tmp_path / "first.log", env=env) as p:
        wait_until(lambda: _covering(first, n) or not p.alive(), 120.0, 0.2, message=lambda: p.tail(2000))
        assert p.alive(), p.tail(2000)
        kids = note(found, descendants(p.pid))
        names = " | ".join(_cmdline(k) for k in kids)
        assert len(kids) == 2 + n and "sitl_mock" in names and "mesh.router" in names, names
        killed = time.monotonic()
        p.kill()
        wait_until(lambda: not any(running(k) for k in kids), 5.0,
                   message=lambda: f"{time.monotonic() - killed:.1f} s after SIGKILL still running: "
                                   f"{ {k: _cmdline(k) for k in kids if running(k)} }")
    for rec in (first / "records").glob("*.jsonl"):  # each companion shut down cleanly, not killed
        assert '"event":"stopped"' in rec.read_text().replace(" ", ""), rec

    with started(sim(second), found, "second-sim", tmp_path / "second.log", env=env) as p:
        wait_until(lambda: _covering(second, n) or not p.alive(), 120.0, 0.2, message=lambda: p.tail(2000))
        assert p.alive(), f"the second sim failed on the same ports: {p.tail(2000)}"
        note(found, descendants(p.pid))
        stopped_in = _sigterm_and_time(p, timeout_s=30)
        assert stopped_in < 10.0, stopped_in
    assert "Address already in use" not in (tmp_path / "second.log").read_text(errors="replace")


@pytest.mark.timeout(180)
def test_a_sim_stopped_by_sigterm_while_taking_off_does_not_wait_for_the_take_off(tmp_path: Path) -> None:
    """SIGTERM while the drones climb (PX4's default take-off speed: half a minute to 40 m): the companions
    do not wait for their take-offs, they leave their vehicles holding and close their records; the sim
    exits 0 in seconds (it took 10 s, the companions SIGKILLed one after the other, before: docs/sim.md)."""
    n = 2
    run_dir = tmp_path / "run"
    argv = [sys.executable, "-m", "companion.cli", "sim", "paper-case-1", "--duration", "300", "--no-stop",
            "--run-dir", str(run_dir), "--base-port", str(free_udp_block(n)), "--local-port-base",
            str(free_udp_block(n)), "--gcs-port", "0", "--mesh-listen", f"tcp/127.0.0.1:{free_port()}"]
    logs = [run_dir / "logs" / f"drone-{i}.log" for i in (1, 2)]

    def taking_off() -> bool:
        return all(p.is_file() and '"to": "taking_off"' in p.read_text(errors="replace") for p in logs)

    found: dict[int, str | None] = {}
    with started(argv, found, "sim", tmp_path / "sim.log", env={"COLUMNS": "160"}) as p:
        wait_until(lambda: taking_off() or not p.alive(), 120.0, 0.1, message=lambda: p.tail(2000))
        assert p.alive(), p.tail(2000)
        note(found, descendants(p.pid))
        time.sleep(1.0)
        stopped_in = _sigterm_and_time(p, timeout_s=60)
    assert stopped_in < 6.0, stopped_in
    for i, log in enumerate(logs, start=1):
        assert "shutdown: vehicle left holding" in log.read_text(), log
        events = [json.loads(line) for line in (run_dir / "records" / f"drone-{i}.jsonl").read_text().splitlines()
                  if '"type":"event"' in line.replace(" ", "")]
        assert events[-1]["event"] == "stopped" and events[-1]["detail"] == "taking_off", events[-3:]
