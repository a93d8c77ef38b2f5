"""The MAVLink messages a vehicle sends, each built from its true state (functions of the vehicle)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink2

from . import modes as M
from .gimbal_model import FLAG_PITCH_LOCK, FLAG_ROLL_LOCK, FLAG_YAW_IN_VEHICLE_FRAME, FLAG_YAW_LOCK

if TYPE_CHECKING:
    from .vehicle import Vehicle

NAN = float("nan")
INT32_MAX = 2**31 - 1
COMP_AUTOPILOT = mavlink2.MAV_COMP_ID_AUTOPILOT1
COMP_CAMERA = mavlink2.MAV_COMP_ID_CAMERA

#: modes flown on the sticks: HEARTBEAT.base_mode carries MANUAL_INPUT_ENABLED in them
MANUAL_MODES = frozenset({"MANUAL", "ALTCTL", "POSCTL", "ACRO", "STABILIZED", "STABILIZE", "ALT_HOLD", "POSHOLD"})


def ms(v: Vehicle) -> int:
    """time_boot_ms now."""
    return int(v.now() * 1000.0) & 0xFFFFFFFF


def heartbeat(v: Vehicle) -> Any:
    base = (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
            | (mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if v.af.armed else 0))
    if v.mode in MANUAL_MODES:
        base |= mavlink2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    else:
        base |= mavlink2.MAV_MODE_FLAG_AUTO_ENABLED | mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
    return mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_QUADROTOR, v.autopilot.mav_autopilot, base,
                                              v.autopilot.custom_mode(v.mode), v.autopilot.system_status(), 3)


def camera_heartbeat(v: Vehicle) -> Any:
    return mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_CAMERA, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                                              mavlink2.MAV_STATE_ACTIVE, 3)


def voltage_v(v: Vehicle) -> float:
    return 13.2 + 3.6 * v.af.battery


def current_a(v: Vehicle) -> float:
    if not v.af.armed:
        return 0.5
    return 2.0 if v.af.landed else 15.0


def sys_status(v: Vehicle) -> Any:
    sensors = 1 | 2 | 4 | 8 | 32 | 1024 | 2048 | 4096 | 8192 | 16384 | 32768 | 2097152 | 33554432
    health = sensors & ~(0 if v.gps_ok else mavlink2.MAV_SYS_STATUS_SENSOR_GPS)
    if v.gps_ok and v.af.battery > 0.05:
        health |= mavlink2.MAV_SYS_STATUS_PREARM_CHECK
    sensors |= mavlink2.MAV_SYS_STATUS_PREARM_CHECK
    return mavlink2.MAVLink_sys_status_message(sensors, sensors, health, 100, int(voltage_v(v) * 1000),
                                               int(current_a(v) * 100), int(v.af.battery * 100), 0, 0, 0, 0, 0, 0)


def gps_raw(v: Vehicle) -> Any:
    lat, lon, alt = v.geodetic()
    if not v.gps_ok:
        return mavlink2.MAVLink_gps_raw_int_message(int(v.now() * 1e6), 0, 0, 0, 0, 65535, 65535, 0, 65535, 0)
    af = v.af
    vel = int(math.hypot(af.vn, af.ve) * 100)
    cog = int((math.degrees(math.atan2(af.ve, af.vn)) % 360.0) * 100) if vel > 10 else 65535
    return mavlink2.MAVLink_gps_raw_int_message(int(v.now() * 1e6), 3, int(lat * 1e7), int(lon * 1e7),
                                                int(v.alt.reported_amsl_m(alt) * 1000), 80, 120, vel, cog, 14)


def attitude(v: Vehicle) -> Any:
    r, p, y = v.af.attitude()
    return mavlink2.MAVLink_attitude_message(ms(v), r, p, y, 0.0, 0.0, v.af.yaw_rate)


def local_position(v: Vehicle) -> Any:
    nz, af = v.noise, v.af
    return mavlink2.MAVLink_local_position_ned_message(ms(v), af.n + nz(), af.e + nz(), af.d + nz(),
                                                       af.vn, af.ve, af.vd)


def global_position(v: Vehicle) -> Any:
    lat, lon, alt = v.geodetic()
    if v.cfg.position_noise_m > 0:
        lat += v.noise() / 111_320.0
        lon += v.noise() / (111_320.0 * math.cos(math.radians(lat)))
    af = v.af
    hdg = int((math.degrees(af.yaw) % 360.0) * 100) % 36000
    return mavlink2.MAVLink_global_position_int_message(
        ms(v), round(lat * 1e7), round(lon * 1e7), round(v.alt.reported_amsl_m(alt) * 1000),
        round(v.alt.relative_alt_m(af.height_m) * 1000), int(af.vn * 100), int(af.ve * 100), int(af.vd * 100), hdg)


def position_target(v: Vehicle) -> Any:
    sp = v.nav.setpoint
    if sp is None or v.behaviour != M.OFFBOARD:
        h = v.nav.hold or (v.af.n, v.af.e, v.af.d)
        return mavlink2.MAVLink_position_target_local_ned_message(
            ms(v), mavlink2.MAV_FRAME_LOCAL_NED, 0x0DF8, h[0], h[1], h[2], 0, 0, 0, 0, 0, 0, v.af.yaw, 0.0)
    return mavlink2.MAVLink_position_target_local_ned_message(
        ms(v), mavlink2.MAV_FRAME_LOCAL_NED, sp.type_mask, *sp.pos, *sp.vel, *sp.acc, sp.yaw, sp.yaw_rate)


def battery(v: Vehicle) -> Any:
    cells = [int(voltage_v(v) / 4 * 1000)] * 4 + [65535] * 6
    return mavlink2.MAVLink_battery_status_message(0, 1, 1, 2500, cells, int(current_a(v) * 100), -1, -1,
                                                   int(v.af.battery * 100))


def autopilot_version(v: Vehicle) -> Any:
    caps, sw = v.autopilot.version()
    return mavlink2.MAVLink_autopilot_version_message(caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                      0x5100 + v.sysid)


def home_position(v: Vehicle) -> Any:
    return mavlink2.MAVLink_home_position_message(int(v.home.lat0 * 1e7), int(v.home.lon0 * 1e7),
                                                  round(v.alt.reported_home_amsl_m * 1000), 0.0, 0.0, 0.0,
                                                  [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(v.now() * 1e6))


def landed_state(v: Vehicle) -> int:
    b = v.behaviour
    if not v.af.armed or (v.af.landed and b != M.TAKEOFF):
        return mavlink2.MAV_LANDED_STATE_ON_GROUND
    if b == M.TAKEOFF:
        return mavlink2.MAV_LANDED_STATE_TAKEOFF
    if b == M.LAND or (b == M.RTL and v.nav.rtl_phase == "land"):
        return mavlink2.MAV_LANDED_STATE_LANDING
    return mavlink2.MAV_LANDED_STATE_IN_AIR


def extended_sys_state(v: Vehicle) -> Any:
    return mavlink2.MAVLink_extended_sys_state_message(0, landed_state(v))


# ---- gimbal -------------------------------------------------------------------------------------
def gimbal_cap_flags(v: Vehicle) -> int:
    g = v.gimbal
    flags = 32 | 64 | 128 | 256 | 512 | 1024 | 4096  # pitch axis/follow/lock, yaw axis/follow/lock, earth
    if not g.roll_forced_zero:
        flags |= 4 | 8 | 16
    if g.yaw_full_circle:
        flags |= 2048
    return flags


def _gimbal_roll_range(v: Vehicle) -> tuple[float, float]:
    c = v.gimbal.cfg
    if v.gimbal.roll_forced_zero:
        return 0.0, 0.0
    return math.radians(c.roll_min_deg), math.radians(c.roll_max_deg)


def gimbal_manager_information(v: Vehicle) -> Any:
    c = v.gimbal.cfg
    roll = _gimbal_roll_range(v)
    return mavlink2.MAVLink_gimbal_manager_information_message(
        ms(v), gimbal_cap_flags(v), 1, roll[0], roll[1], math.radians(c.pitch_min_deg),
        math.radians(c.pitch_max_deg), math.radians(c.yaw_min_deg), math.radians(c.yaw_max_deg))


def gimbal_device_information(v: Vehicle) -> Any:
    c = v.gimbal.cfg
    roll = _gimbal_roll_range(v)
    return mavlink2.MAVLink_gimbal_device_information_message(
        ms(v), b"sitl_mock", b"gimbal", b"", 1, 1, 0x5300 + v.sysid, gimbal_cap_flags(v) & 0xFFFF, 0, roll[0],
        roll[1], math.radians(c.pitch_min_deg), math.radians(c.pitch_max_deg), math.radians(c.yaw_min_deg),
        math.radians(c.yaw_max_deg), 1)


def gimbal_flags(v: Vehicle) -> int:
    return FLAG_ROLL_LOCK | FLAG_PITCH_LOCK | FLAG_YAW_IN_VEHICLE_FRAME | (FLAG_YAW_LOCK if v.gimbal.yaw_lock else 0)


def gimbal_manager_status(v: Vehicle) -> Any:
    g = v.gimbal
    return mavlink2.MAVLink_gimbal_manager_status_message(ms(v), gimbal_flags(v), 1, g.primary[0], g.primary[1],
                                                          g.secondary[0], g.secondary[1])


def gimbal_device_attitude(v: Vehicle) -> Any:
    g = v.gimbal
    rr, pr, yr = g.rates
    return mavlink2.MAVLink_gimbal_device_attitude_status_message(
        0, 0, ms(v), gimbal_flags(v), list(g.q_vehicle()), rr, pr, yr, 0, v.af.yaw, v.af.yaw_rate, 1)


# ---- camera -------------------------------------------------------------------------------------
def camera_information(v: Vehicle, dev: int = 0) -> Any:
    c = v.camera.cfg
    vendor = list(c.vendor.encode()[:32].ljust(32, b"\0"))
    model = list(c.model.encode()[:32].ljust(32, b"\0"))
    flags = mavlink2.CAMERA_CAP_FLAGS_CAPTURE_IMAGE | mavlink2.CAMERA_CAP_FLAGS_HAS_BASIC_ZOOM
    return mavlink2.MAVLink_camera_information_message(
        ms(v), vendor, model, 1, v.camera.focal_mm, c.sensor_h_mm, c.sensor_v_mm, c.resolution_h, c.resolution_v,
        0, flags, 0, b"", 1, dev)


def camera_settings(v: Vehicle, dev: int = 0) -> Any:
    return mavlink2.MAVLink_camera_settings_message(ms(v), 0, v.camera.zoom_pct, NAN, dev)


def storage_information(v: Vehicle, dev: int = 0) -> Any:
    return mavlink2.MAVLink_storage_information_message(ms(v), 1, 1, 2, 32768.0, 0.0, 32768.0, 50.0, 50.0)


def capture_status(v: Vehicle, dev: int = 0) -> Any:
    return mavlink2.MAVLink_camera_capture_status_message(ms(v), 0, 0, 0.0, 0, 32768.0, 0, dev)


def camera_fov(v: Vehicle, dev: int = 0) -> Any:
    lat, lon, alt = v.geodetic()
    q = v.camera_q_earth()
    centre = v.image_centre()
    if centre is None:
        ilat = ilon = ialt = INT32_MAX
    else:
        ilat, ilon, ialt = round(centre[0] * 1e7), round(centre[1] * 1e7), int(centre[2] * 1000.0)
    return mavlink2.MAVLink_camera_fov_status_message(
        ms(v), round(lat * 1e7), round(lon * 1e7), round(alt * 1000), ilat, ilon, ialt, list(q),
        math.degrees(v.camera.hfov_rad()), math.degrees(v.camera.vfov_rad()), dev)


Builder = Callable[["Vehicle"], Any]

#: message id -> (builder, the component that sends it)
BUILDERS: dict[int, tuple[Builder, int]] = {
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT: (heartbeat, COMP_AUTOPILOT),
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: (sys_status, COMP_AUTOPILOT),
    mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT: (gps_raw, COMP_AUTOPILOT),
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: (attitude, COMP_AUTOPILOT),
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: (local_position, COMP_AUTOPILOT),
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: (global_position, COMP_AUTOPILOT),
    mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: (position_target, COMP_AUTOPILOT),
    mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: (battery, COMP_AUTOPILOT),
    mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION: (autopilot_version, COMP_AUTOPILOT),
    mavlink2.MAVLINK_MSG_ID_HOME_POSITION: (home_position, COMP_AUTOPILOT),
    mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: (extended_sys_state, COMP_AUTOPILOT),
    mavlink2.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION: (gimbal_manager_information, COMP_AUTOPILOT),
    mavlink2.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS: (gimbal_manager_status, COMP_AUTOPILOT),
    mavlink2.MAVLINK_MSG_ID_GIMBAL_DEVICE_INFORMATION: (gimbal_device_information, COMP_AUTOPILOT),
    mavlink2.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: (gimbal_device_attitude, COMP_AUTOPILOT),
    mavlink2.MAVLINK_MSG_ID_CAMERA_INFORMATION: (camera_information, COMP_CAMERA),
    mavlink2.MAVLINK_MSG_ID_CAMERA_SETTINGS: (camera_settings, COMP_CAMERA),
    mavlink2.MAVLINK_MSG_ID_STORAGE_INFORMATION: (storage_information, COMP_CAMERA),
    mavlink2.MAVLINK_MSG_ID_CAMERA_CAPTURE_STATUS: (capture_status, COMP_CAMERA),
    mavlink2.MAVLINK_MSG_ID_CAMERA_FOV_STATUS: (camera_fov, COMP_CAMERA),
}
#: the camera's messages (a REQUEST_MESSAGE or SET_MESSAGE_INTERVAL for one with target 0 goes to the camera)
CAMERA_MESSAGES = frozenset(mid for mid, (_, comp) in BUILDERS.items() if comp == COMP_CAMERA)
