"""The ArduPilot flavour's answer to a dead companion, and a swarm on lossy links everywhere."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from tests.e2e.conftest import run_sim
from tests.faults.conftest import R_AVOID, SCENARIO, horizontal, start_fault_swarm, stop_fault_swarm
from tests.harness import wait_until


@pytest.mark.timeout(180)
def test_ardupilot_stops_after_guid_timeout_and_stays_guided_when_its_companion_dies(tmp_path: Path) -> None:
    fs = start_fault_swarm(tmp_path / "run", autopilot="ardupilot", sitl_params=("WPNAV_SPEED_UP=500",))
    try:
        t_kill = fs.sim_time()
        fs.kill(1)
        tr = wait_until(lambda: (t := fs.truth(1))["guided_timeout_stop_t"] is not None and t, 15.0, 0.2,
                        message="ArduPilot's GUID_TIMEOUT stop")
        assert tr
        assert 2.9 <= tr["guided_timeout_stop_t"] - tr["last_setpoint_t"] <= 3.5, tr  # GUID_TIMEOUT = 3 s
        time.sleep(3.0)  # 6 simulated seconds: braked and holding
        rows = fs.tracer.since(t_kill)
        late = [row[0] for row in rows if row[0]["t"] > tr["guided_timeout_stop_t"] + 4.0]
        assert late and all(r["mode"] == "GUIDED" for r in late)  # stopped, still in GUIDED
        assert max(math.hypot(r["vx"], r["vy"]) for r in late) < 0.3
        assert min(horizontal(row[0], row[k]) for row in rows for k in (1, 2)) > R_AVOID
        assert {fs.truth(2)["behaviour"], fs.truth(3)["behaviour"]} == {"offboard"}  # the others fly on
    finally:
        stop_fault_swarm(fs)


@pytest.mark.timeout(200)
def test_20_percent_mavlink_loss_and_lossy_late_mesh_everywhere_still_reach_the_target(tmp_path: Path) -> None:
    data = run_sim(str(SCENARIO), tmp_path / "run", "--sitl-param", "COM_OBL_RC_ACT=5", "--mavlink-loss", "20",
                   "--mesh-loss", "20", "--mesh-latency-ms", "100", duration_s=150.0, n=3)
    assert data["reached_target"], data["final_coverage"]
    assert data["final_coverage"]["area"] >= 0.85
    assert data["violations"] == []  # no pair closer than r, no setpoint gap over 0.5 s, fence and band kept
    assert data["min_separation_m"]["horizontal"] > R_AVOID
    # the faults were really there: every companion logged its mesh fault injection
    for i in (1, 2, 3):
        assert "mesh faults injected" in (tmp_path / "run" / "logs" / f"drone-{i}.log").read_text()
