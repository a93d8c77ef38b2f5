"""32 drones in one ``ptzcov sim`` (shortened): every companion reaches coverage and ticks, and nothing is
unsafe — no setpoint gap over 0.5 s, no invariant violation. Performance targets (≥ 95 % of the nominal
tick rate, ≤ 0.2 s gaps, CPU) belong to ``bench/swarm``; this test must hold on a loaded 2-core CI machine."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from tests.e2e.conftest import run_sim

# Part of the default run (and so of CI) since issue 9 cut the companion's cost; `pytest -m scale` runs it alone.
pytestmark = [pytest.mark.scale, pytest.mark.alone]

ROOT = Path(__file__).resolve().parents[2]
DRONES = 32
SIM_S = 15.0  # simulated seconds after the start command: take-off to 15–23 m (at 5 m/s, ~4 s), then coverage
#: every process on a clock at half speed: the swarm's CPU demand halves, so the safety checks hold on a loaded
#: 2-core CI machine (real time is bench/swarm's job); the setpoint gaps are in simulated seconds
SPEED = 0.5


def _grid_scenario(n: int) -> str:
    spec = importlib.util.spec_from_file_location("bench_swarm_scenario", ROOT / "bench" / "swarm" / "scenario.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return str(module.grid_scenario(n, altitude_m=15.0))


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
    summary = run_sim(str(scenario), tmp_path / "run", "--no-stop", duration_s=SIM_S, timeout_s=190.0, speed=SPEED,
                      n=DRONES)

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
