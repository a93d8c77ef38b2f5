"""Helpers for the end-to-end tests: run ``ptzcov sim`` (the full simulation, real processes) on free
loopback ports and return its §6 summary. Every process is stopped by pid: the sim stops its own children;
the test stops the sim (SIGTERM, then SIGKILL) if it overruns."""

from __future__ import annotations

import json
import socket
import sys
from pathlib import Path
from typing import Any

from companion.sim.procs import free_udp_block
from tests.harness import FAST_CLIMB_ARDUPILOT, FAST_CLIMB_PX4, ChildProcess, sitl_param_args

__all__ = ["SPEED", "free_tcp_port", "free_udp_block", "run_sim", "run_sim_process"]

#: the whole stack honours --speed; 2 keeps CI time down and real time within the machine's reach
SPEED = 2.0


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run_sim(scenario: str, run_dir: Path, *extra: str, duration_s: float = 150.0, timeout_s: float = 170.0,
            speed: float = SPEED, n: int = 4) -> dict[str, Any]:
    """``ptzcov sim SCENARIO --json`` on free ports; returns the summary (fails the test on a non-zero exit)."""
    returncode, out, err = run_sim_process(scenario, run_dir, *extra, duration_s=duration_s, timeout_s=timeout_s,
                                           speed=speed, n=n)
    assert returncode == 0, f"ptzcov sim failed ({returncode}): {err[-3000:]}"
    return dict(json.loads(out))


def run_sim_process(scenario: str, run_dir: Path, *extra: str, duration_s: float = 150.0,
                    timeout_s: float = 170.0, speed: float = SPEED, n: int = 4) -> tuple[int, str, str]:
    """``ptzcov sim SCENARIO --json`` on free ports: its exit status, stdout, and its log (stdout and stderr)."""
    base, local = free_udp_block(n), free_udp_block(n)
    argv = [sys.executable, "-m", "companion.cli", "sim", scenario, "--json", "--speed", f"{speed:g}",
            "--base-port", str(base), "--local-port-base", str(local), "--gcs-port", "0",
            "--mesh-listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--run-dir", str(run_dir),
            "--duration", f"{duration_s:g}", *extra]
    argv += sitl_param_args(FAST_CLIMB_ARDUPILOT if "ardupilot" in extra else FAST_CLIMB_PX4)
    child = ChildProcess(argv, "ptzcov-sim", run_dir.with_name(f"{run_dir.name}.log"), env={"COLUMNS": "160"})
    code = child.wait_exit(timeout_s, grace_s=20.0)  # on an overrun: the sim stops every child it started
    return code, "\n".join(child.snapshot()), child.log_path.read_text(errors="replace")
