"""Shared helpers for the mesh tests: ports, a router, sample messages (child processes and waits: the
harness, ``tests.harness``)."""

from __future__ import annotations

import socket
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mesh.messages import CameraSpec, DroneState
from tests.harness import ChildProcess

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


def start_router(kids: list[ChildProcess], endpoint: str, *extra: str,
                 prefix: Sequence[str] = ()) -> ChildProcess:
    """``mesh.router`` on ``endpoint`` (its argv after ``prefix``), appended to ``kids``, ready."""
    r = ChildProcess([*prefix, sys.executable, "-m", "mesh.router", "--listen", endpoint, "--exit-on-stdin-eof",
                      *extra], name="router")
    kids.append(r)
    r.wait_ready("READY", 20.0)
    return r
