"""Land, RTL, auto-disarm, GCS/data-link failsafes, geofence, several instances, GCS link, truth file."""

from __future__ import annotations

import itertools
import json
import math
import signal
import socket
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from companion.sim.procs import free_udp_block
from sitl_mock.control import ControlClient
from tests.harness import VehicleModel, start_vehicle_model, wait_until
from tests.sitl_mock.integration.mav import MavClient

pytestmark = pytest.mark.timeout(90)
ACCEPTED = 0


def _airborne(c: MavClient, cc: ControlClient, autopilot: str, alt: float) -> None:
    if autopilot == "ardupilot":
        assert c.command(176, 1, 4).result == ACCEPTED
    assert c.command(400, 1).result == ACCEPTED
    if autopilot == "px4":
        assert c.command(22, math.nan, 0, 0, math.nan, math.nan, math.nan, 488.0 + alt).result == ACCEPTED
    else:
        assert c.command(22, 0, 0, 0, 0, 0, 0, alt).result == ACCEPTED
    wait_until(lambda: cc.truth(0)["z"] > alt - 0.3, 15.0)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_rtl_returns_home_and_lands_then_disarms(vehicle_models: Callable[..., VehicleModel],
                                                 mav_factory: Callable[..., MavClient], autopilot: str) -> None:
    alt_param = "RTL_RETURN_ALT=8" if autopilot == "px4" else "RTL_ALT=800"
    sp = vehicle_models(autopilot=autopilot, extra=["--speed", "8", "--param", alt_param])
    c = mav_factory(sp.ports[0])
    c.wait_heartbeat()
    with ControlClient(sp.control_port) as cc:
        _airborne(c, cc, autopilot, 5.0)
        if autopilot == "ardupilot":  # fly away in GUIDED with a position target
            c.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0x0DF8, 20, 10, -5, 0, 0, 0, 0, 0, 0, 0, 0)
        else:
            streamer = c.stream(20, 10, -5, 0, 0, 0, 0, 0, 0, 0, 0, type_mask=0x0DF8)
            time.sleep(0.1)
            assert c.command(176, 129, 6, 0).result == ACCEPTED
        wait_until(lambda: math.dist(cc.truth(0)["local_ned"], (20, 10, -5)) < 0.5, 10.0)
        assert c.command(20).result == ACCEPTED
        if autopilot == "px4":
            streamer.stop()
        wait_until(lambda: cc.truth(0)["z"] > 7.5, 10.0)  # climbs to the RTL altitude first
        wait_until(lambda: cc.truth(0)["landed"], 20.0)
        ned = cc.truth(0)["local_ned"]
        assert math.hypot(ned[0], ned[1]) < 1.0  # at home
        wait_until(lambda: not cc.truth(0)["armed"], 10.0)


def test_px4_land_and_preflight_auto_disarm(vehicle_models: Callable[..., VehicleModel],
                                            mav_factory: Callable[..., MavClient]) -> None:
    sp = vehicle_models(autopilot="px4", extra=["--speed", "8"])
    c = mav_factory(sp.ports[0])
    c.wait_heartbeat()
    with ControlClient(sp.control_port) as cc:
        assert c.command(400, 1).result == ACCEPTED
        t0 = time.monotonic()
        wait_until(lambda: not cc.truth(0)["armed"], 5.0)  # COM_DISARM_PRFLT = 10 s sim
        assert 1.0 < (time.monotonic() - t0) * 8 < 14.0
        _airborne(c, cc, "px4", 4.0)
        assert c.command(21).result == ACCEPTED
        assert cc.truth(0)["mode"] == "AUTO.LAND"
        assert c.recv("EXTENDED_SYS_STATE", 3, lambda m: m.landed_state == 4) is not None  # LANDING
        wait_until(lambda: cc.truth(0)["landed"], 15.0)
        wait_until(lambda: not cc.truth(0)["armed"], 3.0)


def test_ardupilot_gcs_failsafe_and_px4_geofence(vehicle_models: Callable[..., VehicleModel],
                                                mav_factory: Callable[..., MavClient]) -> None:
    # SYSID_MYGCS: only heartbeats of that system count as the ground station's (our client is 245)
    sp = vehicle_models(autopilot="ardupilot", extra=["--speed", "5", "--param", "FS_GCS_ENABLE=5",
                                                      "--param", "SYSID_MYGCS=245"])
    c = mav_factory(sp.ports[0])
    c.wait_heartbeat()
    with ControlClient(sp.control_port) as cc:
        c.mav.heartbeat_send(6, 8, 0, 0, 0)  # a ground station is there ...
        _airborne(c, cc, "ardupilot", 5.0)
        # ... and then silent: FS_GCS_TIMEOUT = 5 s sim -> LAND
        wait_until(lambda: cc.truth(0)["mode"] == "LAND", 4.0)
        assert cc.truth(0)["failsafe"] == "GCS lost"
    sp2 = vehicle_models(autopilot="px4", extra=["--speed", "5", "--param", "GF_MAX_HOR_DIST=15", "--param",
                                               "GF_ACTION=2"])
    c2 = mav_factory(sp2.ports[0])
    c2.wait_heartbeat()
    with ControlClient(sp2.control_port) as cc:
        _airborne(c2, cc, "px4", 4.0)
        with c2.stream(0, 0, 0, 5.0, 0, 0, 0, 0, 0, 0, 0):
            time.sleep(0.1)
            assert c2.command(176, 129, 6, 0).result == ACCEPTED
            wait_until(lambda: cc.truth(0)["mode"] != "OFFBOARD", 8.0, 0.02)
        tr = cc.truth(0)
        assert tr["mode"] == "AUTO.LOITER" and tr["failsafe"] == "geofence"
        assert 14.0 < tr["local_ned"][0] < 22.0


def _count_ids(sock: socket.socket, seconds: float) -> dict[int, int]:
    """MAVLink 2 message ids of the datagrams arriving on ``sock`` for ``seconds`` (bounded)."""
    counts: dict[int, int] = {}
    sock.settimeout(0.02)
    deadline = time.monotonic() + seconds
    for _ in range(100_000):
        if time.monotonic() >= deadline:
            break
        try:
            data = sock.recv(2048)
        except TimeoutError:
            continue
        if len(data) >= 10 and data[0] == 0xFD:
            mid = int.from_bytes(data[7:10], "little")
            counts[mid] = counts.get(mid, 0) + 1
    return counts


def test_message_intervals_and_sequence_numbers_are_per_link(mav_factory: Callable[..., MavClient]) -> None:
    """As PX4 and ArduPilot keep rates and sequence numbers per MAVLink instance: a stream turned off on one
    link (the companion's) still goes to the other (the ground station's), and leaves no gap in the
    sequence numbers the first one sees."""
    local_position = 32
    gcs_port = free_udp_block(1)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", gcs_port))
    sp = start_vehicle_model(autopilot="px4", extra=["--gcs-port", str(gcs_port),
                                            "--gcs-local-port-base", str(free_udp_block(1))])
    try:
        c = mav_factory(sp.ports[0])
        c.wait_heartbeat()
        assert c.command(511, local_position, -1).result == ACCEPTED  # MAV_CMD_SET_MESSAGE_INTERVAL: off
        time.sleep(0.3)
        c.drain()
        _count_ids(gcs, 0.2)  # the backlog since start-up
        seqs = []
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            m = c.conn.recv_match(blocking=True, timeout=0.1)
            if m is not None and m.get_srcComponent() == 1:
                assert m.get_type() != "LOCAL_POSITION_NED"  # off on this link ...
                seqs.append(m.get_seq())
        assert _count_ids(gcs, 1.5).get(local_position, 0) >= 10  # ... still 10 Hz on the ground station's
        # and each link counts its own sequence numbers: what only the other link gets leaves no gap here
        assert len(seqs) > 20 and all((b - a) & 0xFF == 1 for a, b in itertools.pairwise(seqs))
    finally:
        gcs.close()
        sp.stop()


def test_instances_ports_gcs_link_truth_and_sigterm(tmp_path: Path) -> None:
    gcs_port = free_udp_block(1)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", gcs_port))
    gcs.settimeout(0.5)
    truth = tmp_path / "truth.jsonl"
    gcs_local = free_udp_block(1)
    sp = start_vehicle_model(instances=3, autopilot="px4",
                    extra=["--spawn", "0,0;30,0;0,-40", "--truth", str(truth), "--gcs-port", str(gcs_port),
                           "--gcs-local-port-base", str(gcs_local), "--home", "-35.36,149.16,580"])
    try:
        assert "instances=3" in sp.ready_line
        sysids: set[int] = set()
        t_end = time.monotonic() + 5
        while time.monotonic() < t_end and len(sysids) < 3:
            try:
                data, addr = gcs.recvfrom(2048)
            except TimeoutError:
                continue
            sysids.add(data[5])
            assert addr[1] in (gcs_local, gcs_local + 1, gcs_local + 2)
        assert sysids == {1, 2, 3}
        with ControlClient(sp.control_port) as cc:
            t2 = cc.truth(2)
            assert t2["sysid"] == 3 and t2["x"] == pytest.approx(0.0) and t2["y"] == pytest.approx(-40.0)
            assert t2["lat"] < -35.36  # 40 m south of the origin
            assert cc.truth(1)["x"] == pytest.approx(30.0)
        time.sleep(0.5)
    finally:
        gcs.close()
        sp.proc.send_signal(signal.SIGTERM)
        rc = sp.proc.wait(timeout=5)
        sp.stop()
    assert rc == 0
    records = [json.loads(line) for line in truth.read_text().splitlines()]
    assert {r["instance"] for r in records} == {0, 1, 2}
    assert all(r["z"] == 0.0 for r in records)


def test_px4_data_link_loss_holds_com_fail_act_t_then_returns_and_offboard_loss_is_not_delayed(
        vehicle_models: Callable[..., VehicleModel], mav_factory: Callable[..., MavClient]) -> None:
    """PX4's failsafe framework (issue 21 item 8, docs/safety.md): with NAV_DLL_ACT = 2 a lost ground station
    (MAV_TYPE_GCS heartbeats) gives Hold for COM_FAIL_ACT_T, at system_status CRITICAL, then Return; the
    offboard-loss fallback acts COM_OF_LOSS_T after the last setpoint, with no such delay."""
    import threading

    speed = 5.0
    sp = vehicle_models(autopilot="px4", extra=["--speed", f"{speed:g}", "--param", "NAV_DLL_ACT=2",
                                                "--param", "COM_OBL_RC_ACT=5"])
    c = mav_factory(sp.ports[0])
    c.wait_heartbeat()
    stop = threading.Event()

    def ground_station() -> None:
        while not stop.wait(0.1):  # 2 Hz in sim time: within COM_DL_LOSS_T (10 s) by far
            with c.send_lock:
                c.mav.heartbeat_send(6, 8, 0, 0, 0)

    gcs = threading.Thread(target=ground_station, daemon=True)
    gcs.start()
    try:
        with ControlClient(sp.control_port) as cc:
            time.sleep(0.3)
            _airborne(c, cc, "px4", 4.0)
            with c.stream(0, 0, 0, 0.0, 0, 0, 0, 0, 0, 0, 0):
                time.sleep(0.2)
                assert c.command(176, 129, 6, 0).result == ACCEPTED  # OFFBOARD
                wait_until(lambda: cc.truth(0)["mode"] == "OFFBOARD", 3.0)
                stop.set()  # the ground station goes
                gcs.join(timeout=2.0)
                t_lost = cc.truth(0)["t"]
                tr = wait_until(lambda: (t := cc.truth(0))["mode"] != "OFFBOARD" and t, 20.0 / speed + 3.0, 0.02)
                assert tr["mode"] == "AUTO.LOITER" and tr["failsafe"] == "data link lost", tr
                assert tr["system_status"] == 5 and 9.0 < tr["t"] - t_lost < 13.0, tr  # CRITICAL after COM_DL_LOSS_T
                tr = wait_until(lambda: (t := cc.truth(0))["mode"] == "AUTO.RTL" and t, 10.0 / speed + 3.0, 0.02)
                assert 4.0 < tr["mode_since"] - (t_lost + 10.0) < 7.5, tr  # COM_FAIL_ACT_T = 5 s of Hold first
        # offboard loss on a fresh vehicle: no Hold first, COM_OF_LOSS_T after the last setpoint
        sp2 = vehicle_models(autopilot="px4", extra=["--speed", f"{speed:g}", "--param", "COM_OBL_RC_ACT=4"])
        c2 = mav_factory(sp2.ports[0])
        c2.wait_heartbeat()
        with ControlClient(sp2.control_port) as cc2:
            _airborne(c2, cc2, "px4", 4.0)
            with c2.stream(0, 0, 0, 0.0, 0, 0, 0, 0, 0, 0, 0):
                time.sleep(0.2)
                assert c2.command(176, 129, 6, 0).result == ACCEPTED
                wait_until(lambda: cc2.truth(0)["mode"] == "OFFBOARD", 3.0)
            tr = wait_until(lambda: (t := cc2.truth(0))["mode"] != "OFFBOARD" and t, 5.0, 0.02)
            assert tr["mode"] == "AUTO.LAND" and tr["failsafe"] == "offboard lost", tr
            assert tr["mode_since"] - tr["last_setpoint_t"] < 1.5  # COM_OF_LOSS_T = 1 s, no COM_FAIL_ACT_T
    finally:
        stop.set()


def test_a_bad_transmitter_request_is_refused_whole(vehicle_models: Callable[..., VehicleModel]) -> None:
    from sitl_mock.control import ControlError

    sp = vehicle_models(autopilot="ardupilot")
    with ControlClient(sp.control_port) as cc:
        with pytest.raises(ControlError, match=r"throttle must be 0\.\.1"):
            cc.set_rc(0, present=True, throttle=1.5)
        tr = cc.truth(0)
        assert tr["rc_present"] is False and tr["rc_throttle"] == 0.5  # nothing applied
        assert cc.set_rc(0, present=True, throttle=0.1) == {"present": True, "throttle": 0.1}
