"""A pymavlink ground-station client of the vehicle model (``MavClient``), a setpoint stream, PX4 modes."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # pymavlink: speak MAVLink 2 (gimbal v2 messages, signing)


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


PX4_OFFBOARD = 6 << 16
PX4_POSCTL = 3 << 16
PX4_HOLD = (4 << 16) | (3 << 24)
PX4_LAND = (4 << 16) | (6 << 24)
