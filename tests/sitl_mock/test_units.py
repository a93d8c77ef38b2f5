"""Unit tests of the vehicle model's pure parts, and the in-process API."""

from __future__ import annotations

import math
import os
import struct
import time

import numpy as np
import pymap3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.sim.procs import free_udp_block
from sitl_mock import SimConfig, Simulator, VehicleConfig
from sitl_mock.camera_model import CameraModel
from sitl_mock.config import CameraConfig, GimbalConfig
from sitl_mock.geometry import (
    LocalTangentPlane,
    euler_zyx_from_quat,
    joints_zxy_from_quat,
    quat_from_euler_zyx,
    quat_from_joints_zxy,
    quat_rotate,
)
from sitl_mock.gimbal_model import GimbalModel
from sitl_mock.params import ParamStore

angles = st.floats(-3.0, 3.0)


@given(st.floats(-80, 80), st.floats(-179, 179), st.floats(-2000, 2000), st.floats(-2000, 2000),
       st.floats(-100, 500))
@settings(max_examples=50, deadline=None)
def test_enu_geodetic_matches_pymap3d(lat: float, lon: float, e: float, n: float, u: float) -> None:
    ltp = LocalTangentPlane(lat, lon, 400.0)
    ours = ltp.enu_to_geodetic(e, n, u)
    ref = pymap3d.enu2geodetic(e, n, u, lat, lon, 400.0)
    assert ours[0] == pytest.approx(ref[0], abs=1e-9)
    assert ours[1] == pytest.approx(ref[1], abs=1e-9)
    assert ours[2] == pytest.approx(ref[2], abs=1e-4)
    back = ltp.geodetic_to_enu(*ours)
    assert np.allclose(back, (e, n, u), atol=1e-4)


@given(angles, st.floats(-1.5, 1.5), angles)
@settings(max_examples=50, deadline=None)
def test_euler_zyx_roundtrip(roll: float, pitch: float, yaw: float) -> None:
    q = quat_from_euler_zyx(roll, pitch, yaw)
    r, p, y = euler_zyx_from_quat(q)
    q2 = quat_from_euler_zyx(r, p, y)
    assert abs(abs(np.dot(q, q2)) - 1.0) < 1e-9


@given(angles, st.floats(-1.5, 1.5), angles)
@settings(max_examples=50, deadline=None)
def test_gimbal_joints_roundtrip(yaw: float, roll: float, pitch: float) -> None:
    q = quat_from_joints_zxy(yaw, roll, pitch)
    q2 = quat_from_joints_zxy(*joints_zxy_from_quat(q))
    assert abs(abs(np.dot(q, q2)) - 1.0) < 1e-9


def test_nadir_convention() -> None:
    """MAVLink: gimbal pitch -90 deg looks straight down, image top (-z of the camera) towards the nose."""
    q = quat_from_euler_zyx(0.0, math.radians(-90), 0.0)
    assert np.allclose(quat_rotate(q, (1, 0, 0)), (0, 0, 1), atol=1e-12)  # optical axis: down
    assert np.allclose(quat_rotate(q, (0, 1, 0)), (0, 1, 0), atol=1e-12)  # image right: east (vehicle right)
    assert np.allclose(quat_rotate(q, (0, 0, -1)), (1, 0, 0), atol=1e-12)  # image top: north (nose)


def test_gimbal_rate_limit_and_yaw_lock() -> None:
    g = GimbalModel(GimbalConfig(max_rate_deg_s=30.0), roll_forced_zero=False)
    g.primary = (1, 1)
    g.set_pitch_yaw(math.radians(-30), 0.0, math.nan, math.nan, flags=0, both_required=False)
    g.step(1.0, vehicle_yaw=0.0)
    assert math.degrees(g.pitch) == pytest.approx(-60.0)  # 30 deg/s
    for _ in range(10):
        g.step(0.1, 0.0)
    assert math.degrees(g.pitch) == pytest.approx(-30.0)
    # yaw lock (earth frame): 0 deg north while the vehicle faces east -> joint yaw -90
    g.set_pitch_yaw(math.radians(-30), 0.0, math.nan, math.nan, flags=16, both_required=False)
    for _ in range(50):
        g.step(0.1, vehicle_yaw=math.pi / 2)
    assert math.degrees(g.yaw) == pytest.approx(-90.0, abs=1e-6)
    qe = g.q_earth(math.pi / 2)
    assert euler_zyx_from_quat(qe)[2] == pytest.approx(0.0, abs=1e-9)


def test_param_encoding() -> None:
    px4 = ParamStore("px4", 3, {"COM_OBL_RC_ACT": 4})
    wire = px4.encode("COM_OBL_RC_ACT")
    assert struct.unpack("<i", struct.pack("<f", wire))[0] == 4  # bytewise
    assert px4.decode("COM_OBL_RC_ACT", wire, 6) == 4
    assert px4.values["MAV_SYS_ID"] == 3
    ap = ParamStore("ardupilot", 1, {})
    assert ap.encode("FS_GCS_ENABLE") == 0.0 and ap.encode("GUID_TIMEOUT") == 3.0  # C cast
    with pytest.raises(KeyError):
        ParamStore("px4", 1, {"NOT_A_PARAM": 1})


def test_camera_model_zoom() -> None:
    cam = CameraModel(CameraConfig(zoom_rate_mm_s=10.0))
    assert cam.command_zoom(3, 28.0) == 0
    cam.step(1.0)
    assert cam.focal_mm == pytest.approx(18.0)
    cam.step(5.0)
    assert cam.focal_mm == pytest.approx(28.0)
    assert cam.zoom_pct == pytest.approx(100 * 27 / 99)
    assert cam.command_zoom(4, math.degrees(2 * math.atan(5 / 20))) == 0  # hfov for 10 mm
    cam.step(10.0)
    assert cam.focal_mm == pytest.approx(10.0)
    assert cam.command_zoom(9, 1.0) == 3


def test_in_process_simulator_with_pymavlink() -> None:
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    port, local, ctl = free_udp_block(1), free_udp_block(1), free_udp_block(1)
    sim = Simulator([VehicleConfig(instance=0, autopilot="ardupilot", target_port=port, local_port=local)],
                    SimConfig(control_port=ctl))
    with sim:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245)
        try:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5, condition="HEARTBEAT.type==2")
            assert hb is not None and hb.autopilot == 3 and hb.get_srcComponent() == 1
            conn.mav.command_long_send(1, 1, 511, 0, 30, 20_000, 0, 0, 0, 0, 0)  # ATTITUDE at 50 Hz
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
            assert ack is not None and ack.result == 0
            t0, n = time.monotonic(), 0
            while time.monotonic() - t0 < 1.0:
                if conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.2) is not None:
                    n += 1
            assert n >= 35  # ~50 Hz (the tick is 50 Hz)
            conn.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
            av = conn.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=3)
            assert av is not None and av.capabilities & 8192
            conn.mav.command_long_send(1, 1, 31337, 0, 0, 0, 0, 0, 0, 0, 0)
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3,
                                  condition="COMMAND_ACK.command==31337")
            assert ack is not None and ack.result == 3  # UNSUPPORTED
            assert sim.truth(0)["mode"] == "STABILIZE"
        finally:
            conn.close()


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_every_message_builder_and_wind_noise(autopilot: str) -> None:
    """Every message the vehicle can send packs, with wind, noise, GPS loss and in flight."""
    from pymavlink.dialects.v20 import common as mavlink2

    from sitl_mock.geometry import LocalTangentPlane
    from sitl_mock.vehicle import Vehicle

    clock = [0.0]
    cfg = VehicleConfig(autopilot=autopilot, wind_ne_m_s=(3.0, -1.0), position_noise_m=0.5)  # type: ignore[arg-type]
    v = Vehicle(cfg, SimConfig(), lambda: clock[0], LocalTangentPlane(47.0, 8.0, 400.0))
    v.armed = True
    v.d, v.landed = -10.0, False
    enc = mavlink2.MAVLink(None, 1, 1)
    for gps_loss in (False, True):
        v.faults.gps_loss = gps_loss
        for _ in range(20):
            clock[0] += 0.02
            v.step(clock[0], 0.02)
        for mid, (builder, _) in v.builders.items():
            buf = builder().pack(enc)
            assert len(buf) > 10, mid
    assert v.truth()["vx"] != 0.0  # the wind pushed it a little
