"""Issue 7's operator behaviours on a running ``ptzcov sim`` (3 PX4 drones), driven only from outside: the
operator CLI as real subprocesses, a pilot's mode change through the vehicle model, and the truth and flight
records as the witnesses. One sim serves the whole module; the tests run in file order (land/RTL last)."""

from __future__ import annotations

import math
import subprocess
import time

import pytest

from tests.faults.conftest import R_AVOID, SimProcess, events, horizontal, ticks
from tests.harness import wait_until

pytestmark = pytest.mark.timeout(240)


def test_status_shows_every_drone_of_the_running_sim(sim_process: SimProcess) -> None:
    sim = sim_process
    rows = sim.status()
    truths = {i: sim.cc.truth(i - 1) for i in (1, 2, 3)}
    assert sorted(rows) == [1, 2, 3]
    for i, row in rows.items():
        assert row["alive"] and row["mode"] == "coverage", row
        # the position it shows is where the vehicle is (it moves at most 5 m/s while status gathers)
        assert math.hypot(row["x"] - truths[i]["x"], row["y"] - truths[i]["y"]) < 15.0, (row, truths[i])
        assert row["footprint_area_m2"] > 0 and row["link"]["connected"] == 1.0
    table = sim.ptzcov("status")
    assert table.returncode == 0
    lines = [ln for ln in table.stdout.splitlines() if "coverage" in ln]
    assert len(lines) == 3, table.stdout


def test_hold_is_acknowledged_and_holds_then_start_resumes(sim_process: SimProcess) -> None:
    sim = sim_process
    res = sim.ptzcov("hold", "--drone", "1")
    assert res.returncode == 0 and "accepted" in res.stdout, res.stdout + res.stderr
    wait_until(lambda: sim.cc.truth(0)["mode"] == "AUTO.LOITER", 10.0, 0.2, message="drone 1 in Hold")
    t_hold = sim.sim_time()
    time.sleep(1.0)  # let it brake
    a = sim.cc.truth(0)
    time.sleep(1.5)
    b = sim.cc.truth(0)
    assert b["mode"] == "AUTO.LOITER" and horizontal(a, b) < 0.5 and abs(a["z"] - b["z"]) < 0.5, (a, b)
    assert sim.status()[1]["mode"] == "hold"
    assert sim.cc.truth(1)["behaviour"] == "offboard" and sim.cc.truth(2)["behaviour"] == "offboard"
    res = sim.ptzcov("start", "--drone", "1")
    assert res.returncode == 0 and "accepted" in res.stdout, res.stdout + res.stderr
    wait_until(lambda: sim.cc.truth(0)["behaviour"] == "offboard", 15.0, 0.2, message="drone 1 back in OFFBOARD")
    wait_until(lambda: sim.status().get(1, {}).get("mode") == "coverage", 20.0, 0.2, message="drone 1 covering again")
    assert any(e["detail"].startswith("holding") for e in events(sim.run_dir, 1, "state"))
    assert sim.sim_time() > t_hold


def test_pilot_takeover_takes_the_drone_out_until_the_operator_starts_it(sim_process: SimProcess) -> None:
    sim = sim_process
    res = sim.cc.pilot_mode(0, "POSCTL")
    assert res["result"] == 0, res
    t_over = sim.sim_time()
    wait_until(lambda: sim.status().get(1, {}).get("mode") == "taken_over", 15.0, 0.2, message="drone 1 taken over")
    time.sleep(4.0)  # 8 simulated seconds: it must not switch back, nor stream, on its own
    tr = sim.cc.truth(0)
    assert tr["mode"] == "POSCTL", tr["mode"]
    assert tr["setpoint_age_s"] > 5.0, tr["setpoint_age_s"]  # the companion stopped commanding it
    window = sim.rows_since(t_over)
    assert all(row[0]["mode"] == "POSCTL" for row in window[5:])
    # the others keep clear of it (it is an obstacle now) and keep covering
    assert min(horizontal(row[0], row[k]) for row in window for k in (1, 2)) > R_AVOID
    assert {sim.cc.truth(k)["behaviour"] for k in (1, 2)} == {"offboard"}
    taken = [e for e in events(sim.run_dir, 1, "state") if e["detail"].startswith("taken_over")]
    assert taken and "POSCTL" in taken[-1]["detail"]
    # no control tick of drone 1 between the takeover and now
    assert not [t for t in ticks(sim.run_dir, 1) if t["t"] > taken[-1]["t"] + 0.3]
    res = sim.ptzcov("start", "--drone", "1")
    assert res.returncode == 0 and "accepted" in res.stdout, res.stdout + res.stderr
    wait_until(lambda: sim.cc.truth(0)["behaviour"] == "offboard", 15.0, 0.2, message="drone 1 back in OFFBOARD")
    wait_until(lambda: sim.status().get(1, {}).get("mode") == "coverage", 20.0, 0.2, message="drone 1 covering again")


def test_a_pilots_hold_during_a_link_outage_is_a_takeover_never_overridden(sim_process: SimProcess) -> None:
    """The link to drone 2 drops for 3 s and its pilot selects Hold meanwhile (before PX4's COM_OF_LOSS_T):
    when the link is back the companion sees Hold with HEARTBEAT ACTIVE, a takeover. It stops commanding and
    leaves the drone in Hold until the operator's start, however soon after the outage the Hold came."""
    sim = sim_process
    sim.cc.set_fault(1, blackout_s=3.0)
    res = sim.cc.pilot_mode(1, "AUTO.LOITER")
    assert res["result"] == 0, res
    t_hold = sim.sim_time()
    assert sim.cc.truth(1)["system_status"] == 4  # MAV_STATE_ACTIVE: a pilot's mode, not a failsafe
    wait_until(lambda: sim.status().get(2, {}).get("mode") == "taken_over", 20.0, 0.2,
               message=lambda: f"drone 2 taken over (status {sim.status().get(2, {}).get('mode')})")
    time.sleep(3.0)  # 6 simulated seconds: never taken back
    tr = sim.cc.truth(1)
    assert tr["mode"] == "AUTO.LOITER" and tr["setpoint_age_s"] > 5.0, (tr["mode"], tr["setpoint_age_s"])
    assert all(row[1]["mode"] == "AUTO.LOITER" for row in sim.rows_since(t_hold + 0.5))
    taken = [e for e in events(sim.run_dir, 2, "state") if e["detail"].startswith("taken_over")]
    assert taken and "AUTO_LOITER" in taken[-1]["detail"], taken
    assert not [e for e in events(sim.run_dir, 2) if e["event"] == "control"]
    assert sim.status()[2]["mode"] == "taken_over"
    res = sim.ptzcov("start", "--drone", "2")
    assert res.returncode == 0 and "accepted" in res.stdout, res.stdout + res.stderr
    wait_until(lambda: sim.cc.truth(1)["behaviour"] == "offboard", 15.0, 0.2, message="drone 2 back in OFFBOARD")
    wait_until(lambda: sim.status().get(2, {}).get("mode") == "coverage", 20.0, 0.2, message="drone 2 covering again")


def test_land_and_rtl_are_acknowledged_and_staggered_in_altitude(sim_process: SimProcess) -> None:
    sim = sim_process
    t_cmd = sim.sim_time()
    land, rtl = _parallel(sim, ("land", "--drone", "1", "--drone", "2"), ("rtl", "--drone", "3"))
    assert land.returncode == 0 and land.stdout.count("accepted") == 2, land.stdout + land.stderr
    assert rtl.returncode == 0 and "accepted" in rtl.stdout, rtl.stdout + rtl.stderr
    home_3 = (30.0, -10.0)  # drone 3's spawn point, its RTL home

    def done() -> bool:
        t3 = sim.cc.truth(2)
        back = t3["landed"] or (t3["mode"] == "AUTO.RTL" and math.hypot(t3["x"] - home_3[0], t3["y"] - home_3[1]) < 3)
        return back and sim.cc.truth(0)["landed"] and sim.cc.truth(1)["landed"]

    wait_until(done, 120.0, 0.5, message="drones 1, 2 landed and drone 3 home")
    rows = sim.rows_since(t_cmd)
    # each drone went to its own altitude (base 20 m + 5 m per rank; RTL above RTL_RETURN_ALT = 30 m) before
    # its autopilot took over
    expected = {0: ("AUTO.LAND", 20.0), 1: ("AUTO.LAND", 25.0), 2: ("AUTO.RTL", 40.0)}
    for k, (mode, alt) in expected.items():
        handover = next(row[k] for row in rows if row[k]["mode"] == mode)
        assert abs(handover["z"] - alt) < 1.5, (k, handover)
    # once the autopilots have control no two drones are ever above one another within 5 m of height
    for row in rows:
        for a in range(3):
            for b in range(a + 1, 3):
                if row[a]["landed"] or row[b]["landed"]:
                    continue
                assert horizontal(row[a], row[b]) > R_AVOID or abs(row[a]["z"] - row[b]["z"]) > 3.0, row
    for i, end in ((1, "landing"), (2, "landing"), (3, "returning")):
        states = [e["detail"].split()[0] for e in events(sim.run_dir, i, "state") if e["t"] > 0]
        assert "staggering" in states and end in states, (i, states)


def _parallel(sim: SimProcess, *commands: tuple[str, ...]) -> list[subprocess.CompletedProcess[str]]:
    """Run operator commands at the same time (threads around ``sim.ptzcov``)."""
    import concurrent.futures

    with concurrent.futures.ThreadPoolExecutor(len(commands)) as pool:
        return list(pool.map(lambda a: sim.ptzcov(*a), commands))
