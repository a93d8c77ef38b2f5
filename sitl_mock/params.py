"""The parameters each flavour models, with the stacks' defaults, types and wire encoding."""

from __future__ import annotations

import struct

# MAV_PARAM_TYPE
INT8, INT16, INT32, REAL32 = 2, 4, 6, 9

# name -> (default, type). Units are the stacks' own (ArduPilot: cm, cm/s, centidegrees).
PX4_PARAMS: dict[str, tuple[float, int]] = {
    "COM_OF_LOSS_T": (1.0, REAL32),  # s without offboard setpoints before the failsafe
    "COM_OBL_RC_ACT": (0, INT32),  # 0 Position, 1 Altitude, 2 Manual, 3 RTL, 4 Land, 5 Hold, 6 Term, 7 Disarm
    "MIS_TAKEOFF_ALT": (2.5, REAL32),  # m above home
    "COM_DISARM_PRFLT": (10.0, REAL32),  # s armed on the ground before auto-disarm (<= 0: off)
    "COM_DISARM_LAND": (2.0, REAL32),  # s after landing before auto-disarm (<= 0: off)
    "NAV_DLL_ACT": (0, INT32),  # data-link loss: 0 off, 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm
    "NAV_RCL_ACT": (2, INT32),  # RC loss: 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm
    "COM_RC_IN_MODE": (3, INT32),  # 0 RC, 1 joystick, 2 RC or joystick, 3 keep first, 4 stick input disabled
    "COM_RCL_EXCEPT": (0, INT32),  # RC loss ignored in: bit 0 Mission, 1 Hold, 2 Offboard
    "COM_RC_LOSS_T": (0.5, REAL32),  # s
    "COM_FAIL_ACT_T": (5.0, REAL32),  # s in Hold before a failsafe's Return or Land (0: none)
    "COM_DL_LOSS_T": (10, INT32),  # s
    "GF_ACTION": (2, INT32),  # geofence breach: 0 none, 1 warn, 2 Hold, 3 RTL, 4 Terminate, 5 Land
    "GF_MAX_HOR_DIST": (0.0, REAL32),  # m from home (0: off)
    "GF_MAX_VER_DIST": (0.0, REAL32),  # m above home (0: off)
    "MPC_XY_VEL_MAX": (12.0, REAL32),  # m/s
    "MPC_Z_VEL_MAX_UP": (3.0, REAL32),
    "MPC_Z_VEL_MAX_DN": (1.5, REAL32),
    "MPC_ACC_HOR_MAX": (5.0, REAL32),  # m/s^2
    "MPC_TKO_SPEED": (1.5, REAL32),
    "MPC_LAND_SPEED": (0.7, REAL32),
    "MPC_LAND_ALT1": (10.0, REAL32),  # m: landing slows from MPC_Z_VEL_MAX_DN here (take-off: MPC_TKO_SPEED below)
    "MPC_LAND_ALT2": (5.0, REAL32),  # m: ... to MPC_LAND_SPEED here
    "MPC_XY_CRUISE": (5.0, REAL32),  # m/s in auto modes (RTL)
    "MPC_YAWRAUTO_MAX": (45.0, REAL32),  # deg/s
    "RTL_RETURN_ALT": (60.0, REAL32),  # m above home
    "MNT_MODE_IN": (4, INT32),  # 4 = MAVLink gimbal protocol v2
    "MAV_SYS_ID": (1, INT32),
}

ARDUPILOT_PARAMS: dict[str, tuple[float, int]] = {
    "GUID_TIMEOUT": (3.0, REAL32),  # s without velocity targets before GUIDED stops (stays GUIDED)
    "FS_GCS_ENABLE": (0, INT8),  # 0 off, 1 RTL, 2 continue mission/RTL, 3 SmartRTL/RTL, 5 Land
    "FS_THR_ENABLE": (1, INT8),  # RC (throttle) failsafe: 0 off, 1 RTL, 3 Land, 4/5 SmartRTL, 7 Brake or Land
    "FS_OPTIONS": (16, INT32),  # bit 2 continue in GUIDED on RC loss, bit 4 continue in pilot modes on GCS loss
    "RC_FS_TIMEOUT": (1.0, REAL32),  # s without RC before the radio failsafe
    "SYSID_MYGCS": (255, INT16),  # the ground station whose heartbeats keep the GCS failsafe quiet
    "BATT_FS_LOW_ACT": (0, INT8),  # low battery: 0 warn only, 1 Land, 2 RTL, 3/4 SmartRTL, 5 Terminate
    "ARMING_CHECK": (1, INT32),  # 1: all pre-arm checks (RC among them)
    "PILOT_SPEED_UP": (250, INT16),  # cm/s: full throttle stick in LOITER / ALT_HOLD / POSHOLD
    "PILOT_SPEED_DN": (0, INT16),  # cm/s: throttle stick down (0: PILOT_SPEED_UP)
    "THR_DZ": (100, INT16),  # the throttle stick's dead zone about mid (of 1000)
    "FS_GCS_TIMEOUT": (5.0, REAL32),  # s
    "FENCE_ENABLE": (0, INT8),
    "FENCE_ACTION": (1, INT8),  # 0 report, 1 RTL/Land, 2 Land, 4 Brake
    "FENCE_RADIUS": (300.0, REAL32),  # m from home
    "FENCE_ALT_MAX": (100.0, REAL32),  # m above home
    "RTL_ALT": (1500, INT32),  # cm
    "WPNAV_SPEED": (1000.0, REAL32),  # cm/s
    "WPNAV_SPEED_UP": (250.0, REAL32),
    "WPNAV_SPEED_DN": (150.0, REAL32),
    "WPNAV_ACCEL": (250.0, REAL32),  # cm/s^2
    "LAND_SPEED": (50, INT16),  # cm/s
    "LAND_SPEED_HIGH": (0, INT16),  # cm/s above LAND_ALT_LOW (0: WPNAV_SPEED_DN)
    "LAND_ALT_LOW": (1000, INT16),  # cm
    "DISARM_DELAY": (10, INT8),  # s
    "ATC_RATE_Y_MAX": (90.0, REAL32),  # deg/s (0 would be unlimited in ArduPilot; we keep a limit)
    "FS_EKF_ACTION": (1, INT8),  # 1 Land
    "SYSID_THISMAV": (1, INT16),
}


class ParamStore:
    """Parameters of one autopilot, with the flavour's PARAM_VALUE encoding.

    PX4 sends integers bytewise (the int32's bytes in the float field); ArduPilot casts them to float.
    """

    def __init__(self, autopilot: str, sysid: int, overrides: dict[str, float]) -> None:
        table = PX4_PARAMS if autopilot == "px4" else ARDUPILOT_PARAMS
        self.bytewise = autopilot == "px4"
        self.types: dict[str, int] = {k: t for k, (_, t) in table.items()}
        self.values: dict[str, float] = {k: float(v) for k, (v, _) in table.items()}
        self.values["MAV_SYS_ID" if autopilot == "px4" else "SYSID_THISMAV"] = float(sysid)
        for k, v in overrides.items():
            if k not in self.values:
                raise KeyError(f"unknown parameter {k!r} for {autopilot}")
            self.values[k] = float(v)
        self.names = sorted(self.values)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def set(self, name: str, value: float) -> None:
        if name not in self.values:
            raise KeyError(name)
        if self.types[name] != REAL32:
            value = float(round(value))
        self.values[name] = float(value)

    def encode(self, name: str) -> float:
        """The float that goes in PARAM_VALUE.param_value."""
        v = self.values[name]
        if self.types[name] != REAL32 and self.bytewise:
            packed = struct.pack("<i", int(v)) if self.types[name] == INT32 else \
                struct.pack("<i", int(v) & (0xFF if self.types[name] == INT8 else 0xFFFF))
            return float(struct.unpack("<f", packed)[0])
        return v

    def decode(self, name: str, wire_value: float, wire_type: int) -> float:
        """The value meant by a PARAM_SET."""
        if self.types[name] != REAL32 and self.bytewise and wire_type != REAL32:
            return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
        return wire_value
