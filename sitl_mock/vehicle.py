"""One simulated multicopter: kinematics, flight modes, commands, parameters, telemetry, gimbal, camera.

All behaviour here runs on the simulation clock (sim seconds, scaled by ``--speed``). The vehicle never
blocks: it is stepped by the simulator's tick and fed decoded MAVLink messages by its links.
"""

from __future__ import annotations

import math
import os
import random
import sys
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from . import modes as M
from .altitude import altitude_for
from .camera_model import CameraModel
from .config import SimConfig, VehicleConfig
from .faults import Faults
from .geometry import (
    LocalTangentPlane,
    quat_from_euler_zyx,
    quat_rotate,
    wrap_pi,
)
from .gimbal_model import FLAG_PITCH_LOCK, FLAG_ROLL_LOCK, FLAG_YAW_IN_VEHICLE_FRAME, FLAG_YAW_LOCK, GimbalModel
from .link import Link, new_signing_timestamp
from .params import REAL32, ParamStore

_DEBUG = bool(os.environ.get("SITL_MOCK_DEBUG"))
NAN = float("nan")
G = 9.80665
INT32_MAX = 2**31 - 1

# MAV_RESULT
ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4

# MAV_CMD
CMD_NAV_RTL, CMD_NAV_LAND, CMD_NAV_TAKEOFF = 20, 21, 22
CMD_DO_SET_MODE = 176
CMD_DO_SET_HOME = 179
CMD_ARM_DISARM = 400
CMD_GET_HOME_POSITION = 410
CMD_GET_MESSAGE_INTERVAL, CMD_SET_MESSAGE_INTERVAL, CMD_REQUEST_MESSAGE = 510, 511, 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
CMD_REQUEST_CAMERA_INFORMATION, CMD_REQUEST_CAMERA_SETTINGS = 521, 522
CMD_REQUEST_STORAGE_INFORMATION, CMD_REQUEST_CAMERA_CAPTURE_STATUS = 525, 527
CMD_SET_CAMERA_MODE, CMD_SET_CAMERA_ZOOM = 530, 531
CMD_GIMBAL_MANAGER_PITCHYAW, CMD_GIMBAL_MANAGER_CONFIGURE = 1000, 1001
FORCE_MAGIC = 21196
CAMERA_COMMANDS = {CMD_REQUEST_CAMERA_INFORMATION, CMD_REQUEST_CAMERA_SETTINGS,
                   CMD_REQUEST_STORAGE_INFORMATION, CMD_REQUEST_CAMERA_CAPTURE_STATUS,
                   CMD_SET_CAMERA_MODE, CMD_SET_CAMERA_ZOOM}

# message ids
MSG_HEARTBEAT, MSG_SYS_STATUS, MSG_PARAM_VALUE, MSG_GPS_RAW_INT = 0, 1, 22, 24
MSG_ATTITUDE, MSG_LOCAL_POSITION_NED, MSG_GLOBAL_POSITION_INT = 30, 32, 33
MSG_POSITION_TARGET_LOCAL_NED, MSG_BATTERY_STATUS, MSG_AUTOPILOT_VERSION = 85, 147, 148
MSG_HOME_POSITION, MSG_EXTENDED_SYS_STATE, MSG_MESSAGE_INTERVAL = 242, 245, 244
MSG_CAMERA_INFORMATION, MSG_CAMERA_SETTINGS, MSG_STORAGE_INFORMATION = 259, 260, 261
MSG_CAMERA_CAPTURE_STATUS, MSG_CAMERA_FOV_STATUS = 262, 271
MSG_GIMBAL_MANAGER_INFORMATION, MSG_GIMBAL_MANAGER_STATUS = 280, 281
MSG_GIMBAL_DEVICE_INFORMATION, MSG_GIMBAL_DEVICE_ATTITUDE_STATUS = 283, 285
CAMERA_MESSAGES = {MSG_CAMERA_INFORMATION, MSG_CAMERA_SETTINGS, MSG_STORAGE_INFORMATION,
                   MSG_CAMERA_CAPTURE_STATUS, MSG_CAMERA_FOV_STATUS}

COMP_AUTOPILOT, COMP_CAMERA = 1, 100

# Default stream intervals (sim seconds; 0 = not streamed). Close to PX4's "onboard" link, thinned so
# that 32 vehicles stay cheap: ~70 messages/s per vehicle.
DEFAULT_RATES_HZ: dict[int, float] = {
    MSG_HEARTBEAT: 1.0,
    MSG_SYS_STATUS: 1.0,
    MSG_GPS_RAW_INT: 2.0,
    MSG_ATTITUDE: 10.0,
    MSG_LOCAL_POSITION_NED: 10.0,
    MSG_GLOBAL_POSITION_INT: 10.0,
    MSG_POSITION_TARGET_LOCAL_NED: 5.0,
    MSG_BATTERY_STATUS: 1.0,
    MSG_HOME_POSITION: 0.5,
    MSG_EXTENDED_SYS_STATE: 2.0,
    MSG_GIMBAL_MANAGER_STATUS: 5.0,
    MSG_GIMBAL_DEVICE_ATTITUDE_STATUS: 10.0,
    MSG_CAMERA_SETTINGS: 2.0,
    MSG_CAMERA_FOV_STATUS: 2.0,
}

# Vehicle motion model constants
POS_GAIN = 1.0  # 1/s: position error -> velocity command
VEL_TAU = 0.5  # s: first-order velocity response
YAW_GAIN = 2.0  # 1/s
YAW_RATE_TAU = 0.2  # s
ACC_Z_MAX = 3.0  # m/s^2


def _i(v: float, default: int = 0) -> int:
    """int() of a command parameter; NaN (MAVLink's 'unset') and infinities give ``default``."""
    return round(v) if math.isfinite(v) else default


@dataclass
class Setpoint:
    """An external position/velocity target in local NED (NaN = not controlled on that axis)."""

    pos: tuple[float, float, float]
    vel: tuple[float, float, float]
    acc: tuple[float, float, float]
    yaw: float
    yaw_rate: float
    auto_yaw: bool  # ArduPilot: neither yaw nor yaw rate given -> face the direction of travel
    frame: int
    type_mask: int
    t: float
    velocity_type: bool  # subject to ArduPilot's GUID_TIMEOUT


class Vehicle:
    """A PX4- or ArduPilot-flavoured multicopter with a gimbal manager (comp 1) and a camera (comp 100)."""

    def __init__(self, cfg: VehicleConfig, sim: SimConfig, now: Callable[[], float],
                 origin: LocalTangentPlane) -> None:
        self.cfg = cfg
        self.sim = sim
        self.now = now
        self.px4 = cfg.autopilot == "px4"
        self.sysid = cfg.sysid
        self.params = ParamStore(cfg.autopilot, self.sysid, cfg.params)
        self.rng = random.Random(cfg.seed if cfg.seed is not None else 1000 + cfg.instance)
        self.faults = Faults(loss_pct=cfg.loss_pct, latency_ms=cfg.latency_ms, jitter_ms=cfg.jitter_ms)
        self.gimbal = GimbalModel(cfg.gimbal_config(), roll_forced_zero=not self.px4)
        self.camera = CameraModel(cfg.camera)
        self.origin = origin
        lat, lon, _ = origin.enu_to_geodetic(cfg.spawn_e_m, cfg.spawn_n_m, 0.0)
        self.alt = altitude_for(cfg.home_alt_m, cfg.ground_m, cfg.amsl_bias_m, cfg.seed if cfg.seed is not None
                                else 1000 + cfg.instance)  # ground, home, GPS altitude bias (altitude.py)
        self.home = LocalTangentPlane(lat, lon, self.alt.launch_amsl_m)
        # state, local NED about the vehicle's own home (its spawn point)
        self.n = self.e = self.d = 0.0
        self.vn = self.ve = self.vd = 0.0
        self.an = self.ae = 0.0
        self.yaw = math.radians(cfg.spawn_yaw_deg)
        self.yaw_rate = 0.0
        self.armed = False
        self.landed = True
        self.mode = "AUTO.LOITER" if self.px4 else "STABILIZE"
        self.battery = 1.0
        self.setpoint: Setpoint | None = None
        self._sp_times: deque[float] = deque(maxlen=64)
        self._last_sp_time = -1e9
        self._hold: tuple[float, float, float] | None = None
        self._takeoff_alt = 0.0
        self._rtl_phase = "climb"
        self._arm_time = 0.0
        self._took_off = False
        self._landed_since: float | None = None
        self._gps_lost_since: float | None = None
        self._last_gcs_hb = -1.0
        self._failsafe_reason = ""
        self._mode_since = 0.0  # sim time of the last mode change
        self._guided_stop_t: float | None = None  # sim time GUID_TIMEOUT last stopped the vehicle
        self._fence_breached = False
        self.events: deque[str] = deque(maxlen=50)
        # MAVLink encoders, one per component
        self.enc = {COMP_AUTOPILOT: mavlink2.MAVLink(None, self.sysid, COMP_AUTOPILOT),
                    COMP_CAMERA: mavlink2.MAVLink(None, self.sysid, COMP_CAMERA)}
        if sim.signing_key is not None:
            for link_id, enc in enumerate(self.enc.values()):
                enc.signing.secret_key = sim.signing_key
                enc.signing.sign_outgoing = True
                enc.signing.link_id = link_id
                enc.signing.timestamp = new_signing_timestamp()
        self.links: list[Link] = []
        # per link, as PX4 and ArduPilot keep rates per MAVLink instance: id -> [interval_s, next_due]
        self.streams: dict[Link, dict[int, list[float]]] = {}
        self._tx_seq: dict[tuple[int, int], int] = {}  # (id(link), component) -> next sequence number
        self.builders: dict[int, tuple[Callable[[], Any], int]] = {
            MSG_HEARTBEAT: (self._m_heartbeat, COMP_AUTOPILOT),
            MSG_SYS_STATUS: (self._m_sys_status, COMP_AUTOPILOT),
            MSG_GPS_RAW_INT: (self._m_gps_raw, COMP_AUTOPILOT),
            MSG_ATTITUDE: (self._m_attitude, COMP_AUTOPILOT),
            MSG_LOCAL_POSITION_NED: (self._m_local_position, COMP_AUTOPILOT),
            MSG_GLOBAL_POSITION_INT: (self._m_global_position, COMP_AUTOPILOT),
            MSG_POSITION_TARGET_LOCAL_NED: (self._m_position_target, COMP_AUTOPILOT),
            MSG_BATTERY_STATUS: (self._m_battery, COMP_AUTOPILOT),
            MSG_AUTOPILOT_VERSION: (self._m_autopilot_version, COMP_AUTOPILOT),
            MSG_HOME_POSITION: (self._m_home_position, COMP_AUTOPILOT),
            MSG_EXTENDED_SYS_STATE: (self._m_extended_sys_state, COMP_AUTOPILOT),
            MSG_GIMBAL_MANAGER_INFORMATION: (self._m_gimbal_manager_information, COMP_AUTOPILOT),
            MSG_GIMBAL_MANAGER_STATUS: (self._m_gimbal_manager_status, COMP_AUTOPILOT),
            MSG_GIMBAL_DEVICE_INFORMATION: (self._m_gimbal_device_information, COMP_AUTOPILOT),
            MSG_GIMBAL_DEVICE_ATTITUDE_STATUS: (self._m_gimbal_device_attitude, COMP_AUTOPILOT),
            MSG_CAMERA_INFORMATION: (self._m_camera_information, COMP_CAMERA),
            MSG_CAMERA_SETTINGS: (self._m_camera_settings, COMP_CAMERA),
            MSG_STORAGE_INFORMATION: (self._m_storage_information, COMP_CAMERA),
            MSG_CAMERA_CAPTURE_STATUS: (self._m_capture_status, COMP_CAMERA),
            MSG_CAMERA_FOV_STATUS: (self._m_camera_fov, COMP_CAMERA),
        }
        self._cam_hb_due = 0.0
        self.sent: dict[int, int] = {}
        self.rx_errors = 0
        self._geo_cache_t = -1.0
        self._geo: tuple[float, float, float] = (lat, lon, self.alt.launch_amsl_m)
        self.handlers: dict[str, Callable[[Any, Link], None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_set_position_target_local,
            "GIMBAL_MANAGER_SET_ATTITUDE": self._on_gimbal_set_attitude,
            "GIMBAL_MANAGER_SET_PITCHYAW": self._on_gimbal_set_pitchyaw,
            "TIMESYNC": self._on_timesync,
        }

    # =============================================================================================
    # plumbing
    # =============================================================================================
    def attach(self, link: Link) -> None:
        self.links.append(link)
        self.streams[link] = {mid: [1.0 / hz, 0.0] for mid, hz in DEFAULT_RATES_HZ.items()}

    def _emit(self, msg: Any, comp: int = COMP_AUTOPILOT, link: Link | list[Link] | None = None) -> None:
        """Send on ``link`` (one, several, or None: every link), each with its own sequence numbers: PX4
        and ArduPilot count them per MAVLink channel, so a receiver's gaps are its own losses only."""
        enc = self.enc[comp]
        for lk in self.links if link is None else (link if isinstance(link, list) else [link]):
            key = (id(lk), comp)
            enc.seq = self._tx_seq.get(key, 0)
            buf = msg.pack(enc)
            self._tx_seq[key] = (enc.seq + 1) & 0xFF
            lk.send(buf)
        mid = msg.get_msgId()
        self.sent[mid] = self.sent.get(mid, 0) + 1

    def _event(self, text: str, severity: int = 6) -> None:
        self.events.append(f"{self.now():.2f} {text}")
        self._emit(mavlink2.MAVLink_statustext_message(severity, text[:50].encode()))

    def _ms(self) -> int:
        return int(self.now() * 1000.0) & 0xFFFFFFFF

    @property
    def behaviour(self) -> str:
        return M.behaviour(self.cfg.autopilot, self.mode)

    @property
    def gps_ok(self) -> bool:
        return not self.faults.gps_loss

    def geodetic(self) -> tuple[float, float, float]:
        """(lat, lon, alt AMSL) of the true position (cached per tick)."""
        t = self.now()
        if t != self._geo_cache_t:
            self._geo = self.home.enu_to_geodetic(self.e, self.n, -self.d)
            self._geo_cache_t = t
        return self._geo

    def _noise(self) -> float:
        s = self.cfg.position_noise_m
        return self.rng.gauss(0.0, s) if s > 0.0 else 0.0

    # =============================================================================================
    # the tick
    # =============================================================================================
    def step(self, t: float, dt: float) -> None:
        """Advance physics and logic by dt sim seconds, then send the telemetry that is due."""
        if dt > 0.0:
            self._logic(t)
            self._physics(dt)
            self.gimbal.stuck = self.faults.gimbal_stuck
            self.gimbal.step(dt, self.yaw)
            self.camera.step(dt)
            if self.camera.settled_pending:
                self.camera.settled_pending = False
                self._emit(self._m_camera_settings(), COMP_CAMERA)
        self._telemetry(t)

    def _telemetry(self, t: float) -> None:
        due: dict[int, list[Link]] = {}  # message id -> the links it is due on now
        for lk in self.links:
            for mid, st in self.streams[lk].items():
                interval = st[0]
                if interval <= 0.0 or t < st[1]:
                    continue
                st[1] += interval
                if st[1] < t:
                    st[1] = t + interval
                due.setdefault(mid, []).append(lk)
        for mid, links in due.items():
            if mid == MSG_GLOBAL_POSITION_INT and not self.gps_ok:
                continue  # no global position estimate without GPS
            builder, comp = self.builders[mid]
            self._emit(builder(), comp, links)
        if t >= self._cam_hb_due:
            self._cam_hb_due = t + 1.0
            self._emit(mavlink2.MAVLink_heartbeat_message(30, 8, 0, 0, 4, 3), COMP_CAMERA)

    # ---- mode logic, failsafes ------------------------------------------------------------------
    def set_mode(self, mode: str, reason: str = "") -> None:
        if mode == self.mode:
            return
        self.mode = mode
        self._mode_since = self.now()
        self._hold = None
        b = self.behaviour
        if b == M.OFFBOARD:
            # PX4 publishes a trajectory setpoint only once in OFFBOARD: the next one received counts.
            self.setpoint = None
        if b == M.RTL:
            self._rtl_phase = "climb"
        if reason:
            self._event(f"{mode}: {reason}", 4)

    def _logic(self, t: float) -> None:
        p = self.params
        b = self.behaviour
        airborne = self.armed and not self.landed
        if self.px4:
            if b == M.OFFBOARD and t - self._last_sp_time > p["COM_OF_LOSS_T"]:
                act = _i(p["COM_OBL_RC_ACT"])
                # an undefined value falls back to Position (failsafe.cpp, fromOffboardLossActParam); 2 is
                # Stabilized on PX4, flown here as Position (no Stabilized mode in this model)
                target = {0: "POSCTL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO.RTL", 4: "AUTO.LAND",
                          5: "AUTO.LOITER"}.get(act, None if act in (6, 7) else "POSCTL")
                self._failsafe_reason = "offboard lost"
                if target is None:  # 6 Terminate, 7 Disarm: motors off
                    self._disarm("offboard lost")
                else:
                    self.set_mode(target, "offboard setpoints lost")
            dll = _i(p["NAV_DLL_ACT"])
            if dll and airborne and self._last_gcs_hb > 0 and t - self._last_gcs_hb > p["COM_DL_LOSS_T"]:
                target = {1: "AUTO.LOITER", 2: "AUTO.RTL", 3: "AUTO.LAND"}.get(dll)
                if target and self.mode != target and self.behaviour not in (M.LAND, M.RTL):
                    self._failsafe_reason = "data link lost"
                    self.set_mode(target, "data link lost")
        else:
            sp = self.setpoint
            if b == M.OFFBOARD and sp is not None and sp.velocity_type and t - sp.t > p["GUID_TIMEOUT"]:
                self.setpoint = None  # stop; stay in GUIDED
                self._guided_stop_t = t
                self._hold = None
            fs = _i(p["FS_GCS_ENABLE"])
            if fs and airborne and self._last_gcs_hb > 0 and t - self._last_gcs_hb > p["FS_GCS_TIMEOUT"]:
                target = "LAND" if fs == 5 else "RTL"
                if self.behaviour not in (M.LAND, M.RTL):
                    self._failsafe_reason = "GCS lost"
                    self.set_mode(target, "GCS failsafe")
        # GPS loss: no position estimate -> land
        if self.faults.gps_loss:
            if self._gps_lost_since is None:
                self._gps_lost_since = t
            elif airborne and t - self._gps_lost_since > 1.0 and self.behaviour != M.LAND:
                self._failsafe_reason = "GPS lost"
                self.set_mode("AUTO.LAND" if self.px4 else "LAND", "position lost")
        else:
            self._gps_lost_since = None
        self._geofence(airborne)
        # auto-disarm on the ground
        if self.armed and self.landed:
            if self._landed_since is None:
                self._landed_since = t
            since = t - self._landed_since
            if self.behaviour == M.LAND and self._took_off:
                delay = p["COM_DISARM_LAND"] if self.px4 else 1.0
            elif self.px4:
                delay = p["COM_DISARM_PRFLT"] if not self._took_off else p["COM_DISARM_LAND"]
            else:
                delay = p["DISARM_DELAY"]
            climbing = self.behaviour == M.TAKEOFF or (self.behaviour == M.OFFBOARD and self._wants_climb())
            if delay > 0 and since > delay and not climbing:
                self._disarm("auto disarm")
        else:
            self._landed_since = None

    def _wants_climb(self) -> bool:
        sp = self.setpoint
        if sp is None:
            return False
        if math.isfinite(sp.pos[2]) and sp.pos[2] < self.d - 0.2:
            return True
        return math.isfinite(sp.vel[2]) and sp.vel[2] < -0.1

    def _geofence(self, airborne: bool) -> None:
        p = self.params
        horiz = math.hypot(self.n, self.e)
        alt = -self.d
        if self.px4:
            hmax, vmax = p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"]
            breach = (hmax > 0 and horiz > hmax) or (vmax > 0 and alt > vmax)
            action = _i(p["GF_ACTION"])
            target = {2: "AUTO.LOITER", 3: "AUTO.RTL", 5: "AUTO.LAND"}.get(action)
            terminate = action == 4
        else:
            breach = p["FENCE_ENABLE"] > 0 and (horiz > p["FENCE_RADIUS"] or alt > p["FENCE_ALT_MAX"])
            action = _i(p["FENCE_ACTION"])
            target = {1: "RTL", 2: "LAND", 4: "BRAKE"}.get(action)
            terminate = False
        if breach and not self._fence_breached and airborne:
            self._failsafe_reason = "geofence"
            if terminate:
                self._disarm("geofence terminate")
            elif target and self.behaviour not in (M.LAND, M.RTL):
                self.set_mode(target, "geofence breach")
        self._fence_breached = breach

    def _disarm(self, reason: str) -> None:
        if self.armed:
            self.armed = False
            self._event(f"Disarmed: {reason}", 5)

    # ---- control and kinematics -----------------------------------------------------------------
    def _limits(self) -> tuple[float, float, float, float, float]:
        """(xy speed, climb, descent, xy accel, yaw rate rad/s)."""
        p = self.params
        if self.px4:
            return (p["MPC_XY_VEL_MAX"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"], p["MPC_ACC_HOR_MAX"],
                    math.radians(p["MPC_YAWRAUTO_MAX"]))
        return (p["WPNAV_SPEED"] / 100.0, p["WPNAV_SPEED_UP"] / 100.0, p["WPNAV_SPEED_DN"] / 100.0,
                p["WPNAV_ACCEL"] / 100.0, math.radians(p["ATC_RATE_Y_MAX"]))

    def _takeoff_climb_m_s(self, up_max: float) -> float:
        """Take-off climb rate. PX4 (``FlightTaskAuto``, ``MulticopterPositionControl::parameters_update``):
        MPC_TKO_SPEED, capped at MPC_Z_VEL_MAX_UP, below MPC_LAND_ALT1, then MPC_Z_VEL_MAX_UP. ArduPilot: the
        position controller's climb limit (WPNAV_SPEED_UP)."""
        if not self.px4:
            return up_max
        p = self.params
        if -self.d < p["MPC_LAND_ALT1"]:
            return min(p["MPC_TKO_SPEED"], up_max)
        return up_max

    def _land_descent_m_s(self, dn_max: float) -> float:
        """Landing descent rate at this height. PX4 (``FlightTaskAuto::_prepareLandSetpoints``): MPC_LAND_SPEED
        (capped at MPC_Z_VEL_MAX_DN) below MPC_LAND_ALT2, MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1, linear between.
        ArduPilot (``Mode::land_run_vertical_control``): LAND_SPEED below LAND_ALT_LOW, above it LAND_SPEED_HIGH
        (0: WPNAV_SPEED_DN), never slower than LAND_SPEED (the sqrt controller's blend is a step here)."""
        p = self.params
        height = -self.d
        if self.px4:
            slow = min(p["MPC_LAND_SPEED"], dn_max)
            lo, hi = p["MPC_LAND_ALT2"], p["MPC_LAND_ALT1"]
            if height <= lo:
                return slow
            if height >= hi:  # (also when ALT1 <= ALT2, as PX4's math::interpolate has it)
                return dn_max
            return slow + (dn_max - slow) * (height - lo) / (hi - lo)
        slow = abs(p["LAND_SPEED"]) / 100.0
        if height * 100.0 < max(p["LAND_ALT_LOW"], 100.0):
            return slow
        fast = p["LAND_SPEED_HIGH"] / 100.0 if p["LAND_SPEED_HIGH"] > 0 else dn_max
        return max(fast, slow)

    def _hold_point(self) -> tuple[float, float, float] | None:
        """Brake first, then hold the point where the vehicle stopped."""
        if self._hold is None and math.hypot(math.hypot(self.vn, self.ve), self.vd) < 0.3:
            self._hold = (self.n, self.e, self.d)
        return self._hold

    def _control(self) -> tuple[float, float, float, float | None, float | None, bool]:
        """Velocity command NED, yaw target, yaw-rate target and auto-yaw for the current behaviour."""
        b = self.behaviour
        p = self.params
        xy_max, up_max, dn_max, _, _ = self._limits()
        if b == M.TAKEOFF:
            speed = self._takeoff_climb_m_s(up_max)
            err = -self._takeoff_alt - self.d
            vd = max(-speed, min(dn_max, POS_GAIN * err))
            hp0: tuple[float, float, float] = self._hold or (self.n, self.e, self.d)
            hp = hp0
            self._hold = (hp[0], hp[1], -self._takeoff_alt)
            if abs(err) < 0.1 and self.px4:  # PX4: takeoff done -> Hold
                self.set_mode("AUTO.LOITER")
                self._hold = (hp[0], hp[1], -self._takeoff_alt)
            return (POS_GAIN * (hp[0] - self.n), POS_GAIN * (hp[1] - self.e), vd, None, 0.0, False)
        if b == M.LAND:
            lp = self._hold_point()
            if lp is None:
                return (0.0, 0.0, 0.0, None, 0.0, False)
            return (POS_GAIN * (lp[0] - self.n), POS_GAIN * (lp[1] - self.e), self._land_descent_m_s(dn_max), None,
                    0.0, False)
        if b == M.RTL:
            rtl_alt = p["RTL_RETURN_ALT"] if self.px4 else p["RTL_ALT"] / 100.0
            cruise = p["MPC_XY_CRUISE"] if self.px4 else xy_max
            if self._rtl_phase == "climb":
                target_d = min(self.d, -rtl_alt)
                if self.d <= target_d + 0.3:
                    self._rtl_phase = "return"
                hp = self._hold_point() or (self.n, self.e, self.d)
                return (POS_GAIN * (hp[0] - self.n), POS_GAIN * (hp[1] - self.e),
                        POS_GAIN * (target_d - self.d), None, 0.0, False)
            dist = math.hypot(self.n, self.e)
            if self._rtl_phase == "return":
                if dist < 0.5:
                    self._rtl_phase = "land"
                    self._hold = (0.0, 0.0, self.d)
                k = min(1.0, cruise / max(dist * POS_GAIN, 1e-9))
                yaw_t = math.atan2(-self.e, -self.n) if dist > 2.0 else None
                return (-self.n * POS_GAIN * k, -self.e * POS_GAIN * k, 0.0, yaw_t, None if yaw_t else 0.0,
                        False)
            return (-POS_GAIN * self.n, -POS_GAIN * self.e, self._land_descent_m_s(dn_max), None, 0.0, False)
        if b == M.OFFBOARD and self.setpoint is not None:
            sp = self.setpoint
            here = (self.n, self.e, self.d)
            v = []
            for i in range(3):
                pos, vel = sp.pos[i], sp.vel[i]
                if math.isfinite(pos):
                    cmd = POS_GAIN * (pos - here[i]) + (vel if math.isfinite(vel) else 0.0)
                elif math.isfinite(vel):
                    cmd = vel
                elif math.isfinite(sp.acc[i]):
                    cmd = (self.vn, self.ve, self.vd)[i] + sp.acc[i] * VEL_TAU
                else:
                    hold: tuple[float, float, float] = self._hold or here
                    self._hold = hold
                    cmd = POS_GAIN * (hold[i] - here[i])
                v.append(cmd)
            return (v[0], v[1], v[2], sp.yaw if math.isfinite(sp.yaw) else None,
                    sp.yaw_rate if math.isfinite(sp.yaw_rate) else None, sp.auto_yaw)
        # hold (and offboard/guided without a setpoint): brake, then hold position
        h = self._hold_point()
        if h is None:
            return (0.0, 0.0, 0.0, None, 0.0, False)
        return (POS_GAIN * (h[0] - self.n), POS_GAIN * (h[1] - self.e), POS_GAIN * (h[2] - self.d),
                None, 0.0, False)

    def _physics(self, dt: float) -> None:
        if not self.armed:
            if self.d < 0.0:  # motors off in the air: fall
                self.vd = min(self.vd + G * dt, 30.0)
                self.vn *= 0.98
                self.ve *= 0.98
            else:
                self.vn = self.ve = self.vd = 0.0
            self._integrate(dt)
            self.yaw_rate = 0.0
            self.an = self.ae = 0.0
            return
        vn_c, ve_c, vd_c, yaw_t, yaw_rate_t, auto_yaw = self._control()
        xy_max, up_max, dn_max, acc_xy, yaw_rate_max = self._limits()
        h = math.hypot(vn_c, ve_c)
        if h > xy_max:
            vn_c, ve_c = vn_c * xy_max / h, ve_c * xy_max / h
        vd_c = max(-up_max, min(dn_max, vd_c))
        if self.landed and vd_c >= 0.0:
            vn_c = ve_c = 0.0  # on the ground nothing moves until it climbs
        wn, we = self.cfg.wind_ne_m_s
        # the controller rejects most of the wind; a small steady error remains
        an = (vn_c + 0.1 * wn - self.vn) / VEL_TAU
        ae = (ve_c + 0.1 * we - self.ve) / VEL_TAU
        a = math.hypot(an, ae)
        if a > acc_xy:
            an, ae = an * acc_xy / a, ae * acc_xy / a
        ad = max(-ACC_Z_MAX, min(ACC_Z_MAX, (vd_c - self.vd) / VEL_TAU))
        self.vn += an * dt
        self.ve += ae * dt
        self.vd += ad * dt
        self.an, self.ae = an, ae
        # yaw
        if yaw_t is not None:
            rate_c = YAW_GAIN * wrap_pi(yaw_t - self.yaw)
        elif yaw_rate_t is not None:
            rate_c = yaw_rate_t
        elif auto_yaw and math.hypot(self.vn, self.ve) > 1.0:
            rate_c = YAW_GAIN * wrap_pi(math.atan2(self.ve, self.vn) - self.yaw)
        else:
            rate_c = 0.0
        if self.landed:
            rate_c = 0.0
        rate_c = max(-yaw_rate_max, min(yaw_rate_max, rate_c))
        self.yaw_rate += (rate_c - self.yaw_rate) * min(1.0, dt / YAW_RATE_TAU)
        self.yaw = wrap_pi(self.yaw + self.yaw_rate * dt)
        self._integrate(dt)
        # battery
        self.battery = max(0.0, self.battery - dt / self.cfg.battery_capacity_s * (0.1 if self.landed else 1.0))

    def _integrate(self, dt: float) -> None:
        self.n += self.vn * dt
        self.e += self.ve * dt
        self.d += self.vd * dt
        if self.d >= 0.0:
            self.d = 0.0
            if self.vd > 0.0:
                self.vd = 0.0
            if not self.landed:
                self.landed = True
                self.vn = self.ve = 0.0
                self._event("Landed")
        elif self.d < -0.05 and self.landed:
            self.landed = False
            self._took_off = True

    def attitude(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) rad from the horizontal acceleration (a multicopter tilts to accelerate)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        a_fwd = c * self.an + s * self.ae
        a_right = -s * self.an + c * self.ae
        return math.atan2(a_right, G), -math.atan2(a_fwd, G), self.yaw

    # =============================================================================================
    # incoming messages
    # =============================================================================================
    def handle(self, msg: Any, link: Link) -> None:
        if _DEBUG:
            print(f"[sitl_mock {self.sysid}] <- {msg}", file=sys.stderr)
        h = self.handlers.get(msg.get_type())
        if h is not None:
            try:
                h(msg, link)
            except Exception as exc:  # a malformed message must not take the vehicle down
                self.rx_errors += 1
                print(f"[sitl_mock {self.sysid}] error handling {msg.get_type()}: {exc!r}", file=sys.stderr)

    def _on_heartbeat(self, msg: Any, link: Link) -> None:
        # a ground station (MAV_TYPE_GCS) or an onboard controller keeps the data-link failsafes quiet
        if msg.get_srcSystem() != self.sysid and msg.type in (6, 18):
            self._last_gcs_hb = self.now()

    def _on_timesync(self, msg: Any, link: Link) -> None:
        if msg.tc1 == 0:
            self._emit(mavlink2.MAVLink_timesync_message(int(self.now() * 1e9), msg.ts1), link=link)

    def _ack(self, link: Link, command: int, result: int, sender: tuple[int, int], comp: int,
             param2: int = 0) -> None:
        if self.faults.take_ack_drop(command):
            return
        self._emit(mavlink2.MAVLink_command_ack_message(command, result, 0, param2, sender[0], sender[1]),
                   comp, link)

    def _targets_me(self, target_system: int) -> bool:
        return target_system in (0, self.sysid)

    def _on_command_long(self, msg: Any, link: Link) -> None:
        if not self._targets_me(msg.target_system):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg, link, msg.command, msg.target_component, params)

    def _on_command_int(self, msg: Any, link: Link) -> None:
        if not self._targets_me(msg.target_system):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z)
        self._command(msg, link, msg.command, msg.target_component, params)

    def _command(self, msg: Any, link: Link, cmd: int, target_comp: int, p: tuple[float, ...]) -> None:
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        to_camera = target_comp == COMP_CAMERA or (
            target_comp == 0 and (cmd in CAMERA_COMMANDS or (cmd in (CMD_REQUEST_MESSAGE, CMD_SET_MESSAGE_INTERVAL)
                                                            and _i(p[0]) in CAMERA_MESSAGES)))
        if to_camera:
            self._camera_command(link, cmd, p, sender)
            return
        proxied = target_comp == COMP_AUTOPILOT and self.cfg.camera_proxy and (
            cmd in CAMERA_COMMANDS or (cmd == CMD_REQUEST_MESSAGE and _i(p[0]) in CAMERA_MESSAGES))
        if proxied:
            self._camera_command(link, cmd, p, sender, proxy=True)
            return
        if target_comp not in (0, COMP_AUTOPILOT):
            return
        result, after = self._autopilot_command(cmd, p, sender, link)
        self._ack(link, cmd, result, sender, COMP_AUTOPILOT)
        if after is not None:
            after()

    def _autopilot_command(self, cmd: int, p: tuple[float, ...], sender: tuple[int, int],
                           link: Link) -> tuple[int, Callable[[], None] | None]:
        if cmd == CMD_ARM_DISARM:
            return self._cmd_arm(p), None
        if cmd == CMD_DO_SET_MODE:
            return self._cmd_set_mode(p[0], p[1], p[2]), None
        if cmd == CMD_NAV_TAKEOFF:
            return self._cmd_takeoff(p[6]), None
        if cmd == CMD_NAV_LAND:
            if not self.armed or self.landed:
                return (TEMP_REJECTED if self.px4 else FAILED), None
            self.set_mode("AUTO.LAND" if self.px4 else "LAND")
            return ACCEPTED, None
        if cmd == CMD_NAV_RTL:
            if not self.armed or self.landed:
                return (TEMP_REJECTED if self.px4 else FAILED), None
            self.set_mode("AUTO.RTL" if self.px4 else "RTL")
            return ACCEPTED, None
        if cmd == CMD_SET_MESSAGE_INTERVAL:
            return self._cmd_set_interval(_i(p[0]), p[1], COMP_AUTOPILOT, link), None
        if cmd == CMD_GET_MESSAGE_INTERVAL:
            return ACCEPTED, lambda: self._send_interval(_i(p[0]), link)
        if cmd == CMD_REQUEST_MESSAGE:
            return self._cmd_request_message(_i(p[0]), p[1], COMP_AUTOPILOT, link)
        if cmd == CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return ACCEPTED, lambda: self._emit(self._m_autopilot_version(), link=link)
        if cmd == CMD_GET_HOME_POSITION:
            return ACCEPTED, lambda: self._emit(self._m_home_position(), link=link)
        if cmd == CMD_DO_SET_HOME:
            return self.set_home(p), None
        if cmd == CMD_GIMBAL_MANAGER_CONFIGURE:
            if _i(p[6]) not in (0, 1):
                return DENIED, None
            self.gimbal.configure(sender, p[0], p[1], p[2], p[3])
            return ACCEPTED, lambda: self._emit(self._m_gimbal_manager_status())
        if cmd == CMD_GIMBAL_MANAGER_PITCHYAW:
            if _i(p[6]) not in (0, 1):
                return DENIED, None
            if not self.gimbal.in_control(*sender):
                self.gimbal.ignored_setpoints += 1
                return DENIED, None
            self.gimbal.set_pitch_yaw(math.radians(p[0]), math.radians(p[1]), math.radians(p[2]),
                                      math.radians(p[3]), _i(p[4]), both_required=not self.px4)
            return ACCEPTED, None
        return UNSUPPORTED, None

    def _cmd_arm(self, p: tuple[float, ...]) -> int:
        force = _i(p[1]) == FORCE_MAGIC
        refuse = TEMP_REJECTED if self.px4 else FAILED
        if p[0] >= 0.5:
            if self.armed:
                return ACCEPTED
            if not self.gps_ok and not force:
                self._event("Arming denied: no GPS fix" if self.px4 else "PreArm: Need 3D Fix", 3)
                return refuse
            if self.battery < 0.05 and not force:
                return refuse
            if self.px4 and self.behaviour == M.OFFBOARD and not self._offboard_stream_ok() and not force:
                return refuse
            self.armed = True
            self.alt.set_home_here(-self.d)  # both stacks put home where the vehicle arms
            self._arm_time = self.now()
            self._took_off = False
            self._landed_since = None
            self._event("Armed")
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if not self.landed and not force:
            return refuse
        self._disarm("command")
        return ACCEPTED

    def _offboard_stream_ok(self) -> bool:
        """PX4: offboard is available only while setpoints keep arriving. The latest must be fresher than
        0.5 s (what a stream above 2 Hz guarantees) and than COM_OF_LOSS_T. Like PX4 itself this accepts a
        switch right after the first setpoint of a new stream (MAVSDK's pattern), and refuses a stale one.
        """
        age = self.now() - self._last_sp_time
        return age <= min(0.5, self.params["COM_OF_LOSS_T"])

    def _cmd_set_mode(self, base: float, custom: float, sub: float) -> int:
        if not _i(base) & 1:  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            return DENIED if self.px4 else UNSUPPORTED
        if self.px4:
            name = M.px4_mode_from(_i(custom), _i(sub))
            if name is None or name not in M.PX4_SETTABLE:
                return TEMP_REJECTED
        else:
            name = M.ardupilot_mode_from(_i(custom))
            if name is None:
                return FAILED
        return self.request_mode(name)

    def request_mode(self, name: str, pilot: bool = False) -> int:
        """A mode change as the stack would judge it; ``pilot`` is the RC/ground-station takeover."""
        refuse = TEMP_REJECTED if self.px4 else FAILED
        b = M.behaviour(self.cfg.autopilot, name)
        if b == M.OFFBOARD and self.px4 and not self._offboard_stream_ok():
            self._event("Switching to Offboard is currently not available", 4)
            return refuse
        needs_position = b in (M.OFFBOARD, M.RTL, M.TAKEOFF) or name in ("POSCTL", "AUTO.LOITER", "LOITER",
                                                                         "POSHOLD", "BRAKE")
        if needs_position and not self.gps_ok:
            return refuse
        if b == M.TAKEOFF and (not self.armed or not self.landed):
            return refuse
        if b == M.TAKEOFF:
            self._takeoff_alt = self.params["MIS_TAKEOFF_ALT"]
        self.set_mode(name, "pilot" if pilot else "")
        return ACCEPTED

    def _cmd_takeoff(self, param7: float) -> int:
        if self.px4:
            if not self.armed or not self.landed or not self.gps_ok:
                return TEMP_REJECTED
            rel = self.params["MIS_TAKEOFF_ALT"]
            if math.isfinite(param7):
                rel = max(param7 - self.alt.reported_home_amsl_m, self.params["MIS_TAKEOFF_ALT"])
            self.set_mode("AUTO.TAKEOFF")
            self._takeoff_alt = rel
            self._hold = (self.n, self.e, -rel)
            return ACCEPTED
        if self.mode != "GUIDED" or not self.armed or not self.landed or not math.isfinite(param7) or param7 <= 0:
            return FAILED
        self._takeoff_alt = param7
        self.setpoint = Setpoint((self.n, self.e, -param7), (NAN, NAN, NAN), (NAN, NAN, NAN), NAN, NAN,
                                 False, 1, 0x0DF8, self.now(), False)
        self._event(f"Takeoff to {param7:.1f} m")
        return ACCEPTED

    def _cmd_set_interval(self, mid: int, interval_us: float, comp: int, link: Link) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL for the link it came on (the other links keep their rates)."""
        if mid not in self.builders or self.builders[mid][1] != comp:
            return DENIED
        streams = self.streams[link]
        if interval_us < 0:
            streams[mid] = [0.0, 0.0]
        elif interval_us == 0:
            hz = DEFAULT_RATES_HZ.get(mid, 0.0)
            streams[mid] = [1.0 / hz if hz else 0.0, self.now()]
        else:
            streams[mid] = [max(interval_us / 1e6, 1e-3), self.now()]
        return ACCEPTED

    def _send_interval(self, mid: int, link: Link) -> None:
        st = self.streams[link].get(mid)
        us = -1 if st is None or st[0] <= 0 else int(st[0] * 1e6)
        self._emit(mavlink2.MAVLink_message_interval_message(mid, us), link=link)

    def _cmd_request_message(self, mid: int, p2: float, comp: int,
                             link: Link) -> tuple[int, Callable[[], None] | None]:
        if mid == MSG_PARAM_VALUE and comp == COMP_AUTOPILOT:
            idx = int(p2)
            if not 0 <= idx < len(self.params.names):
                return DENIED, None
            return ACCEPTED, lambda: self._send_param(self.params.names[idx], link)
        if mid == MSG_HEARTBEAT and comp == COMP_CAMERA:
            return ACCEPTED, lambda: self._emit(mavlink2.MAVLink_heartbeat_message(30, 8, 0, 0, 4, 3),
                                                COMP_CAMERA, link)
        entry = self.builders.get(mid)
        if entry is None or entry[1] != comp:
            return UNSUPPORTED, None
        if mid == MSG_GLOBAL_POSITION_INT and not self.gps_ok:
            return TEMP_REJECTED, None
        builder = entry[0]
        return ACCEPTED, lambda: self._emit(builder(), comp, link)

    def _camera_command(self, link: Link, cmd: int, p: tuple[float, ...], sender: tuple[int, int],
                        proxy: bool = False) -> None:
        """Camera commands, at comp 100, or (``proxy``) at the autopilot for camera_device_id 1."""
        comp, dev = (COMP_AUTOPILOT, 1) if proxy else (COMP_CAMERA, 0)
        after: Callable[[], None] | None = None
        one: dict[int, Callable[..., Any]] = {
            CMD_REQUEST_CAMERA_INFORMATION: self._m_camera_information,
            CMD_REQUEST_CAMERA_SETTINGS: self._m_camera_settings,
            CMD_REQUEST_CAMERA_CAPTURE_STATUS: self._m_capture_status,
        }
        if cmd == CMD_SET_CAMERA_ZOOM:
            wrong_camera = proxy and _i(p[2]) not in (0, 1)  # p3: target camera (0 all, 1-6 proxied)
            result = DENIED if wrong_camera else self.camera.command_zoom(_i(p[0]), p[1])
            if result == ACCEPTED:
                after = lambda: self._emit(self._m_camera_settings(dev), comp)  # noqa: E731
        elif cmd == CMD_REQUEST_MESSAGE and proxy:
            builder = {MSG_CAMERA_INFORMATION: self._m_camera_information,
                       MSG_CAMERA_SETTINGS: self._m_camera_settings,
                       MSG_CAMERA_CAPTURE_STATUS: self._m_capture_status,
                       MSG_CAMERA_FOV_STATUS: self._m_camera_fov}.get(_i(p[0]))
            if builder is None or _i(p[1]) not in (0, 1):
                result = UNSUPPORTED
            else:
                result, after = ACCEPTED, lambda: self._emit(builder(1), comp, link)
        elif cmd == CMD_REQUEST_MESSAGE:
            result, after = self._cmd_request_message(_i(p[0]), p[1], COMP_CAMERA, link)
        elif cmd == CMD_SET_MESSAGE_INTERVAL and not proxy:
            result = self._cmd_set_interval(_i(p[0]), p[1], COMP_CAMERA, link)
        elif cmd in one:
            b = one[cmd]
            result, after = ACCEPTED, lambda: self._emit(b(dev), comp, link)
        elif cmd == CMD_REQUEST_STORAGE_INFORMATION and not proxy:
            result, after = ACCEPTED, lambda: self._emit(self._m_storage_information(), COMP_CAMERA, link)
        elif cmd == CMD_SET_CAMERA_MODE:
            result = ACCEPTED if _i(p[1]) == 0 else UNSUPPORTED  # image mode only
        else:
            result = UNSUPPORTED
        self._ack(link, cmd, result, sender, comp)
        if after is not None:
            after()

    def _on_set_mode(self, msg: Any, link: Link) -> None:
        """SET_MODE (11): the legacy message; both stacks honour it (no ACK on the wire in ArduPilot,
        PX4 answers with a COMMAND_ACK for DO_SET_MODE)."""
        if msg.target_system != self.sysid:
            return
        cm = msg.custom_mode
        if self.px4:
            result = self._cmd_set_mode(msg.base_mode, (cm >> 16) & 0xFF, (cm >> 24) & 0xFF)
        else:
            result = self._cmd_set_mode(msg.base_mode, cm, 0)
        self._ack(link, CMD_DO_SET_MODE, result, (msg.get_srcSystem(), msg.get_srcComponent()),
                  COMP_AUTOPILOT)

    # ---- parameters -----------------------------------------------------------------------------
    def _send_param(self, name: str, link: Link | None) -> None:
        ps = self.params
        self._emit(mavlink2.MAVLink_param_value_message(name.encode(), ps.encode(name), ps.types[name],
                                                        len(ps.names), ps.names.index(name)), link=link)

    def _on_param_request_list(self, msg: Any, link: Link) -> None:
        if self._targets_me(msg.target_system) and msg.target_component in (0, COMP_AUTOPILOT):
            for name in self.params.names:
                self._send_param(name, link)

    @staticmethod
    def _param_name(raw: Any) -> str:
        if isinstance(raw, bytes):
            raw = raw.decode(errors="replace")
        return str(raw).rstrip("\x00")

    def _on_param_request_read(self, msg: Any, link: Link) -> None:
        if not self._targets_me(msg.target_system) or msg.target_component not in (0, COMP_AUTOPILOT):
            return
        if msg.param_index >= 0:
            if msg.param_index < len(self.params.names):
                self._send_param(self.params.names[msg.param_index], link)
            return
        name = self._param_name(msg.param_id)
        if name in self.params.values:
            self._send_param(name, link)

    def _on_param_set(self, msg: Any, link: Link) -> None:
        if not self._targets_me(msg.target_system) or msg.target_component not in (0, COMP_AUTOPILOT):
            return
        name = self._param_name(msg.param_id)
        if name not in self.params.values:
            return
        if self.px4 and (msg.param_type == REAL32) != (self.params.types[name] == REAL32):
            # PX4 applies a PARAM_SET only with the parameter's own type (INT32 or REAL32) and answers a
            # mismatch with a log line, no PARAM_VALUE (mavlink_parameters.cpp, handle_message)
            self._event(f"param types mismatch param: {name}", 3)
            return
        value = self.params.decode(name, msg.param_value, msg.param_type)
        if not math.isfinite(value):
            return
        self.params.set(name, value)
        self._send_param(name, None)

    def set_param(self, name: str, value: float) -> None:
        """Set a parameter out of band (control interface) and announce it like PARAM_SET would."""
        self.params.set(name, value)
        self._send_param(name, None)

    # ---- setpoints ------------------------------------------------------------------------------
    def _on_set_position_target_local(self, msg: Any, link: Link) -> None:
        if not self._targets_me(msg.target_system) or msg.target_component not in (0, COMP_AUTOPILOT):
            return
        if self.px4:
            self._px4_setpoint(msg)
        else:
            self._ardupilot_setpoint(msg)

    def _px4_setpoint(self, m: Any) -> None:
        tm = m.type_mask
        frame = m.coordinate_frame

        def pick(bit: int, v: float) -> float:
            return NAN if tm & bit else v

        if frame == 1:  # MAV_FRAME_LOCAL_NED
            pos = (pick(1, m.x), pick(2, m.y), pick(4, m.z))
            vel = (pick(8, m.vx), pick(16, m.vy), pick(32, m.vz))
            acc = (pick(64, m.afx), pick(128, m.afy), pick(256, m.afz))
        elif frame == 8:  # MAV_FRAME_BODY_NED: velocity/accel rotated by yaw; positions unused
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            # PX4: any ignored velocity (accel) axis drops the whole velocity (accel) vector
            vel = (NAN, NAN, NAN) if tm & (8 | 16 | 32) else (c * m.vx - s * m.vy, s * m.vx + c * m.vy, m.vz)
            acc = (NAN, NAN, NAN) if tm & (64 | 128 | 256) else (c * m.afx - s * m.afy, s * m.afx + c * m.afy,
                                                                 m.afz)
            pos = (NAN, NAN, NAN)
        else:
            return  # "coordinate frame unsupported": dropped, not even counted as a stream
        yaw = NAN if tm & 1024 else m.yaw
        yaw_rate = NAN if tm & 2048 else m.yaw_rate
        has = any(math.isfinite(v) for v in pos + vel + acc)
        if not has or (tm & 512 and any(math.isfinite(v) for v in acc)):
            return
        t = self.now()
        self._sp_times.append(t)
        self._last_sp_time = t
        if self.behaviour == M.OFFBOARD:
            velocity_type = not any(math.isfinite(v) for v in pos)
            self.setpoint = Setpoint(pos, vel, acc, yaw, yaw_rate, False, frame, tm, t, velocity_type)

    def _ardupilot_setpoint(self, m: Any) -> None:
        if self.mode != "GUIDED":
            return
        frame, tm = m.coordinate_frame, m.type_mask
        if frame not in (1, 7, 8, 9) or tm & 512:
            self.setpoint = None  # "input is not valid so stop"
            self._hold = None
            return
        pos_ignore, vel_ignore, acc_ignore = bool(tm & 7), bool(tm & 0x38), bool(tm & 0x1C0)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        body = frame in (8, 9)
        pos = (NAN, NAN, NAN)
        vel = (NAN, NAN, NAN)
        acc = (NAN, NAN, NAN)
        if not pos_ignore:
            x, y = (c * m.x - s * m.y, s * m.x + c * m.y) if body else (m.x, m.y)
            z = m.z
            if frame in (7, 8, 9):
                x, y, z = x + self.n, y + self.e, z + self.d
            pos = (x, y, z)
        if not vel_ignore:
            vx, vy = (c * m.vx - s * m.vy, s * m.vx + c * m.vy) if body else (m.vx, m.vy)
            vel = (vx, vy, m.vz)
        if not acc_ignore:
            ax, ay = (c * m.afx - s * m.afy, s * m.afx + c * m.afy) if body else (m.afx, m.afy)
            acc = (ax, ay, m.afz)
        yaw = NAN if tm & 1024 else (wrap_pi(self.yaw + m.yaw) if body else m.yaw)
        yaw_rate = NAN if tm & 2048 else m.yaw_rate
        auto_yaw = bool(tm & 1024) and bool(tm & 2048)
        if not pos_ignore and not vel_ignore:
            vtype = False
        elif (pos_ignore and not vel_ignore) or (pos_ignore and vel_ignore and not acc_ignore):
            vtype = True
        elif not pos_ignore and vel_ignore and acc_ignore:
            vtype = False
        else:
            self.setpoint = None
            self._hold = None
            return
        t = self.now()
        self._last_sp_time = t
        self._sp_times.append(t)
        self.setpoint = Setpoint(pos, vel, acc, yaw, yaw_rate, auto_yaw, frame, tm, t, vtype)

    # ---- gimbal ---------------------------------------------------------------------------------
    def _on_gimbal_set_attitude(self, msg: Any, link: Link) -> None:
        if not self._targets_me(msg.target_system) or msg.target_component not in (0, COMP_AUTOPILOT):
            return
        if msg.gimbal_device_id not in (0, 1):
            return
        if not self.gimbal.in_control(msg.get_srcSystem(), msg.get_srcComponent()):
            self.gimbal.ignored_setpoints += 1
            return
        q = tuple(float(v) for v in msg.q)
        rates = (msg.angular_velocity_x, msg.angular_velocity_y, msg.angular_velocity_z)
        self.gimbal.set_attitude((q[0], q[1], q[2], q[3]), rates, msg.flags)

    def _on_gimbal_set_pitchyaw(self, msg: Any, link: Link) -> None:
        if not self._targets_me(msg.target_system) or msg.target_component not in (0, COMP_AUTOPILOT):
            return
        if msg.gimbal_device_id not in (0, 1):
            return
        if not self.gimbal.in_control(msg.get_srcSystem(), msg.get_srcComponent()):
            self.gimbal.ignored_setpoints += 1
            return
        self.gimbal.set_pitch_yaw(msg.pitch, msg.yaw, msg.pitch_rate, msg.yaw_rate, msg.flags,
                                  both_required=not self.px4)

    # =============================================================================================
    # outgoing messages
    # =============================================================================================
    def _m_heartbeat(self) -> Any:
        # base_mode: CUSTOM_MODE_ENABLED 1, STABILIZE 16, GUIDED 8, AUTO 4, MANUAL_INPUT 64, SAFETY_ARMED 128
        base = 1 | 16 | (128 if self.armed else 0)
        if self.mode in ("MANUAL", "ALTCTL", "POSCTL", "ACRO", "STABILIZED", "STABILIZE", "ALT_HOLD",
                         "POSHOLD"):
            base |= 64
        else:
            base |= 4 | 8
        status = 4 if self.armed else 3  # ACTIVE / STANDBY
        autopilot = 12 if self.px4 else 3
        return mavlink2.MAVLink_heartbeat_message(2, autopilot, base, M.custom_mode(self.cfg.autopilot,
                                                                                     self.mode), status, 3)

    def _m_sys_status(self) -> Any:
        sensors = 1 | 2 | 4 | 8 | 32 | 1024 | 2048 | 4096 | 8192 | 16384 | 32768 | 2097152 | 33554432
        health = sensors & ~(0 if self.gps_ok else 32)
        if self.gps_ok and self.battery > 0.05:
            health |= 268435456  # PREARM_CHECK passes
        sensors |= 268435456
        volts = self._voltage()
        return mavlink2.MAVLink_sys_status_message(sensors, sensors, health, 100, int(volts * 1000),
                                                   int(self._current() * 100), int(self.battery * 100),
                                                   0, 0, 0, 0, 0, 0)

    def _voltage(self) -> float:
        return 13.2 + 3.6 * self.battery

    def _current(self) -> float:
        if not self.armed:
            return 0.5
        return 2.0 if self.landed else 15.0

    def _m_gps_raw(self) -> Any:
        lat, lon, alt = self.geodetic()
        if not self.gps_ok:
            return mavlink2.MAVLink_gps_raw_int_message(int(self.now() * 1e6), 0, 0, 0, 0, 65535, 65535,
                                                        0, 65535, 0)
        vel = int(math.hypot(self.vn, self.ve) * 100)
        cog = int((math.degrees(math.atan2(self.ve, self.vn)) % 360.0) * 100) if vel > 10 else 65535
        return mavlink2.MAVLink_gps_raw_int_message(int(self.now() * 1e6), 3, int(lat * 1e7), int(lon * 1e7),
                                                    int(self.alt.reported_amsl_m(alt) * 1000), 80, 120, vel, cog, 14)

    def _m_attitude(self) -> Any:
        r, p, y = self.attitude()
        return mavlink2.MAVLink_attitude_message(self._ms(), r, p, y, 0.0, 0.0, self.yaw_rate)

    def _m_local_position(self) -> Any:
        nz = self._noise
        return mavlink2.MAVLink_local_position_ned_message(self._ms(), self.n + nz(), self.e + nz(),
                                                           self.d + nz(), self.vn, self.ve, self.vd)

    def _m_global_position(self) -> Any:
        lat, lon, alt = self.geodetic()
        s = self.cfg.position_noise_m
        if s > 0:
            lat += self._noise() / 111_320.0
            lon += self._noise() / (111_320.0 * math.cos(math.radians(lat)))
        hdg = int((math.degrees(self.yaw) % 360.0) * 100) % 36000
        return mavlink2.MAVLink_global_position_int_message(
            self._ms(), round(lat * 1e7), round(lon * 1e7), round(self.alt.reported_amsl_m(alt) * 1000),
            round(self.alt.relative_alt_m(-self.d) * 1000), int(self.vn * 100), int(self.ve * 100),
            int(self.vd * 100), hdg)

    def _m_position_target(self) -> Any:
        sp = self.setpoint
        if sp is None or self.behaviour != M.OFFBOARD:
            h = self._hold or (self.n, self.e, self.d)
            return mavlink2.MAVLink_position_target_local_ned_message(
                self._ms(), 1, 0x0DF8, h[0], h[1], h[2], 0, 0, 0, 0, 0, 0, self.yaw, 0.0)
        return mavlink2.MAVLink_position_target_local_ned_message(
            self._ms(), 1, sp.type_mask, *sp.pos, *sp.vel, *sp.acc, sp.yaw, sp.yaw_rate)

    def _m_battery(self) -> Any:
        cells = [int(self._voltage() / 4 * 1000)] * 4 + [65535] * 6
        return mavlink2.MAVLink_battery_status_message(0, 1, 1, 2500, cells, int(self._current() * 100), -1, -1,
                                                       int(self.battery * 100))

    def _m_autopilot_version(self) -> Any:
        # the stacks' own sets: PX4 Mavlink::send_autopilot_capabilities (16: PARAM_ENCODE_BYTEWISE, since
        # v1.13); ArduPilot GCS_MAVLINK(_Copter)::capabilities declares neither parameter encoding (it casts)
        caps = 0xECFF if self.px4 else 0xF9EF
        # flight_sw_version: major << 24 | minor << 16 | patch << 8 | 255 (official): PX4 1.15.0, ArduPilot 4.5.7
        sw = (1 << 24) | (15 << 16) | 255 if self.px4 else (4 << 24) | (5 << 16) | (7 << 8) | 255
        return mavlink2.MAVLink_autopilot_version_message(caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                          0x5100 + self.sysid)

    def _m_home_position(self) -> Any:
        lat, lon = self.home.lat0, self.home.lon0
        return mavlink2.MAVLink_home_position_message(int(lat * 1e7), int(lon * 1e7),
                                                      round(self.alt.reported_home_amsl_m * 1000), 0.0, 0.0, 0.0,
                                                      [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                                      int(self.now() * 1e6))

    def set_home(self, p: tuple[float, ...]) -> int:
        """MAV_CMD_DO_SET_HOME (altitude.py); ArduPilot sends HOME_POSITION on every change (AP_AHRS::set_home),
        PX4 at the stream's rate."""
        if not self.alt.do_set_home(p, -self.d):
            return DENIED
        if not self.px4:
            self._emit(self._m_home_position())
        return ACCEPTED

    def _landed_state(self) -> int:
        if not self.armed or (self.landed and self.behaviour != M.TAKEOFF):
            return 1  # ON_GROUND
        if self.behaviour == M.TAKEOFF:
            return 3
        if self.behaviour == M.LAND or (self.behaviour == M.RTL and self._rtl_phase == "land"):
            return 4
        return 2

    def _m_extended_sys_state(self) -> Any:
        return mavlink2.MAVLink_extended_sys_state_message(0, self._landed_state())

    def _gimbal_cap_flags(self) -> int:
        g = self.gimbal
        flags = 32 | 64 | 128 | 256 | 512 | 1024 | 4096  # pitch axis/follow/lock, yaw axis/follow/lock, earth
        if not g.roll_forced_zero:
            flags |= 4 | 8 | 16
        if g.yaw_full_circle:
            flags |= 2048
        return flags

    def _m_gimbal_manager_information(self) -> Any:
        c = self.gimbal.cfg
        roll = (0.0, 0.0) if self.gimbal.roll_forced_zero else (math.radians(c.roll_min_deg),
                                                               math.radians(c.roll_max_deg))
        return mavlink2.MAVLink_gimbal_manager_information_message(
            self._ms(), self._gimbal_cap_flags(), 1, roll[0], roll[1], math.radians(c.pitch_min_deg),
            math.radians(c.pitch_max_deg), math.radians(c.yaw_min_deg), math.radians(c.yaw_max_deg))

    def _m_gimbal_device_information(self) -> Any:
        c = self.gimbal.cfg
        roll = (0.0, 0.0) if self.gimbal.roll_forced_zero else (math.radians(c.roll_min_deg),
                                                               math.radians(c.roll_max_deg))
        return mavlink2.MAVLink_gimbal_device_information_message(
            self._ms(), b"sitl_mock", b"gimbal", b"", 1, 1, 0x5300 + self.sysid,
            self._gimbal_cap_flags() & 0xFFFF, 0, roll[0], roll[1], math.radians(c.pitch_min_deg),
            math.radians(c.pitch_max_deg), math.radians(c.yaw_min_deg), math.radians(c.yaw_max_deg), 1)

    def _gimbal_flags(self) -> int:
        return FLAG_ROLL_LOCK | FLAG_PITCH_LOCK | FLAG_YAW_IN_VEHICLE_FRAME | (
            FLAG_YAW_LOCK if self.gimbal.yaw_lock else 0)

    def _m_gimbal_manager_status(self) -> Any:
        g = self.gimbal
        return mavlink2.MAVLink_gimbal_manager_status_message(self._ms(), self._gimbal_flags(), 1,
                                                              g.primary[0], g.primary[1], g.secondary[0],
                                                              g.secondary[1])

    def _m_gimbal_device_attitude(self) -> Any:
        g = self.gimbal
        q = g.q_vehicle()
        rr, pr, yr = g.rates
        return mavlink2.MAVLink_gimbal_device_attitude_status_message(
            0, 0, self._ms(), self._gimbal_flags(), list(q), rr, pr, yr, 0, self.yaw, self.yaw_rate, 1)

    def _m_camera_information(self, dev: int = 0) -> Any:
        c = self.camera.cfg
        vendor = list(c.vendor.encode()[:32].ljust(32, b"\0"))
        model = list(c.model.encode()[:32].ljust(32, b"\0"))
        flags = 2 | 64  # CAPTURE_IMAGE | HAS_BASIC_ZOOM
        return mavlink2.MAVLink_camera_information_message(
            self._ms(), vendor, model, 1, self.camera.focal_mm, c.sensor_h_mm, c.sensor_v_mm, c.resolution_h,
            c.resolution_v, 0, flags, 0, b"", 1, dev)

    def _m_camera_settings(self, dev: int = 0) -> Any:
        return mavlink2.MAVLink_camera_settings_message(self._ms(), 0, self.camera.zoom_pct, NAN, dev)

    def _m_storage_information(self) -> Any:
        return mavlink2.MAVLink_storage_information_message(self._ms(), 1, 1, 2, 32768.0, 0.0, 32768.0, 50.0,
                                                            50.0)

    def _m_capture_status(self, dev: int = 0) -> Any:
        return mavlink2.MAVLink_camera_capture_status_message(self._ms(), 0, 0, 0.0, 0, 32768.0, 0, dev)

    def camera_q_earth(self) -> tuple[float, float, float, float]:
        return self.gimbal.q_earth(self.yaw)

    def image_centre(self) -> tuple[float, float, float] | None:
        """Ground point (flat ground at the swarm origin's level) on the optical axis: (lat, lon, alt) or None."""
        d = quat_rotate(self.camera_q_earth(), (1.0, 0.0, 0.0))
        height = self.alt.above_origin_m(-self.d)
        if d[2] <= 1e-6 or height <= 0.0:
            return None
        t = height / d[2]
        return self.home.enu_to_geodetic(self.e + t * d[1], self.n + t * d[0], -self.alt.ground_m)

    def _m_camera_fov(self, dev: int = 0) -> Any:
        lat, lon, alt = self.geodetic()
        q = self.camera_q_earth()
        centre = self.image_centre()
        if centre is None:
            ilat = ilon = INT32_MAX
            ialt = NAN
        else:
            ilat, ilon, ialt = round(centre[0] * 1e7), round(centre[1] * 1e7), centre[2] * 1000.0
        return mavlink2.MAVLink_camera_fov_status_message(
            self._ms(), round(lat * 1e7), round(lon * 1e7), round(alt * 1000), ilat, ilon,
            int(ialt) if math.isfinite(ialt) else INT32_MAX, list(q), math.degrees(self.camera.hfov_rad()),
            math.degrees(self.camera.vfov_rad()), dev)

    # =============================================================================================
    # ground truth
    # =============================================================================================
    def truth(self) -> dict[str, Any]:
        """The true state, for tests and tools (not MAVLink)."""
        lat, lon, alt = self.geodetic()
        r, p, y = self.attitude()
        qv = self.gimbal.q_vehicle()
        qe = self.camera_q_earth()
        centre = self.image_centre()
        cfg = self.cfg
        return {
            "instance": cfg.instance, "sysid": self.sysid, "autopilot": cfg.autopilot, "t": self.now(),
            "lat": lat, "lon": lon, "alt_amsl": alt, "relative_alt": self.alt.relative_alt_m(-self.d),
            "x": cfg.spawn_e_m + self.e, "y": cfg.spawn_n_m + self.n, "z": self.alt.above_origin_m(-self.d),
            "ground_m": self.alt.ground_m, "amsl_bias_m": self.alt.bias_m, "home_amsl": self.alt.home_amsl_m,
            "local_ned": [self.n, self.e, self.d],
            "vx": self.ve, "vy": self.vn, "vz": -self.vd, "velocity_ned": [self.vn, self.ve, self.vd],
            "heading_deg": math.degrees(self.yaw) % 360.0, "yaw_rad": self.yaw, "yaw_rate_rad_s": self.yaw_rate,
            "roll_rad": r, "pitch_rad": p, "attitude_q": list(quat_from_euler_zyx(r, p, y)),
            "mode": self.mode, "custom_mode": M.custom_mode(cfg.autopilot, self.mode),
            "behaviour": self.behaviour, "armed": self.armed, "landed": self.landed,
            "landed_state": self._landed_state(), "battery": self.battery,
            "gimbal_q_vehicle": list(qv), "gimbal_q_earth": list(qe),
            "gimbal_joints_deg": {"yaw": math.degrees(self.gimbal.yaw), "roll": math.degrees(self.gimbal.roll),
                                  "pitch": math.degrees(self.gimbal.pitch)},
            "gimbal_primary": list(self.gimbal.primary), "gimbal_secondary": list(self.gimbal.secondary),
            "gimbal_ignored_setpoints": self.gimbal.ignored_setpoints,
            "focal_mm": self.camera.focal_mm, "zoom_pct": self.camera.zoom_pct,
            "hfov_deg": math.degrees(self.camera.hfov_rad()), "vfov_deg": math.degrees(self.camera.vfov_rad()),
            "image_centre": list(centre) if centre else None,
            "setpoint_age_s": self.now() - self._last_sp_time if self._last_sp_time > 0 else None,
            "last_setpoint_t": self._last_sp_time if self._last_sp_time > 0 else None,
            "mode_since": self._mode_since, "guided_timeout_stop_t": self._guided_stop_t,
            "failsafe": self._failsafe_reason,
            "faults": self.faults.as_dict(self.now()),
            "links": [lk.stats() for lk in self.links],
            "params": dict(self.params.values),
        }


def is_real_param(ps: ParamStore, name: str) -> bool:
    """True if ``name`` is a float parameter (helper for tools)."""
    return ps.types.get(name) == REAL32
