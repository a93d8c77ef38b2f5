"""``companion.sim.lifeline.tie``: how it rewrites a child's argv (no process started). The lifeline's real
processes (a SIGKILLed parent's children, a SIGKILLed ``ptzcov sim``) are tested in
``tests/sim/integration/test_lifeline.py``."""

from __future__ import annotations

import sys

import pytest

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
