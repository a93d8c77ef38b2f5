"""Child processes of ``ptzcov sim``: started with exec (never fork after a Zenoh session), waited for by
their READY line, and stopped by pid (SIGTERM, then SIGKILL after a grace period). Each is the leader of
its own process group in the sim's session; companions may be niced (``Child(..., nice=N)``). Each is tied
to this process's lifeline (``companion.sim.lifeline``): if we die, even by SIGKILL, it stops by itself."""

from __future__ import annotations

import contextlib
import os
import random
import selectors
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import IO

from companion.sim.lifeline import tie


class ProcessError(RuntimeError):
    """A child process failed to start or died."""


class Child:
    """One started process: ``argv``, its log file, and its pid."""

    def __init__(self, name: str, argv: Sequence[str], log_path: Path, env: dict[str, str] | None = None,
                 stdout_pipe: bool = False, nice: int = 0, lifeline: bool = True, last: bool = False) -> None:
        """``nice`` > 0 lowers the child's CPU priority (through ``nice(1)``, which execs: the pid stays the
        child's; every thread it starts inherits it). With ``lifeline`` (a Python ``-m``/``-c`` argv only)
        the child ends itself once this process is gone (``companion.sim.lifeline``; a ``last`` child
        once the others are gone too); ``argv`` stays the command as given (plus ``nice``), without the
        lifeline's bootstrap."""
        self.name = name
        self.argv = list(argv)
        nice_cmd = shutil.which("nice") if nice > 0 else None
        if nice_cmd is not None:
            self.argv = [nice_cmd, "-n", str(nice), *self.argv]
        run_argv, pass_fds = tie(self.argv, last) if lifeline else (self.argv, ())
        self._terminated = False
        self.log_path = log_path
        log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log: IO[bytes] = log_path.open("wb")
        self.proc = subprocess.Popen(
            run_argv, stdin=subprocess.PIPE, pass_fds=pass_fds, stdout=subprocess.PIPE if stdout_pipe else self._log,
            stderr=self._log, env={**os.environ, **(env or {})},
            # its own process group (a terminal's Ctrl-C reaches only the sim, which stops its children by
            # pid) but our session: Linux's autogroup scheduler shares the CPU equally between sessions, so
            # children in sessions of their own would make ``nice`` meaningless between them
            process_group=0,
        )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait_ready(self, prefix: str, timeout_s: float) -> str:
        """Read stdout lines until one starts with ``prefix`` (then keep stdout drained into the log)."""
        assert self.proc.stdout is not None
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout_s
        buf = b""
        try:
            while time.monotonic() < deadline:
                if not sel.select(timeout=min(0.2, max(0.0, deadline - time.monotonic()))):
                    if not self.alive():
                        break
                    continue
                chunk = os.read(self.proc.stdout.fileno(), 4096)
                if not chunk:
                    break
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    text = line.decode(errors="replace").strip()
                    if text.startswith(prefix):
                        return text
        finally:
            sel.close()
        raise ProcessError(f"{self.name} did not print {prefix!r} within {timeout_s:g} s "
                           f"(exit {self.proc.poll()}; log {self.log_path}): {self.tail()}")

    def tail(self, n: int = 600) -> str:
        with contextlib.suppress(OSError):
            self._log.flush()
            return self.log_path.read_bytes()[-n:].decode(errors="replace")
        return ""

    def terminate(self) -> None:
        """SIGTERM by pid, once (a second one could cut the child's shutdown short)."""
        if not self._terminated and self.alive():
            self._terminated = True
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.proc.pid, signal.SIGTERM)

    def stop(self, grace_s: float = 5.0) -> int | None:
        """SIGTERM by pid (unless sent already), wait up to ``grace_s``, SIGKILL if needed; returns the exit
        code."""
        if self.alive():
            self.terminate()
            try:
                self.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.proc.pid, signal.SIGKILL)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    self.proc.wait(timeout=2.0)
        for f in (self.proc.stdin, self.proc.stdout):
            if f is not None:
                with contextlib.suppress(OSError):
                    f.close()
        with contextlib.suppress(OSError):
            self._log.close()
        return self.proc.poll()


def python_argv(*args: str) -> list[str]:
    """argv running this interpreter (the same venv) with ``args``."""
    return [sys.executable, *args]


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A free port on 127.0.0.1 (bound and released)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


_handed_out: set[int] = set()  # ports free_udp_block gave this process


def free_udp_block(n: int, tries: int = 200, avoid: Collection[int] = ()) -> int:
    """The first of n consecutive UDP ports on 127.0.0.1 that are free now, not handed out before by this
    process and not in ``avoid`` (ports another process picked and will bind soon). Below the kernel's
    ephemeral range: a port picked inside it could be taken, before the vehicle model or a companion binds
    it, by any socket bound to port 0 in between (a bench run once failed with "Address already in use" on
    a companion's port)."""
    low = _ephemeral_low() - n
    for _ in range(tries):
        base = random.randint(min(20000, low - 1000), low)
        block = range(base, base + n)
        if any(p in _handed_out or p in avoid for p in block):
            continue
        socks: list[socket.socket] = []
        try:
            for p in block:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
        _handed_out.update(block)
        return base
    raise RuntimeError(f"no block of {n} free UDP ports below {low + n}")


def _ephemeral_low() -> int:
    """The lowest port the kernel hands to sockets bound to port 0 (Linux default 32768)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def stop_all(children: Sequence[Child], grace_s: float = 5.0) -> None:
    """Stop children in reverse start order: SIGTERM all first so they shut down in parallel, and give them
    ``grace_s`` together (not each in turn: N slow children cost grace_s, not N times it)."""
    for c in reversed(children):
        c.terminate()
    deadline = time.monotonic() + grace_s
    for c in reversed(children):
        c.stop(max(0.0, deadline - time.monotonic()))
