"""Start ``python -m sitl_mock`` on free loopback ports, and a ``VehicleLink`` to it; stop both by pid."""

from __future__ import annotations

import contextlib
import os
import select
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass

from companion.sim.procs import free_udp_block
from companion.vehicle import GeodeticOrigin, LinkConfig, VehicleLink

ORIGIN = GeodeticOrigin(47.397742, 8.545594, 488.0)  # sitl_mock's default home


def free_udp_port() -> int:
    """A free UDP port on 127.0.0.1, never one handed out before (``companion.sim.procs.free_udp_block``:
    three bind-to-0 picks in a row can repeat a port, and sitl_mock then fails to bind)."""
    return free_udp_block(1)


@dataclass
class Sitl:
    """A running vehicle model: where to listen, its own port, its control port."""

    proc: subprocess.Popen[str]
    port: int  # we listen here (udpin)
    vehicle_port: int  # the vehicle sends from here
    control_port: int
    autopilot: str

    def link_config(self, **kw: object) -> LinkConfig:
        return LinkConfig(f"udpin://127.0.0.1:{self.port}", ORIGIN, **kw)  # type: ignore[arg-type]


@contextlib.contextmanager
def run_sitl(autopilot: str, *extra: str, ready_timeout_s: float = 20.0) -> Iterator[Sitl]:
    """Start one vehicle; always terminated (then killed) by pid on exit."""
    port, vport, cport = free_udp_port(), free_udp_port(), free_udp_port()
    cmd = [
        sys.executable,
        "-m",
        "sitl_mock",
        "--instances",
        "1",
        "--autopilot",
        autopilot,
        "--base-port",
        str(port),
        "--local-port-base",
        str(vport),
        "--gcs-port",
        "0",
        "--control-port",
        str(cport),
        *extra,
    ]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    try:
        assert proc.stdout is not None
        deadline = time.monotonic() + ready_timeout_s
        line = ""
        while time.monotonic() < deadline and proc.poll() is None:
            r, _, _ = select.select([proc.stdout], [], [], 0.5)
            if r:
                line = proc.stdout.readline()
                if line.startswith("READY"):
                    break
        if not line.startswith("READY"):
            raise RuntimeError(f"sitl_mock did not become ready (exit {proc.poll()}, last line {line!r})")
        yield Sitl(proc, port, vport, cport, autopilot)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


@contextlib.contextmanager
def open_link(sitl: Sitl, **kw: object) -> Iterator[VehicleLink]:
    """A link to the vehicle, closed on exit."""
    link = VehicleLink(sitl.link_config(**kw))
    try:
        link.open(timeout_s=10.0)
        yield link
    finally:
        link.close()


def wait_until(predicate: object, timeout_s: float, interval_s: float = 0.05) -> bool:
    """Poll ``predicate()`` until true (bounded)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():  # type: ignore[operator]
            return True
        time.sleep(interval_s)
    return bool(predicate())  # type: ignore[operator]
