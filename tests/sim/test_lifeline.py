"""``companion.sim.lifeline`` in this process: how ``tie`` rewrites a child's argv, how the watcher reads
the pipe and what it does on EOF (with the signals it would send caught), the bootstrap's usage check. The
lifeline's real processes (a SIGKILLed parent's children, a SIGKILLed ``ptzcov sim``) are tested in
``tests/sim/integration/test_lifeline.py``."""

from __future__ import annotations

import os
import signal
import sys
import threading

import pytest

from companion.sim import lifeline
from companion.sim.lifeline import MODULE, tie


def test_tie_wraps_a_python_command_after_any_prefix_and_refuses_others() -> None:
    argv, fds = tie(["nice", "-n", "10", sys.executable, "-X", "dev", "-m", "sitl_mock", "--speed", "2"])
    assert argv[:6] == ["nice", "-n", "10", sys.executable, "-X", "dev"]
    assert argv[6:10] == ["-m", MODULE, "--fd", str(fds[0])]
    assert argv[10] == "--hold" and argv[-4:] == ["-m", "sitl_mock", "--speed", "2"]
    last_argv, last_fds = tie([sys.executable, "-c", "pass"], last=True)
    assert last_argv[5] == "--after" and last_fds[0] == fds[0] and last_fds[1] != fds[1]
    with pytest.raises(ValueError):
        tie(["/bin/sleep", "10"])
    with pytest.raises(ValueError):
        tie([sys.executable, "script.py"])


def test_wait_eof_is_true_at_eof_and_false_on_timeout_data_is_ignored() -> None:
    r, w = os.pipe()
    try:
        assert lifeline._wait_eof(r, 0.05) is False  # the writer is alive
        os.write(w, b"noise")
        assert lifeline._wait_eof(r, 0.05) is False  # data is not the end
        os.close(w)
        assert lifeline._wait_eof(r, 1.0) is True
    finally:
        os.close(r)


def test_on_eof_the_watcher_sigterms_its_process_arms_the_kernel_backstop_and_ends_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    sent: list[tuple[int, int]] = []
    alarms: list[int] = []
    ended = threading.Event()
    monkeypatch.setattr(lifeline.os, "kill", lambda pid, sig: sent.append((pid, sig)))
    def alarm(seconds: int) -> int:
        alarms.append(seconds)
        return 0

    monkeypatch.setattr(lifeline.signal, "alarm", alarm)
    # as in a child with SIGALRM at its default (pytest-timeout holds SIGALRM in this process)
    monkeypatch.setattr(lifeline.signal, "getsignal", lambda sig: signal.SIG_DFL)
    monkeypatch.setattr(lifeline.os, "_exit", lambda code: ended.set())
    life_r, life_w = os.pipe()
    order_r, order_w = os.pipe()
    try:
        t = lifeline.watch(life_r, after=order_r, grace_s=0.05)
        os.close(life_w)  # the parent is gone ...
        assert not ended.wait(0.2) and not sent  # ... but a "last" child waits for the others
        os.close(order_w)
        assert ended.wait(5.0)
        t.join(5.0)
    finally:
        os.close(life_r)
        os.close(order_r)
    assert sent == [(os.getpid(), signal.SIGTERM)]
    assert alarms == [1]  # whole seconds, at least one


def test_a_closed_lifeline_fd_stops_the_watcher_quietly(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(lifeline.os, "kill", lambda pid, sig: pytest.fail("signalled"))
    r, w = os.pipe()
    os.close(r)
    os.close(w)
    lifeline.watch(r).join(5.0)  # os.read on a closed fd: OSError, nothing sent


@pytest.mark.parametrize("argv", [[], ["-m", "x"], ["--fd", "5"], ["--fd", "5", "script.py"]])
def test_the_bootstrap_refuses_a_command_line_it_cannot_run(argv: list[str]) -> None:
    with pytest.raises(SystemExit, match="usage"):
        lifeline.main(argv)
