"""ArduPilot Copter (4.5/4.6): modes, failsafes, limits, command results and GUIDED's setpoint semantics.

Each behaviour cites the ArduPilot source it follows in docs/sitl.md's fidelity table.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

from pymavlink.dialects.v20 import common as mavlink2

from .. import modes as M
from ..airframe import Limits
from ..geometry import wrap_pi
from ..navigation import NAN, Setpoint
from .base import Autopilot, FenceCheck, int_param

FAILED = mavlink2.MAV_RESULT_FAILED
UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED

#: FENCE_ACTION -> mode
FENCE_MODE = {1: "RTL", 2: "LAND", 4: "BRAKE"}
#: frames GUIDED accepts SET_POSITION_TARGET_LOCAL_NED in (handle_message_set_position_target_local_ned)
GUIDED_FRAMES = (mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_LOCAL_OFFSET_NED, mavlink2.MAV_FRAME_BODY_NED,
                 mavlink2.MAV_FRAME_BODY_OFFSET_NED)
OFFSET_FRAMES = GUIDED_FRAMES[1:]
BODY_FRAMES = (mavlink2.MAV_FRAME_BODY_NED, mavlink2.MAV_FRAME_BODY_OFFSET_NED)

#: GCS_MAVLINK(_Copter)::capabilities (neither parameter encoding declared: it casts) and 4.5.7 official
CAPABILITIES = 0xF9EF
SW_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | 255


class ArduPilot(Autopilot):
    name: ClassVar[str] = "ardupilot"
    mav_autopilot: ClassVar[int] = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
    initial_mode: ClassVar[str] = "STABILIZE"
    hold_mode: ClassVar[str] = "LOITER"
    land_mode: ClassVar[str] = "LAND"
    rtl_mode: ClassVar[str] = "RTL"
    refused: ClassVar[int] = FAILED
    gimbal_roll_forced_zero: ClassVar[bool] = True
    pitchyaw_needs_both: ClassVar[bool] = True

    # ---- modes --------------------------------------------------------------------------------
    def mode_from_command(self, base_mode: float, custom: float, sub: float) -> tuple[str | None, int]:
        if not int_param(base_mode) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None, UNSUPPORTED
        name = M.ardupilot_mode_from(int_param(custom))
        if name is None:
            return None, FAILED
        return name, ACCEPTED

    def set_mode_message_fields(self, custom_mode: int) -> tuple[int, int]:
        return custom_mode, 0

    def needs_position(self, mode: str) -> bool:
        return super().needs_position(mode) or mode in ("LOITER", "POSHOLD", "BRAKE")

    # ---- flight -------------------------------------------------------------------------------
    def limits(self) -> Limits:
        p = self.v.params
        return Limits(p["WPNAV_SPEED"] / 100.0, p["WPNAV_SPEED_UP"] / 100.0, p["WPNAV_SPEED_DN"] / 100.0,
                      p["WPNAV_ACCEL"] / 100.0, math.radians(p["ATC_RATE_Y_MAX"]))

    def takeoff_climb_m_s(self, height_m: float, climb_max_m_s: float) -> float:
        """The position controller's climb limit (WPNAV_SPEED_UP)."""
        return climb_max_m_s

    def land_descent_m_s(self, height_m: float, descent_max_m_s: float) -> float:
        """``Mode::land_run_vertical_control``: LAND_SPEED below LAND_ALT_LOW, above it LAND_SPEED_HIGH
        (0: WPNAV_SPEED_DN), never slower than LAND_SPEED (the sqrt controller's blend is a step here)."""
        p = self.v.params
        slow = abs(p["LAND_SPEED"]) / 100.0
        if height_m * 100.0 < max(p["LAND_ALT_LOW"], 100.0):
            return slow
        fast = p["LAND_SPEED_HIGH"] / 100.0 if p["LAND_SPEED_HIGH"] > 0 else descent_max_m_s
        return max(fast, slow)

    def rtl_altitude_m(self) -> float:
        return self.v.params["RTL_ALT"] / 100.0

    def rtl_cruise_m_s(self, xy_max_m_s: float) -> float:
        return xy_max_m_s

    def takeoff(self, param7: float) -> int:
        """GUIDED take-off to param7 m above home, flown as a position target."""
        v = self.v
        af = v.af
        if v.mode != "GUIDED" or not af.armed or not af.landed or not math.isfinite(param7) or param7 <= 0:
            return FAILED
        v.nav.takeoff_alt_m = param7
        v.nav.setpoint = Setpoint((af.n, af.e, -param7), (NAN, NAN, NAN), (NAN, NAN, NAN), NAN, NAN, False,
                                  mavlink2.MAV_FRAME_LOCAL_NED, 0x0DF8, v.now(), False)
        v.event(f"Takeoff to {param7:.1f} m")
        return ACCEPTED

    def on_setpoint(self, m: Any) -> None:
        v = self.v
        if v.mode != "GUIDED":
            return
        frame, tm = m.coordinate_frame, m.type_mask
        if frame not in GUIDED_FRAMES or tm & 512:
            v.nav.setpoint = None  # "input is not valid so stop"
            v.nav.hold = None
            return
        pos_ignore, vel_ignore, acc_ignore = bool(tm & 7), bool(tm & 0x38), bool(tm & 0x1C0)
        af = v.af
        c, s = math.cos(af.yaw), math.sin(af.yaw)
        body = frame in BODY_FRAMES
        pos = vel = acc = (NAN, NAN, NAN)
        if not pos_ignore:
            x, y = (c * m.x - s * m.y, s * m.x + c * m.y) if body else (m.x, m.y)
            z = m.z
            if frame in OFFSET_FRAMES:
                x, y, z = x + af.n, y + af.e, z + af.d
            pos = (x, y, z)
        if not vel_ignore:
            vx, vy = (c * m.vx - s * m.vy, s * m.vx + c * m.vy) if body else (m.vx, m.vy)
            vel = (vx, vy, m.vz)
        if not acc_ignore:
            ax, ay = (c * m.afx - s * m.afy, s * m.afx + c * m.afy) if body else (m.afx, m.afy)
            acc = (ax, ay, m.afz)
        yaw = NAN if tm & 1024 else (wrap_pi(af.yaw + m.yaw) if body else m.yaw)
        yaw_rate = NAN if tm & 2048 else m.yaw_rate
        auto_yaw = bool(tm & 1024) and bool(tm & 2048)
        if not pos_ignore and not vel_ignore:
            velocity_type = False
        elif (pos_ignore and not vel_ignore) or (pos_ignore and vel_ignore and not acc_ignore):
            velocity_type = True
        elif not pos_ignore and vel_ignore and acc_ignore:
            velocity_type = False
        else:
            v.nav.setpoint = None
            v.nav.hold = None
            return
        t = v.setpoint_received()
        v.nav.setpoint = Setpoint(pos, vel, acc, yaw, yaw_rate, auto_yaw, frame, tm, t, velocity_type)

    # ---- failsafes ----------------------------------------------------------------------------
    def check_failsafes(self, t: float, airborne: bool) -> None:
        v, p = self.v, self.v.params
        sp = v.nav.setpoint
        if v.behaviour == M.OFFBOARD and sp is not None and sp.velocity_type and t - sp.t > p["GUID_TIMEOUT"]:
            v.nav.setpoint = None  # stop; stay in GUIDED
            v.nav.hold = None
            v.guided_stop_t = t
        fs = int_param(p["FS_GCS_ENABLE"])
        lost = self.last_gcs_heartbeat_t > 0 and t - self.last_gcs_heartbeat_t > p["FS_GCS_TIMEOUT"]
        if fs and airborne and lost and v.behaviour not in (M.LAND, M.RTL):
            v.failsafe_reason = "GCS lost"
            v.set_mode("LAND" if fs == 5 else "RTL", "GCS failsafe")

    def geofence(self, horizontal_m: float, height_m: float) -> FenceCheck:
        p = self.v.params
        breached = p["FENCE_ENABLE"] > 0 and (horizontal_m > p["FENCE_RADIUS"] or height_m > p["FENCE_ALT_MAX"])
        return FenceCheck(breached, FENCE_MODE.get(int_param(p["FENCE_ACTION"])))

    def auto_disarm_delay_s(self, behaviour: str, took_off: bool) -> float:
        if behaviour == M.LAND and took_off:
            return 1.0
        return self.v.params["DISARM_DELAY"]

    # ---- identity -----------------------------------------------------------------------------
    def version(self) -> tuple[int, int]:
        return CAPABILITIES, SW_VERSION
