"""The stacks' RC, data-link, offboard-loss and hold behaviours, stepped on a virtual clock (docs/sitl.md,
"Fidelity: failsafes"). PX4: commander's failsafe framework (framework.cpp, failsafe.cpp, v1.14-v1.16).
ArduPilot Copter 4.5/4.6: events.cpp, radio.cpp, AP_Arming_Copter.cpp, GCS_Common.cpp, mode_loiter.cpp."""

from __future__ import annotations

import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl_mock import SimConfig, VehicleConfig
from sitl_mock.geometry import LocalTangentPlane
from sitl_mock.vehicle import Vehicle

DT = 0.02
GCS_SYSID = 255


class Sim:
    """One vehicle and its clock."""

    def __init__(self, autopilot: str, rc_present: bool = False, rc_throttle: float = 0.5,
                 **params: float) -> None:
        self.t = 0.0
        cfg = VehicleConfig(autopilot=autopilot, params=dict(params), rc_present=rc_present,  # type: ignore[arg-type]
                            rc_throttle=rc_throttle)
        self.v = Vehicle(cfg, SimConfig(), lambda: self.t, LocalTangentPlane(47.0, 8.0, 400.0))

    def run(self, seconds: float, setpoints: bool = False, gcs: bool = False) -> None:
        """Step for ``seconds``; with ``setpoints`` a 10 Hz zero-velocity stream, with ``gcs`` 1 Hz GCS
        heartbeats."""
        for i in range(round(seconds / DT)):
            self.t += DT
            if setpoints and i % 5 == 0:
                self.setpoint()
            if gcs and i % 50 == 0:
                self.heartbeat(GCS_SYSID, mavlink2.MAV_TYPE_GCS)
            self.v.step(self.t, DT)

    def setpoint(self) -> None:
        msg = mavlink2.MAVLink_set_position_target_local_ned_message(
            0, self.v.sysid, 1, mavlink2.MAV_FRAME_LOCAL_NED, 0x05C7, 0, 0, 0, 0.0, 0.0, 0.0, 0, 0, 0, 0, 0.0)
        self.v.autopilot.on_setpoint(msg)

    def heartbeat(self, sysid: int, mav_type: int) -> None:
        msg: Any = mavlink2.MAVLink_heartbeat_message(mav_type, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
        msg._header = mavlink2.MAVLink_header(0, 0, 0, srcSystem=sysid, srcComponent=190)
        self.v.autopilot.on_heartbeat(msg)

    def arm(self) -> bool:
        return self.v.io.commands._arm((1.0, 0, 0, 0, 0, 0, 0)) == mavlink2.MAV_RESULT_ACCEPTED

    def fly_offboard(self, mode: str, height_m: float = 10.0, gcs: bool = False) -> None:
        """Armed and airborne, streaming setpoints in ``mode`` (OFFBOARD / GUIDED)."""
        self.run(0.2, setpoints=True, gcs=gcs)
        assert self.v.request_mode(mode) == mavlink2.MAV_RESULT_ACCEPTED
        assert self.arm(), list(self.v.events)
        self.v.af.d, self.v.af.landed = -height_m, False
        self.run(1.0, setpoints=True, gcs=gcs)
        assert self.v.mode == mode


# ---- PX4 ---------------------------------------------------------------------------------------------
def test_px4_without_a_transmitter_at_arming_has_no_rc_loss_failsafe() -> None:
    """failsafe.cpp: RC missing at arming is optional until regained (NAV_RCL_ACT default 2 Return)."""
    s = Sim("px4")
    s.fly_offboard("OFFBOARD")
    s.run(10.0, setpoints=True)
    assert s.v.mode == "OFFBOARD" and not s.v.autopilot.in_failsafe


def test_px4_rc_lost_holds_com_fail_act_t_then_returns() -> None:
    s = Sim("px4", rc_present=True)
    s.fly_offboard("OFFBOARD")
    s.v.rc_present = False
    s.run(0.3, setpoints=True)
    assert s.v.mode == "OFFBOARD"  # COM_RC_LOSS_T = 0.5 s
    s.run(0.4, setpoints=True)
    assert s.v.mode == "AUTO.LOITER" and s.v.autopilot.in_failsafe  # Hold first ...
    assert any("entering Hold for 5 seconds" in e for e in s.v.events)
    s.run(4.0, setpoints=True)
    assert s.v.mode == "AUTO.LOITER"
    s.run(1.2, setpoints=True)
    assert s.v.mode == "AUTO.RTL" and s.v.failsafe_reason == "RC lost"  # ... then NAV_RCL_ACT


def test_px4_rc_loss_is_excepted_in_offboard_by_com_rcl_except() -> None:
    s = Sim("px4", rc_present=True, COM_RCL_EXCEPT=4)
    s.fly_offboard("OFFBOARD")
    s.v.rc_present = False
    s.run(8.0, setpoints=True)
    assert s.v.mode == "OFFBOARD"


@pytest.mark.parametrize(("value", "armed"), [(6, False), (5, False)])
def test_px4_rc_loss_disarm_and_terminate_are_not_delayed(value: int, armed: bool) -> None:
    s = Sim("px4", rc_present=True, NAV_RCL_ACT=value)
    s.fly_offboard("OFFBOARD")
    s.v.rc_present = False
    s.run(0.7, setpoints=True)
    assert s.v.af.armed is armed


def test_px4_offboard_loss_is_not_delayed_and_ends_when_setpoints_resume() -> None:
    """The offboard fallback is a mode fallback (takeover "Always", no COM_FAIL_ACT_T delay) that clears
    with its condition: PX4 flies the user-intended OFFBOARD again once setpoints come back."""
    s = Sim("px4", COM_OBL_RC_ACT=5)
    s.fly_offboard("OFFBOARD")
    s.run(0.9)
    assert s.v.mode == "OFFBOARD"
    s.run(0.3)
    assert s.v.mode == "AUTO.LOITER" and s.v.failsafe_reason == "offboard lost"  # COM_OF_LOSS_T = 1 s
    s.run(0.3, setpoints=True)
    assert s.v.mode == "OFFBOARD" and not s.v.autopilot.in_failsafe


def test_px4_a_mode_switch_during_the_delayed_hold_is_a_takeover() -> None:
    s = Sim("px4", rc_present=True)
    s.fly_offboard("OFFBOARD")
    s.v.rc_present = False
    s.run(1.0, setpoints=True)
    assert s.v.mode == "AUTO.LOITER"
    assert s.v.request_mode("POSCTL", pilot=True) == mavlink2.MAV_RESULT_ACCEPTED
    s.run(8.0)
    assert s.v.mode == "POSCTL"  # the delayed Return never comes


def test_px4_data_link_loss_counts_only_gcs_heartbeats_and_blocks_arming() -> None:
    s = Sim("px4", NAV_DLL_ACT=2)
    s.run(0.2, setpoints=True)
    s.heartbeat(s.v.sysid, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER)  # the companion: not a ground station
    assert not s.arm()
    assert any("no connection to the ground control station" in e for e in s.v.events)
    s.fly_offboard("OFFBOARD", gcs=True)
    s.run(9.0, setpoints=True)
    assert s.v.mode == "OFFBOARD"  # COM_DL_LOSS_T = 10 s after the last GCS heartbeat
    s.run(2.0, setpoints=True)
    assert s.v.mode == "AUTO.LOITER" and s.v.failsafe_reason == "data link lost"
    s.run(5.5, setpoints=True)
    assert s.v.mode == "AUTO.RTL"


# ---- ArduPilot ---------------------------------------------------------------------------------------
def test_ardupilot_without_a_transmitter_refuses_to_arm_unless_fs_thr_enable_is_0() -> None:
    s = Sim("ardupilot")
    s.run(0.2)
    assert s.v.request_mode("GUIDED") == mavlink2.MAV_RESULT_ACCEPTED
    assert not s.arm()
    assert any("PreArm: RC not found" in e for e in s.v.events)
    s = Sim("ardupilot", FS_THR_ENABLE=0)
    s.fly_offboard("GUIDED")
    s.run(10.0, setpoints=True)
    assert s.v.mode == "GUIDED"


def test_ardupilot_rc_lost_in_guided_returns_unless_fs_options_continues() -> None:
    s = Sim("ardupilot", rc_present=True)
    s.fly_offboard("GUIDED")
    s.v.rc_present = False
    s.run(1.2, setpoints=True)  # RC_FS_TIMEOUT = 1 s
    assert s.v.mode == "RTL" and s.v.failsafe_reason == "RC lost" and s.v.autopilot.in_failsafe
    s = Sim("ardupilot", rc_present=True, FS_OPTIONS=16 | 4)
    s.fly_offboard("GUIDED")
    s.v.rc_present = False
    s.run(3.0, setpoints=True)
    assert s.v.mode == "GUIDED" and s.v.autopilot.in_failsafe


def test_ardupilot_gcs_failsafe_counts_only_sysid_mygcs() -> None:
    s = Sim("ardupilot", FS_THR_ENABLE=0, FS_GCS_ENABLE=1)
    s.fly_offboard("GUIDED")
    for _ in range(10):  # the companion (the vehicle's own system) and another system: neither counts
        s.heartbeat(s.v.sysid, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER)
        s.heartbeat(245, mavlink2.MAV_TYPE_GCS)
        s.run(1.0, setpoints=True)
    assert s.v.mode == "GUIDED"  # never saw its GCS: no GCS failsafe
    s.run(2.0, setpoints=True, gcs=True)
    s.run(5.5, setpoints=True)  # FS_GCS_TIMEOUT = 5 s
    assert s.v.mode == "RTL" and s.v.failsafe_reason == "GCS lost"


def test_ardupilot_loiter_follows_a_low_throttle_stick_and_brake_does_not() -> None:
    """mode_loiter.cpp: LOITER flies the pilot's climb rate (Copter::get_pilot_desired_climb_rate); BRAKE
    ignores the sticks; without a transmitter LOITER holds."""
    for mode, rc, expect_descent in (("LOITER", True, True), ("BRAKE", True, False), ("LOITER", False, False)):
        s = Sim("ardupilot", rc_present=rc, rc_throttle=0.1, FS_THR_ENABLE=0)
        s.fly_offboard("GUIDED", height_m=20.0)
        assert s.v.request_mode(mode) == mavlink2.MAV_RESULT_ACCEPTED
        s.run(4.0)
        descended = 20.0 - s.v.af.height_m
        if expect_descent:
            assert descended > 3.0, (mode, rc)
        else:
            assert math.isclose(descended, 0.0, abs_tol=0.3), (mode, rc, descended)
