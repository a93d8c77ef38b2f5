"""HEARTBEAT.system_status (MAV_STATE) as each stack derives it.

**PX4** (`src/modules/mavlink/streams/HEARTBEAT.hpp`, `MavlinkStreamHeartbeat::send`; snapshot 086c93d4,
the same rule in the older 7ee835ce): armed -> ``vehicle_status.failsafe ? CRITICAL : ACTIVE``, standby ->
STANDBY (plus overrides for termination, a failed engine landing and calibration, not modelled).
``vehicle_status.failsafe`` is ``FailsafeBase::inFailsafe()`` (commander `Commander.cpp`; `failsafe/framework.h`):
a failsafe action is selected. Commander sets ``nav_state`` from that action, so it holds exactly while
the vehicle flies a mode a failsafe chose: an offboard-loss fallback, a data-link-loss or geofence action.
A mode switch by the user clears it (`failsafe/framework.cpp`, `FailsafeBase::update`: a new user-intended
mode removes the ``OnModeChangeOrDisarm`` actions, and `failsafe.cpp` `checkModeFallback` no longer applies
the offboard-loss fallback once the intended mode is not OFFBOARD), as does disarming.

**ArduPilot** (`ArduCopter/GCS_Mavlink.cpp`, `GCS_MAVLINK_Copter::vehicle_system_status`; the same body in
every stored version): CRITICAL while ``copter.any_failsafe_triggered()`` (`ArduCopter/Copter.h`: radio,
battery, GCS, EKF, terrain, ADS-B, dead reckoning), else STANDBY while ``ap.land_complete``, else ACTIVE.
Those flags follow their *condition* (the GCS failsafe clears when `SYSID_MYGCS` is heard again,
`events.cpp` `failsafe_gcs_check`), not the mode: a mode change does not clear them. A GUIDED setpoint
timeout is no failsafe at all (`mode_guided.cpp`: the target is zeroed, nothing else).

Numbers from pymavlink's generated MAV_STATE enum.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

STANDBY = mavlink2.MAV_STATE_STANDBY
ACTIVE = mavlink2.MAV_STATE_ACTIVE
CRITICAL = mavlink2.MAV_STATE_CRITICAL


def px4(armed: bool, in_failsafe: bool) -> int:
    """PX4's MAV_STATE: ``in_failsafe`` = the current mode is one a failsafe chose (not since changed by a
    user, not disarmed since)."""
    if not armed:
        return STANDBY
    return CRITICAL if in_failsafe else ACTIVE


def ardupilot(landed: bool, failsafe_flags: bool) -> int:
    """ArduCopter's MAV_STATE: ``failsafe_flags`` = any of its failsafe conditions holds now."""
    if failsafe_flags:
        return CRITICAL
    return STANDBY if landed else ACTIVE
