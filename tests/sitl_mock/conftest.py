"""Fixtures: free loopback ports and the vehicle model as a real subprocess (stopped by pid)."""

from __future__ import annotations

import os
import selectors
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from companion.sim.procs import free_udp_block

os.environ.setdefault("MAVLINK20", "1")  # pymavlink: speak MAVLink 2 (gimbal v2 messages, signing)

REPO = Path(__file__).resolve().parents[2]


def free_udp_ports(n: int) -> list[int]:
    """n distinct free UDP ports on 127.0.0.1, none handed out before by this process
    (``companion.sim.procs.free_udp_block``)."""
    return [free_udp_block(1) for _ in range(n)]


@dataclass
class SitlProcess:
    """A running ``python -m sitl_mock``."""

    proc: subprocess.Popen[str]
    ports: list[int]  # client ports (vehicle i sends here)
    control_port: int
    ready_line: str
    args: list[str] = field(default_factory=list)


def start_sitl(instances: int = 1, autopilot: str = "px4", extra: list[str] | None = None,
               control: bool = True, timeout_s: float = 20.0) -> SitlProcess:
    """Start the vehicle model on free ports and wait for its READY line."""
    control_port = free_udp_ports(1)[0] if control else 0
    base, local_base = free_udp_block(instances), free_udp_block(instances)  # never overlapping
    ports = list(range(base, base + instances))
    args = [sys.executable, "-m", "sitl_mock", "--instances", str(instances), "--autopilot", autopilot,
            "--base-port", str(base), "--local-port-base", str(local_base), "--gcs-port", "0",
            "--control-port", str(control_port), *(extra or [])]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO, env=env)
    assert proc.stdout is not None
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout_s
    line = ""
    try:
        while time.monotonic() < deadline:
            if sel.select(timeout=0.2):
                line = proc.stdout.readline()
                if line.startswith("READY"):
                    break
                if not line and proc.poll() is not None:
                    break
        if not line.startswith("READY"):
            err = proc.stderr.read() if proc.poll() is not None and proc.stderr else ""
            raise RuntimeError(f"sitl_mock did not get ready: {line!r} {err}")
    except BaseException:
        stop_sitl_proc(proc)
        raise
    finally:
        sel.close()
    return SitlProcess(proc, ports, control_port, line.strip(), args)


def stop_sitl_proc(proc: subprocess.Popen[str]) -> None:
    """SIGTERM by pid, then SIGKILL if it does not exit."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
    for f in (proc.stdout, proc.stderr):
        if f is not None:
            f.close()


@pytest.fixture
def sitl_factory() -> Iterator[Callable[..., SitlProcess]]:
    """Start vehicle models; every one is stopped by pid when the test ends."""
    started: list[SitlProcess] = []

    def factory(**kw: object) -> SitlProcess:
        sp = start_sitl(**kw)  # type: ignore[arg-type]
        started.append(sp)
        return sp

    try:
        yield factory
    finally:
        for sp in started:
            stop_sitl_proc(sp.proc)


def wait_for(pred: Callable[[], bool], timeout_s: float, interval_s: float = 0.05) -> bool:
    """Poll pred until true or timeout (bounded)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(interval_s)
    return pred()


class MavClient:
    """A pymavlink GCS-side connection to one vehicle (listens on its port, like MAVSDK's udpin)."""

    def __init__(self, port: int, source_system: int = 245, source_component: int = 190,
                 key: bytes | None = None) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=source_system,
                                               source_component=source_component, dialect="common")
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.mav = self.conn.mav
        self.send_lock = threading.Lock()

    def close(self) -> None:
        self.conn.close()

    def wait_heartbeat(self, timeout_s: float = 5.0) -> Any:
        hb = self.recv("HEARTBEAT", timeout_s, lambda m: m.get_srcComponent() == 1)
        assert hb is not None, "no heartbeat"
        return hb

    def recv(self, mtype: str | list[str], timeout_s: float = 3.0,
             pred: Callable[[Any], bool] | None = None) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type=mtype, blocking=True, timeout=max(0.01, deadline - time.monotonic()))
            if m is None:
                continue
            if pred is None or pred(m):
                return m
        return None

    def drain(self) -> None:
        for _ in range(100_000):
            if self.conn.recv_match(blocking=False) is None:
                break

    def command(self, cmd: int, *params: float, target_comp: int = 1, timeout_s: float = 3.0) -> Any:
        p = list(params) + [0.0] * (7 - len(params))
        self.drain()  # a backlog of telemetry could overflow the socket buffer and drop the ACK
        with self.send_lock:
            self.mav.command_long_send(1, target_comp, cmd, 0, *p)
        return self.recv("COMMAND_ACK", timeout_s, lambda m: m.command == cmd)

    def send_velocity(self, vn: float, ve: float, vd: float, yaw_rate: float = 0.0, frame: int = 1,
                      type_mask: int = 0x05C7) -> None:
        with self.send_lock:
            self.mav.set_position_target_local_ned_send(0, 1, 1, frame, type_mask, 0, 0, 0, vn, ve, vd, 0, 0, 0,
                                                        0, yaw_rate)

    def stream(self, *fields: float, frame: int = 1, type_mask: int = 0x05C7, hz: float = 50.0) -> Streamer:
        """Stream one SET_POSITION_TARGET_LOCAL_NED (x..yaw_rate, 11 values) from a thread until stopped."""
        return Streamer(self, frame, type_mask, fields, hz)


class Streamer:
    """A setpoint stream in the background, as a companion keeps one (context manager; bounded: 120 s)."""

    def __init__(self, client: MavClient, frame: int, type_mask: int, fields: tuple[float, ...], hz: float):
        assert len(fields) == 11
        self.client, self.frame, self.type_mask, self.fields, self.period = client, frame, type_mask, fields, 1 / hz
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        deadline = time.monotonic() + 120.0
        while not self._stop.is_set() and time.monotonic() < deadline:
            with self.client.send_lock:
                self.client.mav.set_position_target_local_ned_send(0, 1, 1, self.frame, self.type_mask,
                                                                   *self.fields)
            self._stop.wait(self.period)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def __enter__(self) -> Streamer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


@pytest.fixture
def mav_factory() -> Iterator[Callable[..., MavClient]]:
    clients: list[MavClient] = []

    def factory(port: int, **kw: object) -> MavClient:
        c = MavClient(port, **kw)  # type: ignore[arg-type]
        clients.append(c)
        return c

    try:
        yield factory
    finally:
        for c in clients:
            c.close()


PX4_OFFBOARD = 6 << 16
PX4_POSCTL = 3 << 16
PX4_HOLD = (4 << 16) | (3 << 24)
PX4_LAND = (4 << 16) | (6 << 24)
