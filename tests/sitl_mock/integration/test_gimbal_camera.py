"""Gimbal manager arbitration and limits, zoom types, CAMERA_FOV_STATUS geometry (pymavlink)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import pymap3d
import pytest

from sitl_mock.control import ControlClient
from tests.harness import VehicleModel, wait_until
from tests.sitl_mock.integration.mav import MavClient

pytestmark = pytest.mark.timeout(90)
ACCEPTED, DENIED, UNSUPPORTED = 0, 2, 3


def q_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def q_rot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    qv = np.concatenate([[0.0], v])
    qc = q * np.array([1, -1, -1, -1])
    return q_mul(q_mul(q, qv), qc)[1:]


def q_yaw(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])


def test_gimbal_arbitration_and_attitude(vehicle_models: Callable[..., VehicleModel],
                                         mav_factory: Callable[..., MavClient]) -> None:
    sp = vehicle_models(autopilot="px4")
    a = mav_factory(sp.ports[0], source_system=245, source_component=190)
    a.wait_heartbeat()
    # nobody in control: setpoints are ignored
    q_target = np.array([math.cos(math.radians(-30) / 2), 0, math.sin(math.radians(-30) / 2), 0])  # pitch -30
    a.mav.gimbal_manager_set_attitude_send(1, 1, 0, 0, list(q_target), math.nan, math.nan, math.nan)
    ack = a.command(1000, -10, 0, math.nan, math.nan, 0, 0, 0)
    assert ack is not None and ack.result == DENIED
    with ControlClient(sp.control_port) as cc:
        time.sleep(0.3)
        tr = cc.truth(0)
        assert tr["gimbal_joints_deg"]["pitch"] == pytest.approx(-90.0)
        assert tr["gimbal_ignored_setpoints"] >= 2
        # take control as primary (-2 = myself)
        assert a.command(1001, -2, -2, -1, -1, 0, 0, 0).result == ACCEPTED
        st = a.recv("GIMBAL_MANAGER_STATUS", 3, lambda m: m.primary_control_sysid == 245)
        assert st is not None and st.primary_control_compid == 190
        a.mav.gimbal_manager_set_attitude_send(1, 1, 0, 0, list(q_target), math.nan, math.nan, math.nan)
        # rate limited (90 deg/s): 60 deg takes ~0.67 s, not an instant jump
        time.sleep(0.15)
        mid = cc.truth(0)["gimbal_joints_deg"]["pitch"]
        assert -88.0 > mid > -80.0 or -85 < mid < -35, mid
        wait_until(lambda: abs(cc.truth(0)["gimbal_joints_deg"]["pitch"] + 30.0) < 0.1, 3.0)
        # another component's setpoints are ignored
        n_ignored = cc.truth(0)["gimbal_ignored_setpoints"]
        a.mav.srcSystem, a.mav.srcComponent = 246, 191  # another GCS / companion
        a.mav.gimbal_manager_set_pitchyaw_send(1, 1, 0, 0, math.radians(-60), 0.0, math.nan, math.nan)
        a.mav.srcSystem, a.mav.srcComponent = 245, 190
        time.sleep(0.3)
        assert cc.truth(0)["gimbal_joints_deg"]["pitch"] == pytest.approx(-30.0, abs=0.1)
        assert cc.truth(0)["gimbal_ignored_setpoints"] > n_ignored
        # the reported quaternion (vehicle frame, yaw follow) is what was commanded
        a.drain()
        gs = a.recv("GIMBAL_DEVICE_ATTITUDE_STATUS", 3)
        assert gs is not None
        assert gs.flags & 32  # YAW_IN_VEHICLE_FRAME
        assert np.allclose(np.array(gs.q), q_target, atol=1e-3)
        # limits: pitch -150 is clamped to the -120 limit
        assert a.command(1000, -150, 0, math.nan, math.nan, 12, 0, 0).result == ACCEPTED
        wait_until(lambda: abs(cc.truth(0)["gimbal_joints_deg"]["pitch"] + 120.0) < 0.1, 3.0)
        # a 3-axis PX4 gimbal takes a sideways tilt from nadir as roll (no Euler singularity)
        q_side = q_mul(np.array([math.cos(math.radians(10) / 2), math.sin(math.radians(10) / 2), 0, 0]),
                       np.array([math.cos(-math.pi / 4), 0, math.sin(-math.pi / 4), 0]))
        a.mav.gimbal_manager_set_attitude_send(1, 1, 0, 0, list(q_side), math.nan, math.nan, math.nan)
        wait_until(lambda: abs(abs(np.dot(cc.truth(0)["gimbal_q_vehicle"], q_side)) - 1.0) < 1e-9, 3.0)
        j = cc.truth(0)["gimbal_joints_deg"]
        assert j["roll"] == pytest.approx(10.0) and j["pitch"] == pytest.approx(-90.0)
        assert j["yaw"] == pytest.approx(0.0, abs=1e-6)
        # release (-3) hands control back to nobody
        assert a.command(1001, -3, -3, -1, -1, 0, 0, 0).result == ACCEPTED
        assert cc.truth(0)["gimbal_primary"] == [0, 0]


def test_ardupilot_gimbal_has_no_roll(vehicle_models: Callable[..., VehicleModel],
                                      mav_factory: Callable[..., MavClient]) -> None:
    sp = vehicle_models(autopilot="ardupilot")
    a = mav_factory(sp.ports[0])
    a.wait_heartbeat()
    a.command(512, 280)
    info = a.recv("GIMBAL_MANAGER_INFORMATION", 3)
    assert info is not None and not info.cap_flags & 4 and info.cap_flags & 32 and info.cap_flags & 256
    assert a.command(1001, -2, -2, -1, -1, 0, 0, 0).result == ACCEPTED
    q_side = q_mul(np.array([math.cos(math.radians(10) / 2), math.sin(math.radians(10) / 2), 0, 0]),
                   np.array([math.cos(-math.pi / 4), 0, math.sin(-math.pi / 4), 0]))
    a.mav.gimbal_manager_set_attitude_send(1, 1, 0, 0, list(q_side), math.nan, math.nan, math.nan)
    with ControlClient(sp.control_port) as cc:
        time.sleep(1.5)
        j = cc.truth(0)["gimbal_joints_deg"]
        assert j["roll"] == 0.0  # forced to zero: the view is NOT what was asked for
        assert abs(np.dot(cc.truth(0)["gimbal_q_vehicle"], q_side)) < 0.999
        # pitch/yaw only when both are set (ArduPilot)
        a.mav.gimbal_manager_set_pitchyaw_send(1, 1, 0, 0, math.radians(-45), math.nan, math.nan, math.nan)
        time.sleep(0.5)
        assert cc.truth(0)["gimbal_joints_deg"] == j


def test_zoom_types_and_rate(vehicle_models: Callable[..., VehicleModel],
                             mav_factory: Callable[..., MavClient]) -> None:
    sp = vehicle_models(autopilot="px4")
    a = mav_factory(sp.ports[0])
    a.wait_heartbeat()
    ack = a.command(512, 259, target_comp=100)
    assert ack is not None and ack.result == ACCEPTED and ack.get_srcComponent() == 100
    ci = a.recv("CAMERA_INFORMATION", 3)
    assert ci is not None
    assert (ci.sensor_size_h, ci.sensor_size_v, ci.resolution_h, ci.resolution_v) == (5.0, 3.0, 640, 480)
    assert ci.focal_length == pytest.approx(8.0)
    with ControlClient(sp.control_port) as cc:
        assert a.command(531, 3, 48.0, target_comp=100).result == ACCEPTED  # focal length 48 mm
        time.sleep(0.5)
        f_mid = cc.truth(0)["focal_mm"]
        assert 8.0 < f_mid < 40.0  # 20 mm/s: still moving
        wait_until(lambda: cc.truth(0)["focal_mm"] == pytest.approx(48.0), 4.0)
        cs = a.recv("CAMERA_SETTINGS", 3, lambda m: abs(m.zoomLevel - 100 * (48 - 1) / 99) < 0.01)
        assert cs is not None
        assert a.command(531, 2, 0.0, target_comp=100).result == ACCEPTED  # range 0 % = 1 mm
        wait_until(lambda: cc.truth(0)["focal_mm"] == pytest.approx(1.0), 4.0)
        assert a.command(531, 3, 200.0, target_comp=100).result == DENIED  # outside the focal range
        assert a.command(531, 2, 101.0, target_comp=100).result == DENIED
        assert a.command(531, 1, 1, target_comp=100).result == ACCEPTED  # continuous zoom in
        time.sleep(0.5)
        assert a.command(531, 1, 0, target_comp=100).result == ACCEPTED  # stop
        f_stop = cc.truth(0)["focal_mm"]
        assert 3.0 < f_stop < 20.0
        time.sleep(0.3)
        assert cc.truth(0)["focal_mm"] == pytest.approx(f_stop, abs=0.5)
        tr = cc.truth(0)
        assert tr["hfov_deg"] == pytest.approx(math.degrees(2 * math.atan(5.0 / (2 * tr["focal_mm"]))))


def test_range_only_camera_refuses_focal_length(vehicle_models: Callable[..., VehicleModel],
                                                mav_factory: Callable[..., MavClient]) -> None:
    sp = vehicle_models(autopilot="ardupilot", extra=["--camera-range-zoom-only", "--focal-range", "4,40"])
    a = mav_factory(sp.ports[0])
    a.wait_heartbeat()
    assert a.command(531, 3, 20.0, target_comp=100).result == UNSUPPORTED
    assert a.command(531, 4, 30.0, target_comp=100).result == UNSUPPORTED  # horizontal FOV
    assert a.command(531, 2, 50.0, target_comp=100).result == ACCEPTED
    with ControlClient(sp.control_port) as cc:
        wait_until(lambda: cc.truth(0)["focal_mm"] == pytest.approx(22.0), 4.0)


def test_camera_fov_status_geometry(vehicle_models: Callable[..., VehicleModel],
                                    mav_factory: Callable[..., MavClient]) -> None:
    """CAMERA_FOV_STATUS q = Rz(heading) * gimbal q; the image centre lies on its optical axis."""
    sp = vehicle_models(autopilot="px4", extra=["--speed", "3", "--param", "MIS_TAKEOFF_ALT=20"])
    a = mav_factory(sp.ports[0])
    a.wait_heartbeat()
    assert a.command(400, 1).result == ACCEPTED
    assert a.command(22, *([math.nan] * 7)).result == ACCEPTED
    with ControlClient(sp.control_port) as cc:
        wait_until(lambda: cc.truth(0)["z"] > 19.8, 15.0)
    assert a.command(1001, -2, -2, -1, -1, 0, 0, 0).result == ACCEPTED
    assert a.command(1000, -60, 40, math.nan, math.nan, 12, 0, 0).result == ACCEPTED
    time.sleep(1.0)
    a.drain()
    att = a.recv("ATTITUDE", 3)
    gs = a.recv("GIMBAL_DEVICE_ATTITUDE_STATUS", 3)
    fov = a.recv("CAMERA_FOV_STATUS", 3)
    assert att is not None and gs is not None and fov is not None
    q_earth = q_mul(q_yaw(att.yaw), np.array(gs.q))
    assert np.allclose(np.abs(np.dot(q_earth, np.array(fov.q))), 1.0, atol=1e-4)
    assert gs.delta_yaw == pytest.approx(att.yaw, abs=1e-3)
    d = q_rot(np.array(fov.q), np.array([1.0, 0.0, 0.0]))  # optical axis, NED
    assert d[2] > 0  # looking down
    lat, lon, alt = fov.lat_camera / 1e7, fov.lon_camera / 1e7, fov.alt_camera / 1000
    e, n, u = pymap3d.geodetic2enu(fov.lat_image / 1e7, fov.lon_image / 1e7, fov.alt_image / 1000, lat, lon, alt)
    ray = np.array([n, e, -u])
    assert np.allclose(ray / np.linalg.norm(ray), d, atol=2e-3)
    assert fov.hfov == pytest.approx(math.degrees(2 * math.atan(5.0 / 16.0)), abs=1e-3)
    assert fov.vfov == pytest.approx(math.degrees(2 * math.atan(3.0 / 16.0)), abs=1e-3)


def test_camera_proxied_by_autopilot(vehicle_models: Callable[..., VehicleModel],
                                     mav_factory: Callable[..., MavClient]) -> None:
    sp = vehicle_models(autopilot="ardupilot", extra=["--camera-proxy"])
    a = mav_factory(sp.ports[0])
    a.wait_heartbeat()
    ack = a.command(512, 259, 1)  # CAMERA_INFORMATION of camera 1, asked of the autopilot
    assert ack is not None and ack.result == ACCEPTED and ack.get_srcComponent() == 1
    ci = a.recv("CAMERA_INFORMATION", 3, lambda m: m.get_srcComponent() == 1)
    assert ci is not None and ci.camera_device_id == 1 and ci.sensor_size_h == 5.0
    assert a.command(531, 2, 100.0, 2).result == DENIED  # there is no camera 2
    assert a.command(531, 2, 100.0, 1).result == ACCEPTED
    with ControlClient(sp.control_port) as cc:
        wait_until(lambda: cc.truth(0)["focal_mm"] == pytest.approx(100.0), 8.0)
    # the camera component itself still answers
    assert a.command(531, 2, 0.0, target_comp=100).result == ACCEPTED


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_gimbal_manager_status_pushed_by_ardupilot_on_a_change_only(
        vehicle_models: Callable[..., VehicleModel], mav_factory: Callable[..., MavClient], autopilot: str) -> None:
    """ArduPilot sends GIMBAL_MANAGER_STATUS at once when a configure changes the primary, and not when it
    leaves it as it was (AP_Mount_Backend::handle_gimbal_manager_configure); PX4 never on a configure, only
    every 2 s on its stream. Both answer REQUEST_MESSAGE for it."""
    sp = vehicle_models(autopilot=autopilot)
    a = mav_factory(sp.ports[0], source_system=245, source_component=190)
    a.wait_heartbeat()

    def status_after_configure() -> object:
        a.drain()
        assert a.command(1001, -2, -2, -1, -1, 0, 0, 0).result == ACCEPTED
        return a.recv("GIMBAL_MANAGER_STATUS", 0.3, lambda m: m.primary_control_sysid == 245)

    first = status_after_configure()  # a change: pushed by ArduPilot (PX4's stream may happen to fall here)
    if autopilot == "ardupilot":
        assert first is not None
        assert status_after_configure() is None  # already primary: no change, nothing pushed
    a.drain()
    assert a.command(512, 281).result == ACCEPTED
    st = a.recv("GIMBAL_MANAGER_STATUS", 1.0)
    assert st is not None and (st.primary_control_sysid, st.primary_control_compid) == (245, 190)
