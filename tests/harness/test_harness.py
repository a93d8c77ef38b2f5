"""The harness itself: a child's lines, its log on failure, stop and kill by pid, passed fds, and ``wait_until``'s message."""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import pytest

from tests.harness import ChildProcess, running, wait_until

SCRIPT = ("import signal, sys, time\n"
          "signal.signal(signal.SIGTERM, signal.SIG_IGN) if 'stubborn' in sys.argv else None\n"
          "print('hello'); print('READY 1', flush=True)\n"
          "print('oops', file=sys.stderr, flush=True)\n"
          "time.sleep(60)\n")


def test_lines_ready_and_the_log_of_stdout_and_stderr(tmp_path: Path) -> None:
    with running() as kids:
        c = ChildProcess([sys.executable, "-c", SCRIPT], "script", tmp_path / "c.log")
        kids.append(c)
        assert c.wait_ready("READY", 20) == "READY 1"
        assert c.wait_for(lambda s: s == "hello", 1, from_start=True) == "hello"
        assert c.readline(0.2) is None  # every line consumed
        wait_until(lambda: "oops" in c.tail(), 5, message="stderr in the log")
        assert "hello" in c.tail()
    assert not c.alive() and c.proc.returncode == -signal.SIGTERM


def test_a_child_that_ignores_sigterm_is_killed_after_the_grace(tmp_path: Path) -> None:
    c = ChildProcess([sys.executable, "-c", SCRIPT, "stubborn"], "stubborn", tmp_path / "s.log")
    try:
        c.wait_ready(timeout_s=20)
        t0 = time.monotonic()
        assert c.stop(grace_s=0.5) == -signal.SIGKILL
        assert time.monotonic() - t0 < 5
    finally:
        c.stop()


def test_kill_is_sigkill_by_pid_and_pass_fds_hands_the_child_an_fd(tmp_path: Path) -> None:
    r, w = os.pipe()
    code = ("import os, signal, sys, time\n"
            "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
            "os.write(int(sys.argv[1]), b'fd ok'); os.close(int(sys.argv[1]))\n"
            "print('READY', flush=True)\n"
            "time.sleep(60)\n")
    c = ChildProcess([sys.executable, "-c", code, str(w)], "killed", tmp_path / "k.log", pass_fds=[w])
    try:
        os.close(w)
        c.wait_ready(timeout_s=20)
        assert os.read(r, 16) == b"fd ok"  # written before READY
        t0 = time.monotonic()
        assert c.kill() == -signal.SIGKILL  # deaf to SIGTERM: no grace period waited out
        assert time.monotonic() - t0 < 5 and not c.alive()
        assert c.snapshot() == ["READY"]  # its output still there
    finally:
        c.stop()
        os.close(r)
    assert c.stop() == -signal.SIGKILL and c.kill() == -signal.SIGKILL  # again: a no-op


def test_a_start_up_failure_shows_the_childs_stderr(tmp_path: Path) -> None:
    c = ChildProcess([sys.executable, "-c", "import sys; sys.exit('bad option --frob')"], "bad", tmp_path / "b.log")
    try:
        with pytest.raises(AssertionError, match=r"(?s)no 'READY' line before its output ended.*bad option --frob"):
            c.wait_ready(timeout_s=20)
    finally:
        c.stop()


def test_wait_until_returns_the_value_or_names_what_it_awaited() -> None:
    t0 = time.monotonic()
    assert wait_until(lambda: time.monotonic() - t0 > 0.1 and 7, 5, 0.01) == 7
    with pytest.raises(AssertionError, match=r"timed out after 0.1 s waiting for the answer \(last value 0\)"):
        wait_until(lambda: 0, 0.1, message="the answer")
    with pytest.raises(AssertionError, match=r"waiting for lambda: \[\] \(last value \[\]\)"):
        wait_until(lambda: [], 0.05)
    with pytest.raises(AssertionError, match=r"waiting for lambda: None: state 3 \(last value None\)"):
        wait_until(lambda: None, 0.05, message=lambda: f"state {1 + 2}")
