"""The ArduPilot flavour's answer to a dead companion and to a link blackout (one swarm, in file order), and a
swarm on lossy links everywhere."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.e2e.conftest import run_sim
from tests.faults.conftest import (
    R_AVOID,
    SCENARIO,
    FaultSwarm,
    events,
    horizontal,
    start_fault_swarm,
    stop_fault_swarm,
)
from tests.harness import wait_until


@pytest.fixture(scope="module")
def ardupilot(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FaultSwarm]:
    """Three ArduPilot drones covering; the tests below run in file order on it."""
    fs = start_fault_swarm(tmp_path_factory.mktemp("ardupilot") / "run", autopilot="ardupilot",
                           sitl_params=("WPNAV_SPEED_UP=500",))
    try:
        yield fs
    finally:
        stop_fault_swarm(fs)


@pytest.mark.timeout(180)
def test_ardupilot_stops_after_guid_timeout_and_stays_guided_when_its_companion_dies(ardupilot: FaultSwarm) -> None:
    fs = ardupilot
    t_kill = fs.sim_time()
    fs.kill(1)
    tr = wait_until(lambda: (t := fs.truth(1))["guided_timeout_stop_t"] is not None
                    and t["guided_timeout_stop_t"] > t_kill and t, 15.0, 0.2, message="ArduPilot's GUID_TIMEOUT stop")
    assert tr
    assert 2.9 <= tr["guided_timeout_stop_t"] - tr["last_setpoint_t"] <= 3.5, tr  # GUID_TIMEOUT = 3 s
    time.sleep(3.0)  # 6 simulated seconds: braked and holding
    rows = fs.tracer.since(t_kill)
    late = [row[0] for row in rows if row[0]["t"] > tr["guided_timeout_stop_t"] + 4.0]
    assert late and all(r["mode"] == "GUIDED" for r in late)  # stopped, still in GUIDED
    assert max(math.hypot(r["vx"], r["vy"]) for r in late) < 0.3
    assert min(horizontal(row[0], row[k]) for row in rows for k in (1, 2)) > R_AVOID
    assert {fs.truth(2)["behaviour"], fs.truth(3)["behaviour"]} == {"offboard"}  # the others fly on


@pytest.mark.timeout(180)
def test_ardupilot_link_blackout_stops_in_guided_and_the_companion_resumes_by_itself(ardupilot: FaultSwarm) -> None:
    """A 5 s blackout: ArduPilot's GUID_TIMEOUT (3 s) stops the drone and changes no mode (HEARTBEAT stays
    ACTIVE), so the companion sees no mode change: it pauses on the stale link and covers again by itself once
    the link is back (docs/safety.md). Drone 1's vehicle, its companion dead since the test above, hovers on."""
    fs, run = ardupilot, ardupilot.run_dir
    time.sleep(2.0)  # settle after the previous fault
    n_paused, n_resumed = len(events(run, 2, "paused")), len(events(run, 2, "resumed"))
    t0 = fs.sim_time()
    fs.cc.set_fault(1, blackout_s=5.0)
    tr = wait_until(lambda: (t := fs.truth(2))["guided_timeout_stop_t"] is not None and t, 15.0, 0.2,
                    message="ArduPilot's GUID_TIMEOUT stop")
    assert tr and tr["mode"] == "GUIDED" and tr["system_status"] == 4, tr  # no mode change, no failsafe
    wait_until(lambda: fs.sim_time() > t0 + 5.0, 10.0, 0.2)

    def resumed() -> bool:  # paused for the outage, then resumed (the record is flushed once a second)
        paused, back = events(run, 2, "paused")[n_paused:], events(run, 2, "resumed")[n_resumed:]
        return bool(paused and back and back[-1]["t"] > paused[-1]["t"])

    wait_until(resumed, 20.0, 0.2, message="drone 2 resumed after the blackout")
    wait_until(lambda: fs.mode(2) == "coverage", 5.0, 0.2)  # its next status (published once a second)
    reasons = [e["detail"] for e in events(run, 2, "paused")[n_paused:]]
    assert any(r in ("telemetry stale", "autopilot link lost") for r in reasons), reasons
    states = [e["detail"] for e in events(run, 2, "state") if e["t"] > 0]
    assert not [d for d in states if d.startswith(("taken_over", "autopilot_failsafe"))], states
    rows = fs.tracer.since(t0)
    assert all(r[1]["mode"] == "GUIDED" for r in rows)  # it never left GUIDED
    assert t0 + 2.9 <= tr["guided_timeout_stop_t"] <= t0 + 5.0, (t0, tr)  # it stopped during the outage
    assert min(horizontal(r[a], r[b]) for r in rows for a, b in ((0, 1), (0, 2), (1, 2))) > R_AVOID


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
