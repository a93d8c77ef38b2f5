"""Issue 8's faults on one running swarm (3 PX4 drones, COM_OBL_RC_ACT = 5), one after the other, each
witnessed by the vehicle model's truth and the companions' flight records: a stuck gimbal (from take-off,
drone 2), a 5 s autopilot-link blackout that leaves drone 3 in PX4's failsafe Hold until the operator's
start (issue 21 item 6), a companion killed with SIGKILL and restarted (drone 1), GPS loss (drone 2). The
tests share the swarm and run in file order."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.faults.conftest import (
    R_AVOID,
    FaultSwarm,
    coverage_by,
    events,
    horizontal,
    records,
    start_fault_swarm,
    stop_fault_swarm,
    ticks,
    ticks_on_wall_clock,
)
from tests.harness import wait_until

pytestmark = pytest.mark.timeout(240)
#: the mesh lease of ptzcov sim's companions and router (wall s)
LEASE_S = 2.0


@pytest.fixture(scope="module")
def swarm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FaultSwarm]:
    def stick_gimbal_2(cc: object) -> None:
        cc.set_fault(1, gimbal_stuck=True)  # type: ignore[attr-defined]

    fs = start_fault_swarm(tmp_path_factory.mktemp("faults") / "run", after_start=stick_gimbal_2)
    try:
        yield fs
    finally:
        stop_fault_swarm(fs)


def _paused(run: Path, drone: int) -> list[str]:
    return [e["detail"] for e in events(run, drone, "paused")]


def test_stuck_gimbal_is_noticed_reported_and_the_drone_covers_with_the_rest(swarm: FaultSwarm) -> None:
    run = swarm.run_dir
    found = wait_until(lambda: events(run, 2, "gimbal_stuck"), 40.0, 0.2, message="drone 2 to notice its stuck gimbal")
    detail = found[0]["detail"]
    assert detail.split(" not following")[0] in ("pan", "tilt", "pan, tilt"), detail
    assert detail.endswith("x, y, z"), detail  # what it can still move
    wait_until(lambda: swarm.swarm.drones[2].link.get("gimbal_stuck") == 1.0, 10.0, 0.2, message="gimbal_stuck in the status")
    # the model's gimbal never moved; the companion stopped commanding the stuck axes and kept flying
    joints = {tuple(round(v, 3) for v in row[1]["gimbal_joints_deg"].values()) for row in swarm.tracer.since(0.0)}
    assert len(joints) == 1, joints
    after = wait_until(lambda: [t for t in ticks(run, 2) if t["t"] > found[0]["t"]][10:], 10.0, 0.2, message="drone 2 ticks after the notice")
    for ev in events(run, 2, "gimbal_stuck"):  # from each notice on, no rate for the axes it names
        axes = [k for k, name in ((4, "pan"), (5, "tilt")) if name in ev["detail"].split(" not following")[0]]
        assert all(t["cmd"][k] == 0.0 for t in ticks(run, 2) if t["t"] > ev["t"] for k in axes)
    assert max(math.hypot(t["cmd"][0], t["cmd"][1]) for t in after) > 0.05
    assert swarm.mode(2) == "coverage"
    # drones 1 and 3 drive their gimbals normally: nothing stuck there
    assert not events(run, 1, "gimbal_stuck") and not events(run, 3, "gimbal_stuck")


def _status_json(swarm: FaultSwarm) -> dict[int, dict[str, Any]]:
    """``ptzcov status --json`` against the swarm's mesh, as an operator runs it: drone id -> its row."""
    argv = [sys.executable, "-m", "companion.cli", "status", "--json", "--mesh", swarm.swarm.o.mesh_listen,
            "--swarm", "sim"]
    res = subprocess.run(argv, capture_output=True, text=True, timeout=40.0)
    return {int(d["id"]): d for d in json.loads(res.stdout)["drones"]} if res.returncode == 0 else {}


def test_link_blackout_px4_failsafe_hold_stays_until_start_and_the_others_keep_away(swarm: FaultSwarm) -> None:
    """A 5 s blackout: PX4 goes to its offboard-loss Hold (HEARTBEAT CRITICAL) and stays there. The companion
    reports ``autopilot_failsafe`` with the mode, never commands it again on its own, keeps publishing its
    fresh position (its neighbours avoid it), and covers again after the operator's ``start``."""
    run = swarm.run_dir
    others_paused = {i: len(_paused(run, i)) for i in (1, 2)}
    t0 = swarm.sim_time()
    swarm.cc.set_fault(2, blackout_s=5.0)
    wait_until(lambda: swarm.truth(3)["mode"] == "AUTO.LOITER", 15.0, 0.2, message="PX4's offboard-loss Hold on drone 3")
    assert swarm.truth(3)["system_status"] == 5  # MAV_STATE_CRITICAL: its own failsafe
    wait_until(lambda: swarm.sim_time() > t0 + 5.0 and swarm.mode(3) == "autopilot_failsafe", 20.0, 0.2,
               message=lambda: f"drone 3 reporting autopilot_failsafe (mode {swarm.mode(3)})")
    wait_until(lambda: [e for e in events(run, 3, "state") if e["detail"].startswith("autopilot_failsafe")], 10.0,
               0.2, message="drone 3's record: autopilot_failsafe")  # the record is flushed once a second
    t_back = swarm.sim_time()
    time.sleep(4.0)  # 8 simulated seconds: it must not take the drone back, nor stream, on its own
    tr = swarm.truth(3)
    assert tr["mode"] == "AUTO.LOITER" and tr["system_status"] == 5, tr["mode"]
    assert tr["setpoint_age_s"] > 6.0, tr["setpoint_age_s"]  # no setpoint since the outage
    assert swarm.mode(3) == "autopilot_failsafe"
    failsafe = [e for e in events(run, 3, "state") if e["detail"].startswith("autopilot_failsafe")]
    assert "AUTO_LOITER" in failsafe[-1]["detail"], failsafe[-1]
    assert not [e for e in events(run, 3) if e["event"] == "control"]  # no taking control back
    assert not [t for t in ticks(run, 3) if t["t"] > failsafe[-1]["t"] + 0.3]  # no control tick since
    reasons = _paused(run, 3)
    assert any(r in ("telemetry stale", "autopilot link lost") for r in reasons), reasons  # it reported the outage
    # it keeps publishing its fresh position, so its neighbours keep avoiding it
    row = wait_until(lambda: _status_json(swarm).get(3), 20.0, 0.5, message="drone 3 in ptzcov status")
    assert row is not None
    assert row["mode"] == "autopilot_failsafe" and row["state_age_s"] is not None and row["state_age_s"] < 1.5, row
    assert math.hypot(row["x"] - tr["x"], row["y"] - tr["y"]) < 3.0, (row, tr)
    rows = swarm.tracer.since(t0)
    held = [r[2] for r in rows if r[2]["mode"] == "AUTO.LOITER" and r[2]["t"] > t_back]
    assert held and max(math.hypot(h["vx"], h["vy"]) for h in held) < 0.5  # it holds where it is
    assert all(r[k]["behaviour"] == "offboard" for r in rows for k in (0, 1))  # the others fly on, undisturbed
    assert {i: len(_paused(run, i)) for i in (1, 2)} == others_paused
    assert min(horizontal(r[a], r[b]) for r in rows for a, b in ((0, 1), (0, 2), (1, 2))) > R_AVOID
    # the operator's start hands it back to the swarm
    res = swarm.swarm.op.command("start", 3, timeout_s=10.0)
    assert res.acks[3].accepted, res
    wait_until(lambda: swarm.truth(3)["behaviour"] == "offboard", 15.0, 0.2, message="drone 3 back in OFFBOARD")
    wait_until(lambda: swarm.mode(3) == "coverage", 15.0, 0.2, message="drone 3 covering again")


def test_sigkilled_companion_its_vehicle_holds_the_others_respread_and_it_rejoins(swarm: FaultSwarm) -> None:
    run = swarm.run_dir
    time.sleep(3.0)  # settle after the previous fault
    t_kill, kill_unix = swarm.sim_time(), time.time()
    swarm.kill(1)
    wait_until(lambda: swarm.truth(1)["mode"] == "AUTO.LOITER", 10.0, 0.2, message="PX4 Hold after COM_OF_LOSS_T")
    tr = swarm.truth(1)
    assert tr["failsafe"] == "offboard lost"
    assert 0.9 <= tr["mode_since"] - tr["last_setpoint_t"] <= 1.5, tr  # COM_OF_LOSS_T = 1 s
    time.sleep(6.0)  # 12 simulated seconds without drone 1's companion
    rows = swarm.tracer.since(t_kill)
    # the vehicle holds where it was
    late = [row[0] for row in rows if row[0]["t"] > tr["mode_since"] + 2.0]
    assert late and max(math.hypot(r["vx"], r["vy"]) for r in late) < 0.3
    # the others keep clear of it, and re-spread over what it no longer covers
    assert min(horizontal(row[0], row[k]) for row in rows for k in (1, 2)) > R_AVOID
    before, after = coverage_by(rows[0], (2, 3)), coverage_by(rows[-1], (2, 3))
    assert after > before + 0.02, (before, after)
    # ... having dropped it from coverage within the mesh lease (2 s): no survivor's tick used drone 1's
    # footprint later than that after the kill (record times put on the wall clock)
    counted_before = False
    for i in (2, 3):
        at = ticks_on_wall_clock(run, i)
        assert at[-1][0] > kill_unix + 4.0  # it kept covering meanwhile
        counted_before |= any(1 in t["coverage"] for u, t in at if u < kill_unix)
        late_use = [round(u - kill_unix, 2) for u, t in at if 1 in t["coverage"] and u > kill_unix + LEASE_S]
        assert not late_use, (i, late_use)
    assert counted_before  # the check above is about something that was there
    # restarted, it comes back ready; the operator's start puts it back into the swarm
    swarm.restart(1)
    wait_until(lambda: swarm.mode(1) == "idle", 45.0, 0.2, message="the restarted companion ready")
    t_back = swarm.sim_time()
    res = swarm.swarm.op.command("start", 1, timeout_s=10.0)
    assert res.acks[1].accepted, res
    wait_until(lambda: swarm.truth(1)["behaviour"] == "offboard", 15.0, 0.2, message="drone 1 back in OFFBOARD")
    wait_until(lambda: swarm.mode(1) == "coverage", 15.0, 0.2, message="drone 1 covering again")
    time.sleep(2.0)
    recs = records(run, 1)  # appended: the restarted companion's header, then its ticks
    headers = [k for k, r in enumerate(recs) if r["type"] == "header"]
    assert len(headers) == 2 and sum(r["type"] == "tick" for r in recs[headers[1]:]) > 10
    assert any(1 in t["coverage"] for i in (2, 3) for t in ticks(run, i)[-20:]), "drone 1 not counted again"
    rows = swarm.tracer.since(t_back)
    assert min(horizontal(row[a], row[b]) for row in rows for a, b in ((0, 1), (0, 2), (1, 2))) > R_AVOID


def test_gps_loss_the_drone_holds_and_the_others_keep_away_from_its_last_position(swarm: FaultSwarm) -> None:
    run = swarm.run_dir
    t0 = swarm.sim_time()
    last_known = swarm.truth(2)
    swarm.cc.set_fault(1, gps_loss=True)
    wait_until(lambda: "telemetry stale" in _paused(run, 2), 10.0, 0.2, message="drone 2 pausing on its stale position")
    paused_at = [e["t"] for e in events(run, 2, "paused") if e["detail"] == "telemetry stale"][-1]
    wait_until(lambda: swarm.truth(2)["mode"] == "AUTO.LAND", 10.0, 0.2, message="the autopilot's own GPS-loss landing")
    time.sleep(5.0)
    rows = swarm.tracer.since(t0)
    # it held: the companion stopped commanding motion at once (no control tick after the pause), and the
    # vehicle did not wander off horizontally before its autopilot landed it
    assert not [t for t in ticks(run, 2) if t["t"] > paused_at]
    assert max(horizontal(row[1], last_known) for row in rows) < 5.0
    # its neighbours stopped counting it (it publishes no state without a fresh position) and keep their
    # distance from where it was last known
    for i in (1, 3):
        assert not [t for t in ticks(run, i)[-20:] if 2 in t["coverage"]], i
    assert min(horizontal(last_known, row[k]) for row in rows for k in (0, 2)) > R_AVOID
    assert {swarm.truth(1)["behaviour"], swarm.truth(3)["behaviour"]} == {"offboard"}
