"""``ChildProcess``: the one wrapper for every process a test starts.

Started by exec (``subprocess.Popen``, never a fork of the test process), its stdout lines collected by a
thread (so reading never blocks a test past its deadline) and written, with its stderr, to a log file;
waited for by a line (``wait_ready``); stopped by pid (SIGTERM, then SIGKILL after a grace period). When a
test fails, the root ``conftest.py`` adds the tail of the log of every child it started to the report.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

REPO = Path(__file__).resolve().parents[2]

#: every child started by this process, oldest first (the root conftest shows the failed test's ones)
STARTED: list[ChildProcess] = []
#: where a child's log goes when no ``log_path`` is given (the root conftest points it into pytest's
#: temporary directory of the session, which keeps the last three runs); None: the system's temporary one
LOG_DIR: Path | None = None


def child_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a test's child: ours, the repository importable, unbuffered, one BLAS thread."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.update(extra or {})
    return env


class ChildProcess:
    """One started process: ``argv``, its pid, its stdout lines, and a log file of its stdout and stderr.
    ``pass_fds``: file descriptors the child inherits, under the same numbers (``Popen``'s)."""

    def __init__(self, argv: Sequence[str], name: str | None = None, log_path: Path | None = None,
                 env: dict[str, str] | None = None, cwd: Path = REPO, pass_fds: Sequence[int] = ()) -> None:
        self.argv = [str(a) for a in argv]
        self.name = name or Path(self.argv[0]).name
        if log_path is None:
            fd, tmp = tempfile.mkstemp(prefix=f"{self.name}-", suffix=".log", dir=LOG_DIR)
            os.close(fd)
            log_path = Path(tmp)
        self.log_path = log_path
        log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log: IO[bytes] = log_path.open("ab", buffering=0)  # O_APPEND: the child's stderr shares it
        self.lines: list[str] = []
        self._cursor = 0  # lines before it were consumed by readline / wait_for
        self._cond = threading.Condition()
        self._eof = False
        self.proc = subprocess.Popen(self.argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log,
                                     env=child_env(env), cwd=cwd, pass_fds=tuple(pass_fds))
        STARTED.append(self)
        self._reader = threading.Thread(target=self._read, name=f"stdout-{self.name}", daemon=True)
        self._reader.start()

    def __repr__(self) -> str:
        return f"<ChildProcess {self.name} pid {self.pid} exit {self.proc.poll()}>"

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def _read(self) -> None:
        assert self.proc.stdout is not None
        with contextlib.suppress(ValueError, OSError):
            for raw in self.proc.stdout:
                with contextlib.suppress(ValueError, OSError):
                    self._log.write(raw)
                with self._cond:
                    self.lines.append(raw.decode(errors="replace").rstrip("\r\n"))
                    self._cond.notify_all()
        with self._cond:
            self._eof = True
            self._cond.notify_all()

    # ------------------------------------------------------------------------------------------ output
    def snapshot(self) -> list[str]:
        """Every stdout line so far."""
        with self._cond:
            return list(self.lines)

    def events(self) -> list[dict[str, Any]]:
        """The stdout lines that are JSON objects."""
        out = []
        for line in self.snapshot():
            with contextlib.suppress(ValueError):
                v = json.loads(line)
                if isinstance(v, dict):
                    out.append(v)
        return out

    def readline(self, timeout_s: float) -> str | None:
        """The next line not consumed yet, or None after ``timeout_s`` or at the end of stdout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._cursor >= len(self.lines):
                left = deadline - time.monotonic()
                if self._eof or left <= 0:
                    return None
                self._cond.wait(min(left, 0.2))
            line = self.lines[self._cursor]
            self._cursor += 1
            return line

    def wait_for(self, pred: Callable[[str], bool], timeout_s: float, message: str | None = None,
                 from_start: bool = False) -> str:
        """The first line (not consumed yet; any line so far with ``from_start``) for which ``pred`` holds;
        consumes the lines up to it. Raises an ``AssertionError`` naming ``message``, the child's exit
        status and its log's tail if none comes within ``timeout_s`` or the child ends first."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            k = 0 if from_start else self._cursor
            while True:
                while k < len(self.lines):
                    line = self.lines[k]
                    k += 1
                    if pred(line):
                        self._cursor = max(self._cursor, k)
                        return line
                left = deadline - time.monotonic()
                if self._eof or left <= 0:
                    break
                self._cond.wait(min(left, 0.2))
            self._cursor = max(self._cursor, k)
            eof = self._eof
        if eof:  # it closed its stdout: most likely it is exiting
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=2.0)
        what = message or "a matching line"
        when = "before its output ended" if eof else f"within {timeout_s:g} s"
        raise AssertionError(f"{self.name} (pid {self.pid}) printed no {what} {when} "
                             f"(exit {self.proc.poll()}; log {self.log_path}):\n{self.tail()}")

    def wait_json(self, pred: Callable[[dict[str, Any]], bool], timeout_s: float,
                  message: str | None = None) -> dict[str, Any]:
        """The next JSON-object line for which ``pred`` holds (see ``wait_for``)."""
        def p(line: str) -> bool:
            try:
                return bool(pred(json.loads(line)))
            except (ValueError, KeyError, TypeError, AttributeError):
                return False
        out: dict[str, Any] = json.loads(self.wait_for(p, timeout_s, message or "matching JSON line"))
        return out

    def wait_ready(self, prefix: str = "READY", timeout_s: float = 30.0) -> str:
        """The first stdout line starting with ``prefix`` (stripped)."""
        return self.wait_for(lambda s: s.startswith(prefix), timeout_s, f"{prefix!r} line").strip()

    def tail(self, n_bytes: int = 3000) -> str:
        """The end of the log (stdout and stderr)."""
        try:
            return self.log_path.read_bytes()[-n_bytes:].decode(errors="replace")
        except OSError:
            return ""

    def wait_exit(self, timeout_s: float, grace_s: float = 30.0) -> int:
        """Wait for the child to exit on its own and return its exit code; if it overruns ``timeout_s``,
        stop it (SIGTERM, ``grace_s``, SIGKILL) and raise an ``AssertionError`` with its log's tail."""
        try:
            code = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.stop(grace_s)
            raise AssertionError(f"{self.name} (pid {self.pid}) overran {timeout_s:g} s (log {self.log_path}):\n"
                                 f"{self.tail()}") from None
        self.stop()  # closes the pipes, joins the reader: every stdout line is in ``lines``
        return code

    # ------------------------------------------------------------------------------------------ stop
    def send_signal(self, sig: int) -> None:
        if self.alive():
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, sig)

    def kill(self, timeout_s: float = 10.0) -> int:
        """SIGKILL by pid (no shutdown of its own: what a crash or the OOM killer does to it) and wait up to
        ``timeout_s`` for it to be reaped; returns its exit code. Its output stays readable: ``stop``
        closes the pipes and the log."""
        self.send_signal(signal.SIGKILL)
        return self.proc.wait(timeout=timeout_s)

    def stop(self, grace_s: float = 5.0, sig: int = signal.SIGTERM) -> int | None:
        """``sig`` (SIGTERM) by pid, wait ``grace_s``, then SIGKILL; returns the exit code."""
        if self.alive():
            self.send_signal(sig)
            try:
                self.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                self.send_signal(signal.SIGKILL)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    self.proc.wait(timeout=5.0)
        with contextlib.suppress(OSError):
            if self.proc.stdin is not None:
                self.proc.stdin.close()
        self._reader.join(timeout=2.0)
        with contextlib.suppress(OSError):
            if self.proc.stdout is not None:
                self.proc.stdout.close()
        with contextlib.suppress(OSError):
            self._log.close()
        return self.proc.poll()


def stop_all(children: Sequence[ChildProcess], grace_s: float = 5.0) -> None:
    """SIGTERM every child (the last started first) so they shut down in parallel, then ``stop`` each."""
    for c in reversed(children):
        c.send_signal(signal.SIGTERM)
    for c in reversed(children):
        c.stop(grace_s)


@contextlib.contextmanager
def running() -> Iterator[list[ChildProcess]]:
    """Every ``ChildProcess`` appended to the list is stopped (by pid, the last first) on the way out."""
    kids: list[ChildProcess] = []
    try:
        yield kids
    finally:
        stop_all(kids)
