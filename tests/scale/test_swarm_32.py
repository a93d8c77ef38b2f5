"""32 drones in one ``ptzcov sim`` (shortened): every companion reaches coverage and ticks, and nothing is
unsafe — no setpoint gap over 0.5 s, no invariant violation. Performance targets (≥ 95 % of the nominal
tick rate, ≤ 0.2 s gaps, CPU) belong to ``bench/swarm``; this test must hold on a loaded 2-core CI machine."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.e2e.conftest import free_tcp_port, free_udp_block

# Part of the default run (and so of CI) since issue 9 cut the companion's cost; `pytest -m scale` runs it alone.
pytestmark = [pytest.mark.integration, pytest.mark.scale]

ROOT = Path(__file__).resolve().parents[2]
DRONES = 32
SIM_S = 30.0  # simulated seconds after the start command: take-off to 15–23 m, then coverage
#: every process on a clock at half speed: the swarm's CPU demand halves, so the safety checks hold on a loaded
#: 2-core CI machine (real time is bench/swarm's job); the setpoint gaps are in simulated seconds
SPEED = 0.5


def _grid_scenario(n: int) -> str:
    spec = importlib.util.spec_from_file_location("bench_swarm_scenario", ROOT / "bench" / "swarm" / "scenario.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return str(module.grid_scenario(n, altitude_m=15.0))


def _run_sim(scenario: Path, run_dir: Path, timeout_s: float) -> dict[str, Any]:
    argv = [sys.executable, "-m", "companion.cli", "sim", str(scenario), "--json", "--no-stop",
            "--duration", f"{SIM_S:g}", "--speed", f"{SPEED:g}", "--base-port", str(free_udp_block(DRONES)),
            "--local-port-base", str(free_udp_block(DRONES)), "--gcs-port", "0",
            "--mesh-listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--run-dir", str(run_dir),
            "--sitl-param", "MPC_TKO_SPEED=3"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            env={**os.environ, "COLUMNS": "160", "OPENBLAS_NUM_THREADS": "1"})
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)  # the sim stops every child it started, by pid
        try:
            out, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        raise AssertionError(f"ptzcov sim with {DRONES} drones overran {timeout_s:g} s: {err[-2000:]}") from None
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, f"ptzcov sim failed ({proc.returncode}): {err[-3000:]}"
    return dict(json.loads(out))


def _covering_ticks(record: Path) -> list[float]:
    ticks = []
    for line in record.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue  # a torn last line
        if rec.get("type") == "tick":
            ticks.append(float(rec["t"]))
    return ticks


@pytest.mark.timeout(230)
def test_32_drone_swarm_covers_safely(tmp_path: Path) -> None:
    scenario = tmp_path / "grid-32.toml"
    scenario.write_text(_grid_scenario(DRONES), encoding="utf-8")
    summary = _run_sim(scenario, tmp_path / "run", timeout_s=190.0)

    drones = summary["drones"]
    assert len(drones) == DRONES
    assert summary["violations"] == [], summary["violations"]
    for d in drones:
        assert d["state"] in ("coverage", "paused"), (d["id"], d["state"])  # paused: inputs stale, holding
        assert d["max_setpoint_gap_s"] <= 0.5, (d["id"], d["max_setpoint_gap_s"])
        assert d["tick_rate_hz"] > 0.0, d["id"]
    # every companion ran its controller (stalls between ticks are the bench's business: the setpoint
    # stream above is what keeps the vehicles safe)
    for d in drones:
        ticks = _covering_ticks(tmp_path / "run" / "records" / f"drone-{d['id']}.jsonl")
        assert len(ticks) >= 20, (d["id"], len(ticks))
