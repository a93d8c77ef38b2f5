"""Helpers for the operator tests: free ports, child processes stopped by pid, a router, stand-in drones."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
STANDIN = Path(__file__).with_name("standin_drone.py")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def child_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.update(extra or {})
    return env


class Child:
    """A child process whose stdout lines are collected by a thread (so reading never blocks a test)."""

    def __init__(self, argv: Sequence[str]) -> None:
        self.proc = subprocess.Popen(list(argv), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, env=child_env(), cwd=ROOT, text=True)
        self.lines: list[str] = []
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._lock:
                self.lines.append(line.rstrip("\n"))

    def snapshot(self) -> list[str]:
        with self._lock:
            return list(self.lines)

    def events(self) -> list[dict[str, Any]]:
        out = []
        for line in self.snapshot():
            with contextlib.suppress(ValueError):
                out.append(json.loads(line))
        return out

    def wait_for(self, pred: Callable[[str], bool], timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in self.snapshot():
                if pred(line):
                    return line
            if self.proc.poll() is not None:
                break
            time.sleep(0.02)
        raise TimeoutError(f"pid {self.proc.pid}: no matching line in {timeout_s} s; lines {self.snapshot()[-5:]}")

    def stop(self, timeout_s: float = 5.0) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        for f in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if f is not None:
                with contextlib.suppress(Exception):
                    f.close()
        self._reader.join(timeout=2.0)


def start_router(kids: list[Child], endpoint: str) -> Child:
    r = Child([sys.executable, "-m", "mesh.router", "--listen", endpoint, "--lease-ms", "1000"])
    kids.append(r)
    r.wait_for(lambda s: s.startswith("READY"), 20.0)
    return r


def start_drone(kids: list[Child], drone_id: int, mesh_cfg: dict[str, Any], *extra: str) -> Child:
    d = Child([sys.executable, str(STANDIN), "--id", str(drone_id), "--config", json.dumps(mesh_cfg), *extra])
    kids.append(d)
    d.wait_for(lambda s: s.startswith('{"ready"'), 20.0)
    return d


def wait_until(pred: Callable[[], Any], timeout_s: float, step_s: float = 0.05) -> Any:
    deadline = time.monotonic() + timeout_s
    while True:
        v = pred()
        if v or time.monotonic() > deadline:
            return v
        time.sleep(step_s)
