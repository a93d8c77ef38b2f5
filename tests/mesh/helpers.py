"""Shared helpers for the mesh tests: ports, child processes, sample messages."""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from mesh.messages import CameraSpec, DroneState

ROOT = Path(__file__).resolve().parents[2]
DRONE_PROC = Path(__file__).with_name("drone_proc.py")
ORIGIN = (47.397742, 8.545594, 488.0)
CAMERA = CameraSpec(3.0, 5.0, 640, 480)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def square(cx: float, cy: float, half: float) -> tuple[tuple[float, float], ...]:
    return ((cx - half, cy - half), (cx + half, cy - half), (cx + half, cy + half), (cx - half, cy + half))


def state(drone_id: int = 1, boot_id: int = 7, seq: int = 1, t: float = 1.0e9, **kw: Any) -> DroneState:
    d: dict[str, Any] = dict(x=0.0, y=0.0, z=40.0, yaw=0.1, pan=0.0, tilt=0.0, focal_mm=8.0, vx=0.0, vy=0.0,
                             vz=0.0, speed_limit_m_s=5.0, footprint=square(0.0, 0.0, 10.0), camera=CAMERA)
    d.update(kw)
    return DroneState(drone_id=drone_id, boot_id=boot_id, seq=seq, t=t, **d)


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env["PYTHONUNBUFFERED"] = "1"
    return env


class Child:
    """A child process with line-oriented stdout read without blocking past a deadline."""

    def __init__(self, argv: Sequence[str], prefix: Sequence[str] = ()) -> None:
        self.proc = subprocess.Popen([*prefix, *argv], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, env=child_env(), cwd=ROOT)
        self._buf = b""
        self.lines: list[str] = []

    @property
    def pid(self) -> int:
        return self.proc.pid

    def readline(self, timeout_s: float) -> str | None:
        assert self.proc.stdout is not None
        deadline = time.monotonic() + timeout_s
        while b"\n" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            r, _, _ = select.select([self.proc.stdout], [], [], left)
            if not r:
                return None
            chunk = os.read(self.proc.stdout.fileno(), 65536)
            if not chunk:
                return None
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        s = line.decode()
        self.lines.append(s)
        return s

    def wait_for(self, pred: Callable[[str], bool], timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            line = self.readline(max(0.0, deadline - time.monotonic()))
            if line is None:
                raise TimeoutError(f"pid {self.pid}: no matching line in {timeout_s} s; "
                                   f"last: {self.lines[-3:]}; stderr: {self.stderr_tail()}")
            if pred(line):
                return line

    def wait_json(self, pred: Callable[[dict[str, Any]], bool], timeout_s: float) -> dict[str, Any]:
        def p(line: str) -> bool:
            try:
                return bool(pred(json.loads(line)))
            except (ValueError, KeyError, TypeError):
                return False
        out: dict[str, Any] = json.loads(self.wait_for(p, timeout_s))
        return out

    def stderr_tail(self) -> str:
        if self.proc.poll() is None or self.proc.stderr is None:
            return "(running)"
        return self.proc.stderr.read().decode()[-2000:]

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 5.0) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.proc.pid, sig)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        for f in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if f is not None:
                with contextlib.suppress(Exception):
                    f.close()


@contextlib.contextmanager
def children() -> Iterator[list[Child]]:
    """Every Child appended to the list is stopped (by pid) on the way out."""
    kids: list[Child] = []
    try:
        yield kids
    finally:
        for k in reversed(kids):
            k.stop()


def start_router(kids: list[Child], endpoint: str, *extra: str, prefix: Sequence[str] = ()) -> Child:
    r = Child([sys.executable, "-m", "mesh.router", "--listen", endpoint, "--exit-on-stdin-eof", *extra],
              prefix=prefix)
    kids.append(r)
    r.wait_for(lambda s: s.startswith("READY"), 20.0)
    return r


def wait_until(pred: Callable[[], Any], timeout_s: float, step_s: float = 0.02) -> Any:
    deadline = time.monotonic() + timeout_s
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() > deadline:
            return v
        time.sleep(step_s)
