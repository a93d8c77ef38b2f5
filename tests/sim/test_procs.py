"""The sim's child processes: started by pid, niced on request, stopped."""

from __future__ import annotations

import os
import shutil
import socket
import time
from pathlib import Path

import pytest

from companion.sim.procs import Child, _ephemeral_low, free_udp_block, python_argv
from companion.sim.swarm import COMPANION_NICE


@pytest.mark.skipif(shutil.which("nice") is None, reason="no nice(1) on this system")
def test_a_niced_child_keeps_its_pid_and_session_and_runs_at_the_lower_priority(tmp_path: Path) -> None:
    """What ``ptzcov sim`` does to its companions, so that a saturated machine slows them, not the
    vehicle model: the child and its threads run at our nice + COMPANION_NICE, in our session (Linux's
    autogroup shares the CPU between sessions equally, whatever their nice) but its own process group."""
    script = ("import os, threading, time\n"
              "seen = []\n"
              "t = threading.Thread(target=lambda: seen.append(os.nice(0))); t.start(); t.join()\n"
              "print(os.getpid(), os.nice(0), seen[0], flush=True)\n"
              "time.sleep(30)\n")
    log = tmp_path / "niced.log"
    child = Child("niced", python_argv("-c", script), log, nice=COMPANION_NICE)
    try:
        deadline = time.monotonic() + 20
        while not log.read_text().strip() and time.monotonic() < deadline and child.alive():
            time.sleep(0.05)
        pid, main_nice, thread_nice = (int(v) for v in log.read_text().split())
        assert pid == child.pid  # nice(1) execs: stopping by pid stops the companion itself
        assert main_nice == thread_nice == min(os.nice(0) + COMPANION_NICE, 19)
        assert os.getsid(pid) == os.getsid(0) and os.getpgid(pid) == pid
    finally:
        child.stop(grace_s=2.0)
    assert not child.alive()


def test_port_blocks_lie_below_the_ephemeral_range_and_never_overlap() -> None:
    """A block inside the kernel's ephemeral range can be taken by any socket bound to port 0 between the
    pick and the vehicle model's bind; two blocks of one process must not share a port."""
    blocks = [range(b, b + 64) for b in (free_udp_block(64) for _ in range(20))]
    assert all(b.stop <= _ephemeral_low() for b in blocks)
    ports = [p for b in blocks for p in b]
    assert len(ports) == len(set(ports))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # port 0: the kernel's pick
        s.bind(("127.0.0.1", 0))
        assert not any(s.getsockname()[1] in b for b in blocks)


def test_a_port_another_process_picked_is_never_handed_out() -> None:
    """The sim picks its vehicle model's control port after the bench picked the vehicles' ports, in another
    process, before anything binds them: a probe finds them free, so the sim must be told to avoid them
    (a 32-drone bench run once failed with "Address already in use" on companion 17's port)."""
    low = _ephemeral_low()
    picked_elsewhere = set(range(20000, low - 2000))  # all but the top of the range
    picks = [free_udp_block(1, avoid=picked_elsewhere) for _ in range(10)]
    assert all(p not in picked_elsewhere for p in picks)


def test_wait_ready_skips_other_lines_and_a_child_that_dies_first_fails_with_its_log(tmp_path: Path) -> None:
    """What the sim waits for of its vehicle model, router and companions: the READY line, whatever comes
    before it; a child that exits first fails at once with the log's tail."""
    from companion.sim.procs import ProcessError, stop_all

    ok = Child("ok", python_argv("-c", "import time; print('hello'); print('READY 7', flush=True); time.sleep(30)"),
               tmp_path / "ok.log", stdout_pipe=True)
    bad = Child("bad", python_argv("-c", "import sys; print('starting'); sys.exit('no ports today')"),
                tmp_path / "bad.log", stdout_pipe=True)
    try:
        assert ok.wait_ready("READY", 20) == "READY 7"
        t0 = time.monotonic()
        with pytest.raises(ProcessError, match=r"(?s)bad did not print 'READY'.*no ports today"):  # its stderr
            bad.wait_ready("READY", 20)
        assert time.monotonic() - t0 < 10
    finally:
        stop_all([ok, bad], grace_s=2.0)
    assert not ok.alive() and not bad.alive()
