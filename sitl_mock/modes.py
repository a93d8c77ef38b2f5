"""Flight modes of both flavours: names, HEARTBEAT custom_mode encoding, and the behaviour behind each."""

from __future__ import annotations

# behaviours
HOLD, OFFBOARD, TAKEOFF, LAND, RTL = "hold", "offboard", "takeoff", "land", "rtl"

# PX4: name -> (main mode, sub mode); custom_mode = main << 16 | sub << 24
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3),
    "AUTO.MISSION": (4, 4),
    "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6),
    "ACRO": (5, 0),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}
PX4_BEHAVIOUR = {
    "AUTO.TAKEOFF": TAKEOFF, "AUTO.LAND": LAND, "AUTO.RTL": RTL, "OFFBOARD": OFFBOARD,
}
# Modes we let a client select (no RC here, so manual modes behave as position hold).
PX4_SETTABLE = set(PX4_MODES) - {"AUTO.READY"}

ARDUPILOT_MODES: dict[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
    "CIRCLE": 7, "LAND": 9, "POSHOLD": 16, "BRAKE": 17, "SMART_RTL": 21,
}
ARDUPILOT_BEHAVIOUR = {"GUIDED": OFFBOARD, "LAND": LAND, "RTL": RTL, "SMART_RTL": RTL}


def px4_custom_mode(name: str) -> int:
    main, sub = PX4_MODES[name]
    return (main << 16) | (sub << 24)


def px4_mode_from(main: int, sub: int) -> str | None:
    for name, (m, s) in PX4_MODES.items():
        if m == main and (main != 4 or s == sub):
            return name
    return None


def ardupilot_mode_from(number: int) -> str | None:
    for name, n in ARDUPILOT_MODES.items():
        if n == number:
            return name
    return None


def behaviour(autopilot: str, mode: str) -> str:
    table = PX4_BEHAVIOUR if autopilot == "px4" else ARDUPILOT_BEHAVIOUR
    return table.get(mode, HOLD)


def custom_mode(autopilot: str, mode: str) -> int:
    return px4_custom_mode(mode) if autopilot == "px4" else ARDUPILOT_MODES[mode]


def mode_by_name(autopilot: str, name: str) -> str | None:
    """Case-insensitive lookup; accepts a few aliases people type (HOLD, LOITER, LAND, RTL...)."""
    n = name.strip().upper()
    if autopilot == "px4":
        aliases = {"HOLD": "AUTO.LOITER", "LOITER": "AUTO.LOITER", "LAND": "AUTO.LAND", "RTL": "AUTO.RTL",
                   "TAKEOFF": "AUTO.TAKEOFF", "POSITION": "POSCTL", "MISSION": "AUTO.MISSION",
                   "ALTITUDE": "ALTCTL"}
        n = aliases.get(n, n)
        return n if n in PX4_MODES else None
    return n if n in ARDUPILOT_MODES else None
