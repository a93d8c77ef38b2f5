"""Swarm-frame conversion and the state tracker."""

from __future__ import annotations

import math

import pymap3d
import pytest

from companion.vehicle.autopilot import ArduPilotAutopilot, Px4Autopilot
from companion.vehicle.frames import GeodeticOrigin, enu_to_ned, ned_to_enu, wrap_pi
from companion.vehicle.state import LossMeter, RateMeter, StateTracker

from .fakes import FakeMsg

ORIGIN = GeodeticOrigin(47.397742, 8.545594, 488.0)


def test_origin_round_trip_and_axes() -> None:
    lat, lon, _ = pymap3d.enu2geodetic(30.0, 100.0, 0.0, ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.alt_m)
    x, y, z = ORIGIN.to_enu(lat, lon, 12.5)
    assert (x, y) == pytest.approx((30.0, 100.0), abs=1e-3)
    assert z == 12.5  # the given height above the origin's ground, not an ENU z
    assert ORIGIN.to_geodetic(30.0, 100.0) == pytest.approx((lat, lon), abs=1e-9)


def test_bad_origin_refused() -> None:
    with pytest.raises(ValueError):
        GeodeticOrigin(95.0, 0.0)


def test_ned_enu() -> None:
    assert ned_to_enu(1.0, 2.0, 3.0) == (2.0, 1.0, -3.0)
    assert enu_to_ned(*ned_to_enu(1.0, 2.0, 3.0)) == (1.0, 2.0, 3.0)
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_pi(math.pi) == pytest.approx(math.pi)


def test_tracker_builds_swarm_frame_state() -> None:
    lat, lon, _ = pymap3d.enu2geodetic(-20.0, 50.0, 0.0, ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.alt_m)
    tr = StateTracker(ORIGIN, Px4Autopilot().mode_name)
    assert not tr.snapshot().has_position
    tr.update(FakeMsg("HOME_POSITION", altitude=488000))  # home on the origin's ground: z = relative_alt
    tr.update(
        FakeMsg(
            "GLOBAL_POSITION_INT",
            lat=round(lat * 1e7),
            lon=round(lon * 1e7),
            alt=528000,
            relative_alt=40000,
            vx=300,
            vy=-100,
            vz=-50,
            hdg=9000,
        )
    )
    tr.update(FakeMsg("HEARTBEAT", base_mode=128 | 1, custom_mode=0x00060000, system_status=4))
    tr.update(FakeMsg("EXTENDED_SYS_STATE", landed_state=2))
    tr.update(FakeMsg("SYS_STATUS", voltage_battery=15800, battery_remaining=76))
    tr.update(FakeMsg("GPS_RAW_INT", fix_type=3, satellites_visible=12))
    s = tr.snapshot()
    assert (s.x_m, s.y_m, s.z_m) == pytest.approx((-20.0, 50.0, 40.0), abs=0.02)
    # NED (3 north, -1 east, -0.5 down) -> ENU (-1, 3, 0.5)
    assert (s.vx_m_s, s.vy_m_s, s.vz_m_s) == pytest.approx((-1.0, 3.0, 0.5))
    assert s.heading_rad == pytest.approx(math.pi / 2)  # hdg until ATTITUDE arrives
    assert s.armed and s.mode == "OFFBOARD" and s.in_air and s.landed_state == "IN_AIR"
    assert (s.battery_voltage_v, s.battery_remaining_pct, s.gps_fix_type) == (pytest.approx(15.8), 76.0, 3)
    tr.update(FakeMsg("ATTITUDE", roll=0.1, pitch=-0.05, yaw=-0.3, yawspeed=0.2))
    s = tr.snapshot()
    assert (s.heading_rad, s.yaw_rate_rad_s) == pytest.approx((-0.3, 0.2))


def test_ardupilot_mode_names_in_tracker() -> None:
    tr = StateTracker(ORIGIN, ArduPilotAutopilot().mode_name)
    tr.update(FakeMsg("HEARTBEAT", base_mode=1, custom_mode=4, system_status=3))
    assert tr.snapshot().mode == "GUIDED" and not tr.snapshot().armed


def test_rate_meter_with_fake_clock() -> None:
    now = [0.0]
    meter = RateMeter(window_s=1.0, clock=lambda: now[0])
    for i in range(1, 21):
        now[0] = i * 0.1
        meter.count("ATTITUDE")
    assert meter.rates_hz["ATTITUDE"] == pytest.approx(10.0)
    assert meter.total == 20


def test_loss_meter_counts_sequence_gaps_per_component() -> None:
    now = [0.0]
    meter = LossMeter(window_s=1.0, clock=lambda: now[0])
    seq = {1: 250, 154: 10}
    for i in range(1, 101):  # 100 frames of each of two components, every fifth lost, across the wrap
        now[0] = i * 0.011
        for comp in seq:
            seq[comp] = (seq[comp] + 1) & 0xFF
            if i % 5:
                meter.observe(comp, seq[comp])
    assert meter.fraction == pytest.approx(0.2, abs=0.02)
    clean = LossMeter(window_s=1.0, clock=lambda: now[0])
    for i in range(60):  # a restart (sequence back to 0) and reordering are not losses
        now[0] += 0.02
        clean.observe(1, (i if i < 30 else i - 30) & 0xFF)
    assert clean.fraction == 0.0
