"""HEARTBEAT.system_status of the vehicle model as the stacks derive it (``sitl_mock/system_status.py``):
PX4 CRITICAL while it flies a mode its failsafe chose, until someone asks for a mode; ArduPilot CRITICAL
while a failsafe condition holds, whatever the mode, and never for a GUIDED setpoint timeout."""

from __future__ import annotations

import math
from collections.abc import Callable

from sitl_mock.config import SimConfig, VehicleConfig
from sitl_mock.geometry import LocalTangentPlane
from sitl_mock.messages import heartbeat
from sitl_mock.navigation import Setpoint
from sitl_mock.vehicle import Vehicle

STANDBY, ACTIVE, CRITICAL = 3, 4, 5


def _flying(autopilot: str, mode: str, **params: float) -> tuple[Vehicle, Callable[[float], None]]:
    """An armed vehicle 10 m up in ``mode``, and a function that steps it on for some sim seconds."""
    clock = [0.0]
    if autopilot == "ardupilot":
        params = {"FS_THR_ENABLE": 0, **params}  # flown without a transmitter
    cfg = VehicleConfig(autopilot=autopilot, params=dict(params))  # type: ignore[arg-type]
    v = Vehicle(cfg, SimConfig(), lambda: clock[0], LocalTangentPlane(47.0, 8.0, 400.0))
    v.af.armed, v.af.landed, v.af.d = True, False, -10.0
    v.command_mode(mode)
    v.last_setpoint_t = 0.0

    def run(seconds: float) -> None:
        for _ in range(round(seconds / 0.02)):
            clock[0] += 0.02
            v.step(clock[0], 0.02)

    return v, run


def _hb_status(v: Vehicle) -> int:
    return int(heartbeat(v).system_status)


def test_px4_is_critical_in_its_offboard_loss_hold_until_someone_asks_for_a_mode() -> None:
    v, run = _flying("px4", "OFFBOARD", COM_OBL_RC_ACT=5)
    assert _hb_status(v) == ACTIVE
    run(1.5)  # COM_OF_LOSS_T = 1 s without setpoints
    assert v.mode == "AUTO.LOITER" and _hb_status(v) == CRITICAL
    run(5.0)
    assert _hb_status(v) == CRITICAL  # the failsafe holds while nobody changes the mode
    assert v.request_mode("AUTO.LOITER", pilot=True) == 0  # a pilot selects Hold: the same mode, no failsafe
    run(0.02)  # the next HEARTBEAT: the framework has dropped the fallback
    assert v.mode == "AUTO.LOITER" and _hb_status(v) == ACTIVE
    run(1.0)
    assert _hb_status(v) == ACTIVE and v.truth()["system_status"] == ACTIVE


def test_px4_a_mode_a_pilot_chose_is_never_critical_and_disarmed_is_standby() -> None:
    v, run = _flying("px4", "OFFBOARD", COM_OBL_RC_ACT=4)
    assert v.request_mode("AUTO.LOITER", pilot=True) == 0  # before any failsafe: the pilot's Hold
    run(3.0)
    assert v.mode == "AUTO.LOITER" and _hb_status(v) == ACTIVE
    v2, run2 = _flying("px4", "OFFBOARD", COM_OBL_RC_ACT=4)
    run2(1.5)
    assert v2.mode == "AUTO.LAND" and _hb_status(v2) == CRITICAL  # the Land it chose
    v2.af.armed = False
    run2(0.1)
    assert _hb_status(v2) == STANDBY


def test_ardupilot_guided_timeout_is_no_failsafe_and_landed_is_standby() -> None:
    v, run = _flying("ardupilot", "GUIDED")
    nan = math.nan
    v.nav.setpoint = Setpoint((nan, nan, nan), (1.0, 0.0, 0.0), (nan, nan, nan), nan, nan, False, 1, 0x0DC7, 0.0, True)
    run(5.0)  # GUID_TIMEOUT = 3 s: it stops, stays in GUIDED
    assert v.truth()["guided_timeout_stop_t"] is not None
    assert v.mode == "GUIDED" and _hb_status(v) == ACTIVE
    v.af.landed = True
    assert _hb_status(v) == STANDBY  # ArduCopter: land_complete, armed or not


def test_ardupilot_gcs_failsafe_is_critical_until_the_gcs_is_heard_whatever_the_mode() -> None:
    v, run = _flying("ardupilot", "GUIDED", FS_GCS_ENABLE=1, FS_GCS_TIMEOUT=2.0)
    run(0.1)
    v.autopilot.last_gcs_heartbeat_t = v.now()  # a ground station heard once, then lost
    run(2.5)
    assert v.mode == "RTL" and _hb_status(v) == CRITICAL
    assert v.request_mode("LOITER", pilot=True) == 0
    assert _hb_status(v) == CRITICAL  # the mode does not clear ArduPilot's failsafe flag
    v.autopilot.last_gcs_heartbeat_t = v.now()  # the ground station is heard again
    run(0.1)
    assert _hb_status(v) == ACTIVE and v.mode == "LOITER"
