"""ArduPilot Copter (4.5/4.6): modes, failsafes, limits, command results and GUIDED's setpoint semantics.

Each behaviour cites the ArduPilot source it follows in docs/sitl.md's fidelity table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

from pymavlink.dialects.v20 import common as mavlink2

from .. import modes as M
from .. import system_status as SS
from ..airframe import Limits
from ..geometry import wrap_pi
from ..navigation import NAN, Setpoint
from ..streams import ARDUPILOT_RATES_HZ, ARDUPILOT_STREAM_GROUPS
from .base import Autopilot, FenceCheck, int_param

if TYPE_CHECKING:
    from ..vehicle import Vehicle

FAILED = mavlink2.MAV_RESULT_FAILED
UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED

#: FENCE_ACTION -> mode
FENCE_MODE = {1: "RTL", 2: "LAND", 4: "BRAKE"}
#: FS_THR_ENABLE -> mode (SmartRTL and DO_LAND_START are flown as RTL here); 0 is off
FS_THR_MODE = {1: "RTL", 3: "LAND", 4: "RTL", 5: "LAND", 6: "RTL", 7: "BRAKE"}
#: FS_GCS_ENABLE -> mode; 0 is off
FS_GCS_MODE = {1: "RTL", 2: "RTL", 3: "RTL", 4: "LAND", 5: "LAND", 6: "RTL", 7: "BRAKE"}
#: FS_OPTIONS bits (Copter::FailsafeOption)
FS_OPTION_RC_CONTINUE_IF_GUIDED, FS_OPTION_GCS_CONTINUE_IF_PILOT = 1 << 2, 1 << 4
#: the modes flown on the pilot's sticks (Mode::is_autopilot() false)
PILOT_MODES = frozenset({"STABILIZE", "ACRO", "ALT_HOLD", "LOITER", "POSHOLD"})
#: s without a position estimate before the EKF failsafe
EKF_FAILSAFE_S = 1.0
#: frames GUIDED accepts SET_POSITION_TARGET_LOCAL_NED in (handle_message_set_position_target_local_ned)
GUIDED_FRAMES = (mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_LOCAL_OFFSET_NED, mavlink2.MAV_FRAME_BODY_NED,
                 mavlink2.MAV_FRAME_BODY_OFFSET_NED)
OFFSET_FRAMES = GUIDED_FRAMES[1:]
BODY_FRAMES = (mavlink2.MAV_FRAME_BODY_NED, mavlink2.MAV_FRAME_BODY_OFFSET_NED)

#: GCS_MAVLINK(_Copter)::capabilities (neither parameter encoding declared: it casts)
CAPABILITIES = 0xF9EF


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
    stream_rates_hz: ClassVar[Mapping[int, float]] = ARDUPILOT_RATES_HZ  # all SRn_ rates 0
    pushes_gimbal_manager_status: ClassVar[bool] = True

    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.rc_ever_seen = False  # RC_Channels::has_ever_seen_rc_input
        self._rc_last_seen_t = -1e9
        self.radio_failsafe = self.gcs_failsafe = self.ekf_failsafe = False
        self._fence_breached = False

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
    def on_heartbeat(self, msg: Any) -> None:
        """GCS_MAVLINK::handle_heartbeat: only a heartbeat from SYSID_MYGCS (any component, any type) keeps the
        GCS failsafe quiet; the companion, a component of the vehicle's own system, never does."""
        if msg.get_srcSystem() == int_param(self.v.params["SYSID_MYGCS"]):
            self.last_gcs_heartbeat_t = self.v.now()

    @property
    def in_failsafe(self) -> bool:
        return self.radio_failsafe or self.gcs_failsafe or self.ekf_failsafe

    def system_status(self) -> int:
        return SS.ardupilot(self.v.af.landed, self.in_failsafe)

    def may_arm(self) -> bool:
        """AP_Arming_Copter::rc_throttle_failsafe_checks: with the throttle failsafe on, no RC ever seen is
        "RC not found"; AP_Arming_Copter::gcs_failsafe_check: not during a GCS failsafe."""
        v, p = self.v, self.v.params
        if int_param(p["ARMING_CHECK"]) != 0 and int_param(p["FS_THR_ENABLE"]) != 0 and not self.rc_ever_seen:
            v.event("PreArm: RC not found", 3)
            return False
        if self.gcs_failsafe:
            v.event("PreArm: GCS failsafe on", 3)
            return False
        return True

    def check_failsafes(self, t: float, airborne: bool) -> None:
        v, p = self.v, self.v.params
        if v.rc_present:
            self.rc_ever_seen = True
            self._rc_last_seen_t = t
        sp = v.nav.setpoint
        if v.behaviour == M.OFFBOARD and sp is not None and sp.velocity_type and t - sp.t > p["GUID_TIMEOUT"]:
            v.nav.setpoint = None  # stop; stay in GUIDED
            v.nav.hold = None
            v.guided_stop_t = t
        self._radio(t)
        self._gcs(t)
        self._ekf(t, airborne)
        self._fence(airborne)

    def _radio(self, t: float) -> None:
        """Copter::read_radio / failsafe_radio_on_event (events.cpp)."""
        v, p = self.v, self.v.params
        fs = int_param(p["FS_THR_ENABLE"])
        lost = not v.rc_present and t - self._rc_last_seen_t > p["RC_FS_TIMEOUT"]
        if not lost or fs == 0 or not (self.rc_ever_seen or v.af.armed):
            self.radio_failsafe = False  # failsafe_radio_off_event: the mode stays as it is
            return
        if self.radio_failsafe:
            return
        self.radio_failsafe = True
        self._failsafe_event("RC lost", FS_THR_MODE.get(fs, "RTL"),
                             continue_guided=bool(int_param(p["FS_OPTIONS"]) & FS_OPTION_RC_CONTINUE_IF_GUIDED))

    def _gcs(self, t: float) -> None:
        """Copter::failsafe_gcs_check / failsafe_gcs_on_event: never before the GCS was first seen."""
        v, p = self.v, self.v.params
        fs = int_param(p["FS_GCS_ENABLE"])
        lost = self.last_gcs_heartbeat_t > 0 and t - self.last_gcs_heartbeat_t > p["FS_GCS_TIMEOUT"]
        if not lost or fs == 0:
            self.gcs_failsafe = False
            return
        if self.gcs_failsafe:
            return
        self.gcs_failsafe = True
        pilot_mode = v.mode in PILOT_MODES and int_param(p["FS_OPTIONS"]) & FS_OPTION_GCS_CONTINUE_IF_PILOT
        if not pilot_mode:
            self._failsafe_event("GCS lost", FS_GCS_MODE.get(fs, "RTL"), continue_guided=False)

    def _ekf(self, t: float, airborne: bool) -> None:
        """No position estimate for a second while armed: the EKF failsafe (events.cpp failsafe_ekf_event),
        FS_EKF_ACTION (1 Land) in the air."""
        v = self.v
        failing = v.af.armed and v.position_lost_for_s(t) > EKF_FAILSAFE_S
        started = failing and not self.ekf_failsafe
        self.ekf_failsafe = failing
        if started and airborne and v.behaviour != M.LAND:
            v.failsafe_reason = "GPS lost"
            v.set_mode("LAND", "position lost")

    def _failsafe_event(self, reason: str, mode: str, continue_guided: bool) -> None:
        v = self.v
        if not v.af.armed:
            return
        if v.af.landed:
            v.failsafe_reason = reason
            v.disarm(reason)  # should_disarm_on_failsafe: landed
            return
        if continue_guided and v.mode == "GUIDED":
            v.event(f"{reason}: continuing Guided mode", 4)
            return
        if v.behaviour in (M.LAND, M.RTL):
            return
        v.failsafe_reason = reason
        v.set_mode(mode, reason)

    def _fence(self, airborne: bool) -> None:
        af = self.v.af
        fence = self.geofence(math.hypot(af.n, af.e), af.height_m)
        if fence.breached and not self._fence_breached and airborne:
            self.v.failsafe_reason = "geofence"
            if fence.mode and self.v.behaviour not in (M.LAND, M.RTL):
                self.v.set_mode(fence.mode, "geofence breach")
        self._fence_breached = fence.breached

    def geofence(self, horizontal_m: float, height_m: float) -> FenceCheck:
        p = self.v.params
        breached = p["FENCE_ENABLE"] > 0 and (horizontal_m > p["FENCE_RADIUS"] or height_m > p["FENCE_ALT_MAX"])
        return FenceCheck(breached, FENCE_MODE.get(int_param(p["FENCE_ACTION"])))

    # ---- the pilot's sticks -------------------------------------------------------------------
    def pilot_climb_m_s(self) -> float | None:
        """Copter::get_pilot_desired_climb_rate in the modes that fly on the sticks (LOITER, POSHOLD,
        ALT_HOLD): None when no transmitter is there or in radio failsafe (sticks count as centred)."""
        v = self.v
        if v.mode not in PILOT_MODES or not v.rc_present or self.radio_failsafe:
            return None
        p = v.params
        throttle = v.rc_throttle * 1000.0  # channel_throttle->get_control_in(), 0..1000
        mid, dz = 500.0, p["THR_DZ"]
        speed_up = p["PILOT_SPEED_UP"] / 100.0
        speed_dn = (p["PILOT_SPEED_DN"] or p["PILOT_SPEED_UP"]) / 100.0
        bottom, top = mid - dz, mid + dz
        if throttle < bottom:
            return speed_dn * (throttle - bottom) / bottom
        if throttle > top:
            return speed_up * (throttle - top) / (1000.0 - top)
        return 0.0

    def auto_disarm_delay_s(self, behaviour: str, took_off: bool) -> float:
        if behaviour == M.LAND and took_off:
            return 1.0
        return self.v.params["DISARM_DELAY"]

    def on_request_data_stream(self, msg: Any, link: Any) -> None:
        """GCS_Param.cpp handle_request_data_stream: the group's rate (0 with start_stop 0) for every message
        of the group, on this link only, overwriting intervals set before; MAV_DATA_STREAM_ALL sets every
        group (but PARAMS). Ignored when the port has SERIALn_OPTIONS bit 12 (not modelled)."""
        if msg.target_system not in (0, self.v.sysid):
            return
        rate = float(msg.req_message_rate) if msg.start_stop else 0.0
        groups = (ARDUPILOT_STREAM_GROUPS.values() if msg.req_stream_id == mavlink2.MAV_DATA_STREAM_ALL
                  else [ARDUPILOT_STREAM_GROUPS.get(msg.req_stream_id, ())])
        for group in groups:
            for mid in group:
                self.v.io.streams.set_rate(link, mid, rate, self.v.now())

    # ---- identity -----------------------------------------------------------------------------
    def version(self) -> tuple[int, int]:
        return CAPABILITIES, self.v.firmware.flight_sw_version
