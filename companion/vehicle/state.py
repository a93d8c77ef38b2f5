"""Typed vehicle state and link health, and the tracker that builds them from MAVLink messages.

``VehicleState`` is a frozen snapshot in the swarm frame (docs/architecture.md, "Frames and units"): position
ENU metres, velocity ENU m/s, heading clockwise from north (rad, equal to the paper's yaw ψ^r), armed, mode
name, HEARTBEAT.system_status, landed state, battery, GPS. ``LinkHealth`` says how alive the link is;
``ControlLost`` is a mode change we did not command, with the system_status of the heartbeat that carried it.
``StateTracker.update(msg)`` is called by the link's reader for every message from the target autopilot; it
is not thread-safe on its own (the link locks it).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from companion.vehicle.frames import GeodeticOrigin, ned_to_enu, wrap_pi
from companion.vehicle.home import HomeAltitude, HomeChange

MAV_MODE_FLAG_SAFETY_ARMED = 128

LANDED_STATE_NAMES: dict[int, str] = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}

#: Messages the tracker consumes (the link requests these at start-up).
STATE_MESSAGES: frozenset[str] = frozenset(
    {
        "HEARTBEAT",
        "GLOBAL_POSITION_INT",
        "ATTITUDE",
        "EXTENDED_SYS_STATE",
        "SYS_STATUS",
        "BATTERY_STATUS",
        "GPS_RAW_INT",
        "LOCAL_POSITION_NED",
        "HOME_POSITION",
    }
)


@dataclass(frozen=True)
class VehicleState:
    """One snapshot of the vehicle, swarm frame, SI units. ``None`` where nothing was received yet."""

    time_s: float  # time.monotonic() of the newest message in the snapshot
    x_m: float | None = None
    y_m: float | None = None
    #: height above the swarm origin's ground: relative_alt + (home AMSL − origin AMSL); None until a home
    #: altitude is known (companion.vehicle.home)
    z_m: float | None = None
    relative_alt_m: float | None = None  # GLOBAL_POSITION_INT.relative_alt: height above the drone's own home
    amsl_m: float | None = None  # GLOBAL_POSITION_INT.alt (the vehicle's AMSL estimate, GPS bias and all)
    home_amsl_m: float | None = None  # the home AMSL z uses (HOME_POSITION's or the configured one)
    home_source: str | None = None  # "HOME_POSITION", "configured", or None: no home altitude yet
    vehicle_home_amsl_m: float | None = None  # the last HOME_POSITION.altitude (the vehicle's own frame)
    lat_deg: float | None = None
    lon_deg: float | None = None
    vx_m_s: float | None = None  # east
    vy_m_s: float | None = None  # north
    vz_m_s: float | None = None  # up
    heading_rad: float | None = None  # clockwise from north, (−π, π]; = paper yaw ψ^r
    roll_rad: float | None = None
    pitch_rad: float | None = None
    yaw_rate_rad_s: float | None = None  # clockwise positive (NED)
    armed: bool = False
    mode: str = "UNKNOWN"
    custom_mode: int = 0
    base_mode: int = 0
    system_status: int = 0
    landed_state: str = "UNDEFINED"
    battery_voltage_v: float | None = None
    battery_remaining_pct: float | None = None
    gps_fix_type: int = 0
    satellites_visible: int = 0
    position_time_s: float | None = None  # time.monotonic() of the last GLOBAL_POSITION_INT
    #: time.monotonic() at which the datagram carrying it reached the socket (the kernel's stamp); None on
    #: links without stamps (serial, TCP)
    position_rx_s: float | None = None

    @property
    def has_position(self) -> bool:
        """True once a GLOBAL_POSITION_INT was converted."""
        return self.x_m is not None

    @property
    def home_known(self) -> bool:
        """A home altitude is known, so z is (the companion must not fly before)."""
        return self.home_source is not None

    @property
    def in_air(self) -> bool:
        """Landed state says airborne (IN_AIR, TAKEOFF or LANDING)."""
        return self.landed_state in ("IN_AIR", "TAKEOFF", "LANDING")


#: HEARTBEAT.system_status values (MAV_STATE) that say the autopilot is in its own failsafe. MAVLink's
#: MAV_STATE names a failsafe for exactly these: CRITICAL ("a non-normal flight mode (failsafe), can still
#: navigate"), EMERGENCY ("failsafe ... lost control ... going down") and FLIGHT_TERMINATION ("terminating
#: itself, failsafe or commanded"). POWEROFF (7), between them in number, is a commanded power-down, not a
#: failsafe. PX4 sends CRITICAL while armed in a failsafe (``HEARTBEAT.hpp``), ArduPilot while any failsafe
#: flag is set (``GCS_MAVLINK_Copter::vehicle_system_status``); docs/sitl.md cites both.
FAILSAFE_SYSTEM_STATUS: frozenset[int] = frozenset({5, 6, 8})
MAV_STATE_NAMES: dict[int, str] = {0: "UNINIT", 1: "BOOT", 2: "CALIBRATING", 3: "STANDBY", 4: "ACTIVE",
                                   5: "CRITICAL", 6: "EMERGENCY", 7: "POWEROFF", 8: "FLIGHT_TERMINATION"}


@dataclass(frozen=True)
class ControlLost:
    """A mode change we did not command, as the HEARTBEAT that carried it said: the new ``mode`` and that
    heartbeat's ``system_status`` (MAV_STATE)."""

    mode: str
    system_status: int

    @property
    def by_failsafe(self) -> bool:
        """The autopilot's own failsafe switched the mode (not a pilot or a ground station)."""
        return self.system_status in FAILSAFE_SYSTEM_STATUS

    @property
    def status_name(self) -> str:
        return MAV_STATE_NAMES.get(self.system_status, str(self.system_status))


@dataclass(frozen=True)
class LinkHealth:
    """How alive the link is. Rates in Hz per message type over the last rate window."""

    connected: bool
    heartbeat_age_s: float | None  # None before the first autopilot heartbeat
    messages_received: int
    message_rates_hz: dict[str, float] = field(default_factory=dict)
    reconnects: int = 0
    bad_signature: int = 0
    unsigned_rejected: int = 0
    send_errors: int = 0
    loss_fraction: float = 0.0  # of the target's frames, from sequence-number gaps over the last window
    command_resends: int = 0  # COMMAND_LONG tries after the first (ACK late or lost), REQUEST_MESSAGEs asked again
    stream_rerequests: int = 0  # streams asked for again because they arrived short of their rate
    stream_rates_hz: dict[str, float] = field(default_factory=dict)  # the watched streams, loss-corrected, wall


class LossMeter:
    """Frames lost on the way from the vehicle, from the gaps in each component's MAVLink sequence numbers
    (as QGroundControl's and MAVSDK's link quality), over fixed windows. A jump back or of more than
    half the sequence space is a restart or a reordering, not a loss."""

    def __init__(self, window_s: float = 2.0, clock: Callable[[], float] = time.monotonic) -> None:
        self._window_s = window_s
        self._clock = clock
        self._start = clock()
        self._last: dict[int, int] = {}  # component id -> last sequence number
        self._received = 0
        self._lost = 0
        self.fraction = 0.0

    def observe(self, component: int, seq: int) -> None:
        last = self._last.get(component)
        self._last[component] = seq
        self._received += 1
        if last is not None:
            gap = (seq - last - 1) & 0xFF
            if gap < 128:
                self._lost += gap
        now = self._clock()
        if now - self._start >= self._window_s:
            total = self._received + self._lost
            self.fraction = self._lost / total if total else 0.0
            self._received = self._lost = 0
            self._start = now


class RateMeter:
    """Per-message-type receive rates over fixed windows (cheap: one dict increment per message)."""

    def __init__(self, window_s: float = 2.0, clock: Callable[[], float] = time.monotonic) -> None:
        self._window_s = window_s
        self._clock = clock
        self._start = clock()
        self._counts: dict[str, int] = {}
        self.rates_hz: dict[str, float] = {}
        self.total = 0

    def count(self, msg_type: str) -> None:
        """Count one message; closes the window when it is over."""
        self.total += 1
        self._counts[msg_type] = self._counts.get(msg_type, 0) + 1
        now = self._clock()
        elapsed = now - self._start
        if elapsed >= self._window_s:
            self.rates_hz = {k: v / elapsed for k, v in self._counts.items()}
            self._counts = {}
            self._start = now


class StateTracker:
    """Folds MAVLink messages from the target autopilot into a ``VehicleState``.

    ``mode_namer(custom_mode, base_mode) -> str`` comes from the autopilot class; ``home_amsl_m`` is a
    configured home altitude (``HomeAltitude``).
    """

    def __init__(
        self,
        origin: GeodeticOrigin,
        mode_namer: Callable[[int, int], str] | None = None,
        clock: Callable[[], float] = time.monotonic,
        home_amsl_m: float | None = None,
    ) -> None:
        self.origin = origin
        self.home = HomeAltitude(origin.alt_m, home_amsl_m)
        self.mode_namer = mode_namer or (lambda custom, base: f"CUSTOM_{custom}")
        self._clock = clock
        self._v: dict[str, Any] = {"time_s": clock()}
        self.last_heartbeat_s: float | None = None

    def snapshot(self) -> VehicleState:
        """The current state as a frozen value."""
        return VehicleState(**self._v)

    def update(self, msg: Any, received_s: float | None = None) -> HomeChange | None:
        """Fold one decoded pymavlink message in (unknown types are ignored); ``received_s`` is when it
        reached the socket (``time.monotonic()``), if known. Returns the home's change a HOME_POSITION made."""
        t = msg.get_type()
        now = self._clock()
        v = self._v
        change = None
        if t == "GLOBAL_POSITION_INT":
            lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
            x, y = self.origin.horizontal(lat, lon)
            rel = msg.relative_alt * 1e-3
            ve, vn, vu = ned_to_enu(msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01)
            v.update(
                x_m=x,
                y_m=y,
                z_m=self.home.z(rel),
                relative_alt_m=rel,
                amsl_m=msg.alt * 1e-3,
                lat_deg=lat,
                lon_deg=lon,
                vx_m_s=ve,
                vy_m_s=vn,
                vz_m_s=vu,
                position_time_s=now,
                position_rx_s=received_s,
            )
            if v.get("heading_rad") is None and msg.hdg != 65535:
                v["heading_rad"] = wrap_pi(math.radians(msg.hdg * 0.01))
        elif t == "HOME_POSITION":
            change = self.home.update(msg.altitude * 1e-3)
            rel = v.get("relative_alt_m")
            v.update(home_amsl_m=self.home.amsl_m, home_source=self.home.source,
                     vehicle_home_amsl_m=self.home.reported_m, z_m=None if rel is None else self.home.z(rel))
        elif t == "ATTITUDE":
            v.update(
                roll_rad=float(msg.roll),
                pitch_rad=float(msg.pitch),
                heading_rad=wrap_pi(float(msg.yaw)),
                yaw_rate_rad_s=float(msg.yawspeed),
            )
        elif t == "HEARTBEAT":
            self.home.set_armed(bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED))
            v.update(
                armed=bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED),
                custom_mode=int(msg.custom_mode),
                base_mode=int(msg.base_mode),
                system_status=int(msg.system_status),
                mode=self.mode_namer(int(msg.custom_mode), int(msg.base_mode)),
            )
            self.last_heartbeat_s = now
        elif t == "EXTENDED_SYS_STATE":
            v["landed_state"] = LANDED_STATE_NAMES.get(int(msg.landed_state), "UNDEFINED")
        elif t == "SYS_STATUS":
            if msg.voltage_battery != 65535:
                v["battery_voltage_v"] = msg.voltage_battery * 1e-3
            if msg.battery_remaining >= 0:
                v["battery_remaining_pct"] = float(msg.battery_remaining)
        elif t == "BATTERY_STATUS":
            if msg.battery_remaining >= 0:
                v["battery_remaining_pct"] = float(msg.battery_remaining)
        elif t == "GPS_RAW_INT":
            v.update(gps_fix_type=int(msg.fix_type), satellites_visible=int(msg.satellites_visible))
        else:
            return None
        v["time_s"] = now
        return change
