"""Helpers for the operator tests: free ports, a router, stand-in drones (harness children, stopped by pid)."""

from __future__ import annotations

import json
import socket
import sys
from pathlib import Path
from typing import Any

from tests.harness import ChildProcess

ROOT = Path(__file__).resolve().parents[2]
STANDIN = Path(__file__).with_name("standin_drone.py")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_router(kids: list[ChildProcess], endpoint: str) -> ChildProcess:
    r = ChildProcess([sys.executable, "-m", "mesh.router", "--listen", endpoint, "--lease-ms", "1000"], name="router")
    kids.append(r)
    r.wait_ready("READY", 20.0)
    return r


def start_drone(kids: list[ChildProcess], drone_id: int, mesh_cfg: dict[str, Any], *extra: str) -> ChildProcess:
    d = ChildProcess([sys.executable, str(STANDIN), "--id", str(drone_id), "--config", json.dumps(mesh_cfg), *extra],
                     name=f"standin-{drone_id}")
    kids.append(d)
    d.wait_ready('{"ready"', 20.0)
    return d
