"""Offboard/GUIDED semantics, type_mask and frames, takeoff per stack (pymavlink, subprocess)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import pytest

from sitl_mock.control import ControlClient
from tests.harness import VehicleModel, wait_until
from tests.sitl_mock.integration.mav import PX4_HOLD, PX4_LAND, PX4_OFFBOARD, PX4_POSCTL, MavClient

pytestmark = pytest.mark.timeout(90)

ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4


def _arm(c: MavClient) -> None:
    ack = c.command(400, 1)
    assert ack is not None and ack.result == ACCEPTED


def test_px4_offboard_refused_without_stream_then_accepted(vehicle_models: Callable[..., VehicleModel],
                                                          mav_factory: Callable[..., MavClient]) -> None:
    sp = vehicle_models(autopilot="px4")
    c = mav_factory(sp.ports[0])
    c.wait_heartbeat()
    _arm(c)
    ack = c.command(176, 1 | 128, 6, 0)
    assert ack is not None and ack.result == TEMP_REJECTED  # no setpoints at all
    c.send_velocity(0, 0, 0)  # one setpoint, then let it go stale
    time.sleep(0.8)
    ack = c.command(176, 1 | 128, 6, 0)
    assert ack is not None and ack.result == TEMP_REJECTED
    # an unsupported frame (7 on PX4) is dropped and does not count as a stream
    c.send_velocity(0, 0, 0, frame=7)
    ack = c.command(176, 1 | 128, 6, 0)
    assert ack is not None and ack.result == TEMP_REJECTED
    for _ in range(5):
        c.send_velocity(0, 0, 0)
        time.sleep(0.1)
    ack = c.command(176, 1 | 128, 6, 0)
    assert ack is not None and ack.result == ACCEPTED
    assert c.recv("HEARTBEAT", 3, lambda m: m.get_srcComponent() == 1 and m.custom_mode == PX4_OFFBOARD)


# 8: no action PX4 defines, which it flies as Position (failsafe.cpp, fromOffboardLossActParam)
@pytest.mark.parametrize("action,expected", [(0, PX4_POSCTL), (4, PX4_LAND), (5, PX4_HOLD), (8, PX4_POSCTL)])
def test_px4_offboard_loss_fallback_timing(vehicle_models: Callable[..., VehicleModel],
                                           mav_factory: Callable[..., MavClient], action: int,
                                           expected: int) -> None:
    sp = vehicle_models(autopilot="px4", extra=["--param", f"COM_OBL_RC_ACT={action}", "--param",
                                              "MIS_TAKEOFF_ALT=3"])
    c = mav_factory(sp.ports[0])
    c.wait_heartbeat()
    _arm(c)
    assert c.command(22, *([math.nan] * 7)).result == ACCEPTED
    with ControlClient(sp.control_port) as cc:
        wait_until(lambda: cc.truth(0)["z"] > 2.5, 10.0)
        for _ in range(5):
            c.send_velocity(0, 0, 0)
            time.sleep(0.1)
        assert c.command(176, 1 | 128, 6, 0).result == ACCEPTED
        for _ in range(5):
            c.send_velocity(0, 0, 0)
            time.sleep(0.1)
        c.send_velocity(0, 0, 0)
        wait_until(lambda: cc.truth(0)["custom_mode"] != PX4_OFFBOARD, 5.0, 0.02)
        tr = cc.truth(0)
        assert tr["custom_mode"] == expected
    # in sim time, so a loaded machine cannot blur it: COM_OF_LOSS_T = 1.0 s (+ one tick)
    elapsed = tr["mode_since"] - tr["last_setpoint_t"]
    assert 1.0 <= elapsed <= 1.25, elapsed  # upper slack: tick lateness on a loaded machine
    assert c.recv("HEARTBEAT", 3, lambda m: m.get_srcComponent() == 1 and m.custom_mode == expected)


def test_px4_com_of_loss_t_param_and_speed_scaling(vehicle_models: Callable[..., VehicleModel],
                                                   mav_factory: Callable[..., MavClient]) -> None:
    """PARAM_SET changes COM_OF_LOSS_T; --speed 4 makes the 2 s timeout take 0.5 s of wall time."""
    sp = vehicle_models(autopilot="px4", extra=["--speed", "4"])
    c = mav_factory(sp.ports[0])
    c.wait_heartbeat()
    c.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 2.0, 9)
    pv = c.recv("PARAM_VALUE", 3, lambda m: m.param_id == "COM_OF_LOSS_T")
    assert pv is not None and pv.param_value == pytest.approx(2.0)
    _arm(c)
    with c.stream(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0):
        time.sleep(0.1)
        assert c.command(176, 1 | 128, 6, 0).result == ACCEPTED
    t_last = time.monotonic()
    with ControlClient(sp.control_port) as cc:
        wait_until(lambda: cc.truth(0)["custom_mode"] != PX4_OFFBOARD, 5.0, 0.01)
        wall = time.monotonic() - t_last
        tr = cc.truth(0)
    elapsed = tr["mode_since"] - tr["last_setpoint_t"]
    assert 2.0 <= elapsed <= 2.5, elapsed  # the new COM_OF_LOSS_T, in sim time (+ lateness x 4)
    assert wall < 2.0 * 0.75, wall  # ... which passes 4x faster than wall time (loose: shared machine)


def test_ardupilot_guided_timeout_stops_and_stays_guided(vehicle_models: Callable[..., VehicleModel],
                                                         mav_factory: Callable[..., MavClient]) -> None:
    sp = vehicle_models(autopilot="ardupilot", extra=["--speed", "2"])
    c = mav_factory(sp.ports[0])
    hb = c.wait_heartbeat()
    assert hb.autopilot == 3
    assert c.command(176, 1, 4).result == ACCEPTED  # GUIDED
    _arm(c)
    assert c.command(22, 0, 0, 0, 0, 0, 0, 4.0).result == ACCEPTED  # param7 = relative altitude
    with ControlClient(sp.control_port) as cc:
        wait_until(lambda: cc.truth(0)["z"] > 3.7, 10.0)
        assert cc.truth(0)["z"] < 4.3
        c.send_velocity(3.0, 0, 0)  # one velocity target, then silence
        wait_until(lambda: cc.truth(0)["vy"] > 2.0, 3.0, 0.02)
        # GUID_TIMEOUT = 3 s sim after that target, the vehicle brakes
        wait_until(lambda: cc.truth(0)["guided_timeout_stop_t"] is not None, 5.0, 0.02)
        wait_until(lambda: cc.truth(0)["vy"] < 0.2, 4.0, 0.02)
        tr = cc.truth(0)
        assert tr["mode"] == "GUIDED"
    stop_after = tr["guided_timeout_stop_t"] - tr["last_setpoint_t"]
    assert 3.0 <= stop_after <= 3.3, stop_after


def test_ardupilot_frames_and_type_masks(vehicle_models: Callable[..., VehicleModel],
                                         mav_factory: Callable[..., MavClient]) -> None:
    sp = vehicle_models(autopilot="ardupilot", extra=["--speed", "3"])
    c = mav_factory(sp.ports[0])
    c.wait_heartbeat()
    assert c.command(176, 1, 4).result == ACCEPTED
    _arm(c)
    assert c.command(22, 0, 0, 0, 0, 0, 0, 5.0).result == ACCEPTED
    with ControlClient(sp.control_port) as cc:
        wait_until(lambda: cc.truth(0)["z"] > 4.8, 10.0)
        # yaw to 90 deg (east) with a position-hold target in frame 1
        n, e, d = cc.truth(0)["local_ned"]
        c.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0x09F8, n, e, d, 0, 0, 0, 0, 0, 0, math.pi / 2, 0)
        wait_until(lambda: abs(cc.truth(0)["heading_deg"] - 90.0) < 0.3, 15.0)
        # frame 9 (BODY_OFFSET_NED): 10 m forward = 10 m east now
        c.mav.set_position_target_local_ned_send(0, 1, 1, 9, 0x0DF8, 10, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        wait_until(lambda: abs(cc.truth(0)["local_ned"][1] - (e + 10)) < 0.05, 20.0)
        assert abs(cc.truth(0)["local_ned"][0] - n) < 0.3
        # frame 7 (LOCAL_OFFSET_NED): 5 m north of here, not rotated
        n2, _, _ = cc.truth(0)["local_ned"]
        c.mav.set_position_target_local_ned_send(0, 1, 1, 7, 0x0DF8, 5, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        wait_until(lambda: abs(cc.truth(0)["local_ned"][0] - (n2 + 5)) < 0.05, 20.0)
        assert abs(cc.truth(0)["local_ned"][1] - (e + 10)) < 0.3
        # (both yaw and yaw rate were ignored: ArduPilot turned the nose along the travel, now north)
        h = math.radians(cc.truth(0)["heading_deg"])
        # frame 8 (BODY_NED) velocity: 2 m/s forward, whatever the heading is (keep streaming)

        def forward() -> bool:
            c.send_velocity(2.0, 0, 0, frame=8, type_mask=0x05C7)
            t = cc.truth(0)
            return bool(t["vy"] * math.cos(h) + t["vx"] * math.sin(h) > 1.9)

        wait_until(forward, 5.0, 0.02)
        tr = cc.truth(0)
        assert abs(-tr["vy"] * math.sin(h) + tr["vx"] * math.cos(h)) < 0.3  # no sideways component
        # an unsupported frame stops the vehicle ("input is not valid so stop")
        c.send_velocity(2.0, 0, 0, frame=6)
        wait_until(lambda: math.hypot(cc.truth(0)["vx"], cc.truth(0)["vy"]) < 0.3, 5.0, 0.02)


def test_px4_body_frame_velocity_and_position_target(vehicle_models: Callable[..., VehicleModel],
                                                     mav_factory: Callable[..., MavClient]) -> None:
    sp = vehicle_models(autopilot="px4", extra=["--speed", "3", "--param", "MIS_TAKEOFF_ALT=5"])
    c = mav_factory(sp.ports[0])
    c.wait_heartbeat()
    _arm(c)
    assert c.command(22, *([math.nan] * 7)).result == ACCEPTED
    with ControlClient(sp.control_port) as cc:
        wait_until(lambda: cc.truth(0)["custom_mode"] == PX4_HOLD, 15.0)
        assert cc.truth(0)["z"] == pytest.approx(5.0, abs=0.2)  # MIS_TAKEOFF_ALT
        # velocity + yaw angle: turn to east while hovering
        with c.stream(0, 0, 0, 0, 0, 0, 0, 0, 0, math.pi / 2, 0, type_mask=0x09C7):
            time.sleep(0.1)
            assert c.command(176, 1 | 128, 6, 0).result == ACCEPTED

        def stream(frame: int, mask: int, *vals: float) -> None:
            c.mav.set_position_target_local_ned_send(0, 1, 1, frame, mask, *vals)

        t_end = time.monotonic() + 6.0
        while time.monotonic() < t_end and abs(cc.truth(0)["heading_deg"] - 90.0) > 1.0:
            stream(1, 0x09C7, 0, 0, 0, 0, 0, 0, 0, 0, 0, math.pi / 2, 0)
            time.sleep(0.05)
        assert abs(cc.truth(0)["heading_deg"] - 90.0) < 1.5
        # BODY_NED velocity forward = east
        for _ in range(20):
            stream(8, 0x05C7, 0, 0, 0, 2.0, 0, 0, 0, 0, 0, 0, 0)
            time.sleep(0.05)
        tr = cc.truth(0)
        assert tr["vx"] > 1.5 and abs(tr["vy"]) < 0.3
        # position target in LOCAL_NED: fly to (n=10, e=0, d=-8)
        t_end = time.monotonic() + 10.0
        while time.monotonic() < t_end:
            stream(1, 0x0DF8, 10, 0, -8, 0, 0, 0, 0, 0, 0, 0, 0)
            time.sleep(0.05)
            ned = cc.truth(0)["local_ned"]
            if math.dist(ned, (10, 0, -8)) < 0.3:
                break
        assert math.dist(cc.truth(0)["local_ned"], (10, 0, -8)) < 0.3


def test_takeoff_altitude_per_stack(vehicle_models: Callable[..., VehicleModel],
                                    mav_factory: Callable[..., MavClient]) -> None:
    """PX4: finite param7 is AMSL; ArduPilot: relative; ArduPilot refuses outside GUIDED."""
    sp = vehicle_models(autopilot="px4", extra=["--speed", "4", "--home", "47.0,8.0,500.0"])
    c = mav_factory(sp.ports[0])
    c.wait_heartbeat()
    assert c.command(22, *([math.nan] * 7)).result == TEMP_REJECTED  # not armed
    _arm(c)
    assert c.command(22, math.nan, 0, 0, math.nan, math.nan, math.nan, 507.0).result == ACCEPTED
    with ControlClient(sp.control_port) as cc:
        wait_until(lambda: cc.truth(0)["custom_mode"] == PX4_HOLD, 15.0)
        assert cc.truth(0)["z"] == pytest.approx(7.0, abs=0.2)
    sp2 = vehicle_models(autopilot="ardupilot", extra=["--speed", "4"])
    c2 = mav_factory(sp2.ports[0])
    c2.wait_heartbeat()
    _arm(c2)
    assert c2.command(22, 0, 0, 0, 0, 0, 0, 7.0).result == FAILED  # STABILIZE: not GUIDED
    assert c2.command(176, 1 | 128, 4).result == ACCEPTED
    assert c2.command(22, 0, 0, 0, 0, 0, 0, 7.0).result == ACCEPTED
    with ControlClient(sp2.control_port) as cc:
        wait_until(lambda: abs(cc.truth(0)["z"] - 7.0) < 0.15, 15.0)
        assert cc.truth(0)["mode"] == "GUIDED"
