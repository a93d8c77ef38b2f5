"""PX4 (v1.14-v1.16): modes, failsafes, limits, command results and setpoint semantics.

Each behaviour cites the PX4 source it follows in docs/sitl.md's fidelity table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

from pymavlink.dialects.v20 import common as mavlink2

from .. import modes as M
from .. import system_status as SS
from ..airframe import Limits
from ..navigation import NAN, Setpoint
from ..params import REAL32
from ..streams import PX4_ONBOARD_RATES_HZ
from .base import Autopilot, FenceCheck, int_param
from .px4_failsafe import (
    ACTION_MODE,
    MOTORS_OFF,
    Action,
    ActionOptions,
    FailsafeFramework,
    from_gf_act,
    from_nav_dll_or_rcl_act,
    from_offboard_loss_act,
)

if TYPE_CHECKING:
    from ..vehicle import Vehicle

TEMP_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink2.MAV_RESULT_DENIED
ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED

#: COM_RC_IN_MODE 4: stick input disabled (no RC-loss failsafe)
RC_IN_MODE_DISABLED = 4
#: COM_RCL_EXCEPT bits (failsafe.h ManualControlLossExceptionBits)
RCL_EXCEPT_HOLD, RCL_EXCEPT_OFFBOARD = 1 << 1, 1 << 2
#: s without a position estimate before the position loss is acted on
GPS_LOSS_LAND_S = 1.0
#: no position: Hold, Return and Land cannot run; the model lands in place (PX4 would Descend)
POSITION_LOSS = ActionOptions(Action.LAND, "always")

#: AUTOPILOT_VERSION.capabilities as Mavlink::send_autopilot_capabilities sets them (PARAM_ENCODE_BYTEWISE
#: since v1.13)
CAPABILITIES = 0xECFF


class PX4(Autopilot):
    name: ClassVar[str] = "px4"
    mav_autopilot: ClassVar[int] = mavlink2.MAV_AUTOPILOT_PX4
    initial_mode: ClassVar[str] = "AUTO.LOITER"
    hold_mode: ClassVar[str] = "AUTO.LOITER"
    land_mode: ClassVar[str] = "AUTO.LAND"
    rtl_mode: ClassVar[str] = "AUTO.RTL"
    refused: ClassVar[int] = TEMP_REJECTED
    mode_after_takeoff: ClassVar[str | None] = "AUTO.LOITER"  # takeoff done -> Hold
    stream_rates_hz: ClassVar[Mapping[int, float]] = PX4_ONBOARD_RATES_HZ  # an instance in ONBOARD mode

    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.failsafe = FailsafeFramework()
        self.user_intended_mode = self.initial_mode  # the mode last selected by a pilot, GCS or companion
        self._rc_lost_at_arming = True
        self._rc_last_seen_t = -1e9

    # ---- modes --------------------------------------------------------------------------------
    def mode_from_command(self, base_mode: float, custom: float, sub: float) -> tuple[str | None, int]:
        if not int_param(base_mode) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None, DENIED
        name = M.px4_mode_from(int_param(custom), int_param(sub))
        if name is None or name not in M.PX4_SETTABLE:
            return None, TEMP_REJECTED
        return name, ACCEPTED

    def set_mode_message_fields(self, custom_mode: int) -> tuple[int, int]:
        return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF

    def needs_position(self, mode: str) -> bool:
        return super().needs_position(mode) or mode in ("POSCTL", "AUTO.LOITER")

    def offboard_stream_ok(self) -> bool:
        """Offboard is available only while setpoints keep arriving. The latest must be fresher than 0.5 s
        (what a stream above 2 Hz guarantees) and than COM_OF_LOSS_T. Like PX4 itself this accepts a switch
        right after the first setpoint of a new stream (MAVSDK's pattern), and refuses a stale one."""
        age = self.v.now() - self.v.last_setpoint_t
        return age <= min(0.5, self.v.params["COM_OF_LOSS_T"])

    def may_enter(self, mode: str) -> bool:
        if self.behaviour(mode) == M.OFFBOARD and not self.offboard_stream_ok():
            self.v.event("Switching to Offboard is currently not available", 4)
            return False
        return True

    def may_arm(self) -> bool:
        v, p = self.v, self.v.params
        if int_param(p["NAV_DLL_ACT"]) > 0 and (
                self.last_gcs_heartbeat_t < 0 or v.now() - self.last_gcs_heartbeat_t > p["COM_DL_LOSS_T"]):
            # rcAndDataLinkCheck.cpp: with a data-link failsafe configured, no GCS means no arming
            v.event("Arming denied: no connection to the ground control station", 3)
            return False
        return v.behaviour != M.OFFBOARD or self.offboard_stream_ok()

    # ---- flight -------------------------------------------------------------------------------
    def limits(self) -> Limits:
        p = self.v.params
        return Limits(p["MPC_XY_VEL_MAX"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"], p["MPC_ACC_HOR_MAX"],
                      math.radians(p["MPC_YAWRAUTO_MAX"]))

    def takeoff_climb_m_s(self, height_m: float, climb_max_m_s: float) -> float:
        """``FlightTaskAuto``, ``MulticopterPositionControl::parameters_update``: MPC_TKO_SPEED, capped at
        MPC_Z_VEL_MAX_UP, below MPC_LAND_ALT1, then MPC_Z_VEL_MAX_UP."""
        p = self.v.params
        if height_m < p["MPC_LAND_ALT1"]:
            return min(p["MPC_TKO_SPEED"], climb_max_m_s)
        return climb_max_m_s

    def land_descent_m_s(self, height_m: float, descent_max_m_s: float) -> float:
        """``FlightTaskAuto::_prepareLandSetpoints``: MPC_LAND_SPEED (capped at MPC_Z_VEL_MAX_DN) below
        MPC_LAND_ALT2, MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1, linear between."""
        p = self.v.params
        slow = min(p["MPC_LAND_SPEED"], descent_max_m_s)
        lo, hi = p["MPC_LAND_ALT2"], p["MPC_LAND_ALT1"]
        if height_m <= lo:
            return slow
        if height_m >= hi:  # (also when ALT1 <= ALT2, as PX4's math::interpolate has it)
            return descent_max_m_s
        return slow + (descent_max_m_s - slow) * (height_m - lo) / (hi - lo)

    def rtl_altitude_m(self) -> float:
        return self.v.params["RTL_RETURN_ALT"]

    def rtl_cruise_m_s(self, xy_max_m_s: float) -> float:
        return self.v.params["MPC_XY_CRUISE"]

    def takeoff(self, param7: float) -> int:
        v = self.v
        af = v.af
        if not af.armed or not af.landed or not v.gps_ok:
            return TEMP_REJECTED
        rel = v.params["MIS_TAKEOFF_ALT"]
        if math.isfinite(param7):
            rel = max(param7 - v.alt.reported_home_amsl_m, v.params["MIS_TAKEOFF_ALT"])
        v.command_mode("AUTO.TAKEOFF")
        v.nav.takeoff_alt_m = rel
        v.nav.hold = (af.n, af.e, -rel)
        return ACCEPTED

    def on_setpoint(self, m: Any) -> None:
        tm = m.type_mask
        frame = m.coordinate_frame

        def pick(bit: int, value: float) -> float:
            return NAN if tm & bit else value

        if frame == mavlink2.MAV_FRAME_LOCAL_NED:
            pos = (pick(1, m.x), pick(2, m.y), pick(4, m.z))
            vel = (pick(8, m.vx), pick(16, m.vy), pick(32, m.vz))
            acc = (pick(64, m.afx), pick(128, m.afy), pick(256, m.afz))
        elif frame == mavlink2.MAV_FRAME_BODY_NED:  # velocity/accel rotated by yaw; positions unused
            c, s = math.cos(self.v.af.yaw), math.sin(self.v.af.yaw)
            # PX4: any ignored velocity (accel) axis drops the whole velocity (accel) vector
            vel = (NAN, NAN, NAN) if tm & (8 | 16 | 32) else (c * m.vx - s * m.vy, s * m.vx + c * m.vy, m.vz)
            acc = (NAN, NAN, NAN) if tm & (64 | 128 | 256) else (c * m.afx - s * m.afy, s * m.afx + c * m.afy,
                                                                 m.afz)
            pos = (NAN, NAN, NAN)
        else:
            return  # "coordinate frame unsupported": dropped, not even counted as a stream
        yaw = NAN if tm & 1024 else m.yaw
        yaw_rate = NAN if tm & 2048 else m.yaw_rate
        if not any(math.isfinite(x) for x in pos + vel + acc) or (
                tm & 512 and any(math.isfinite(x) for x in acc)):
            return
        t = self.v.setpoint_received()
        if self.v.behaviour == M.OFFBOARD:
            velocity_type = not any(math.isfinite(x) for x in pos)
            self.v.nav.setpoint = Setpoint(pos, vel, acc, yaw, yaw_rate, False, frame, tm, t, velocity_type)

    # ---- failsafes ----------------------------------------------------------------------------
    def on_mode_commanded(self, mode: str) -> None:
        self.user_intended_mode = mode
        self.failsafe.mode_changed_by_user()
        self.failsafe.user_mode_switch()

    def on_heartbeat(self, msg: Any) -> None:
        """mavlink_receiver.cpp handle_message_heartbeat: any system's heartbeat of MAV_TYPE_GCS keeps the data
        link alive; the companion's (MAV_TYPE_ONBOARD_CONTROLLER) does not."""
        if msg.type == mavlink2.MAV_TYPE_GCS:
            self.last_gcs_heartbeat_t = self.v.now()

    def check_failsafes(self, t: float, airborne: bool) -> None:
        v, p = self.v, self.v.params
        fw = self.failsafe
        if not v.af.armed:
            # failsafe.cpp updateArmingState: RC missing at arming is optional until it is regained
            self._rc_lost_at_arming = not v.rc_present
            fw.disarmed()
            return
        if v.rc_present:
            self._rc_lost_at_arming = False
            self._rc_last_seen_t = t
        intended = self.behaviour(self.user_intended_mode)
        rcl_except = int_param(p["COM_RCL_EXCEPT"])
        offboard_lost = intended == M.OFFBOARD and t - v.last_setpoint_t > p["COM_OF_LOSS_T"]
        rc_lost = not v.rc_present and t - self._rc_last_seen_t > p["COM_RC_LOSS_T"]
        rc_ignored = (int_param(p["COM_RC_IN_MODE"]) == RC_IN_MODE_DISABLED or self._rc_lost_at_arming
                      or (intended == M.OFFBOARD and rcl_except & RCL_EXCEPT_OFFBOARD)
                      or (self.user_intended_mode in ("AUTO.LOITER", "AUTO.TAKEOFF") and rcl_except & RCL_EXCEPT_HOLD))
        dl_lost = self.last_gcs_heartbeat_t < 0 or t - self.last_gcs_heartbeat_t > p["COM_DL_LOSS_T"]
        fence = self.geofence(math.hypot(v.af.n, v.af.e), v.af.height_m)
        conditions = {
            "offboard lost": (offboard_lost, from_offboard_loss_act(int_param(p["COM_OBL_RC_ACT"]))),
            "RC lost": (rc_lost and not rc_ignored, from_nav_dll_or_rcl_act(int_param(p["NAV_RCL_ACT"]))),
            "data link lost": (dl_lost and intended != M.LAND,
                               from_nav_dll_or_rcl_act(int_param(p["NAV_DLL_ACT"]))),
            "geofence": (fence.breached, from_gf_act(int_param(p["GF_ACTION"]))),
            "GPS lost": (v.position_lost_for_s(t) > GPS_LOSS_LAND_S, POSITION_LOSS),
        }
        before = fw.selected
        action = fw.update(t, conditions, p["COM_FAIL_ACT_T"])
        flown = fw.delayed if fw.delayed != Action.NONE else action
        cause = next((c for c, (holds, o) in conditions.items() if holds and o.action == flown), v.failsafe_reason)
        if action in MOTORS_OFF:
            v.failsafe_reason = cause
            v.disarm(cause)
            return
        if action > Action.WARN and action != before:
            v.failsafe_reason = cause
            if fw.delayed != Action.NONE:
                v.event(f"Failsafe activated: entering Hold for {p['COM_FAIL_ACT_T']:g} seconds", 4)
        target = ACTION_MODE.get(action, self.user_intended_mode)
        if target != v.mode:
            v.set_mode(target, cause if action > Action.WARN else "")

    def geofence(self, horizontal_m: float, height_m: float) -> FenceCheck:
        p = self.v.params
        hmax, vmax = p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"]
        breached = (hmax > 0 and horizontal_m > hmax) or (vmax > 0 and height_m > vmax)
        options = from_gf_act(int_param(p["GF_ACTION"]))
        return FenceCheck(breached, ACTION_MODE.get(options.action), options.action == Action.TERMINATE)

    @property
    def in_failsafe(self) -> bool:
        return self.failsafe.in_failsafe

    def system_status(self) -> int:
        return SS.px4(self.v.af.armed, self.in_failsafe)

    def auto_disarm_delay_s(self, behaviour: str, took_off: bool) -> float:
        p = self.v.params
        return p["COM_DISARM_LAND"] if took_off else p["COM_DISARM_PRFLT"]

    # ---- parameters and identity --------------------------------------------------------------
    def accepts_param_set(self, name: str, param_type: int) -> bool:
        # PX4 applies a PARAM_SET only with the parameter's own type (INT32 or REAL32) and answers a mismatch
        # with a log line, no PARAM_VALUE (mavlink_parameters.cpp, handle_message)
        if (param_type == REAL32) != (self.v.params.types[name] == REAL32):
            self.v.event(f"param types mismatch param: {name}", 3)
            return False
        return True

    def version(self) -> tuple[int, int]:
        return CAPABILITIES, self.v.firmware.flight_sw_version
