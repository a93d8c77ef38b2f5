"""Why a link holding a signing key hears no signed autopilot: the start-up diagnosis of an unsigned one.

With a key the link takes signed frames only (``link.py``), so an autopilot that cannot sign, or has no key set
up, is never heard: no HEARTBEAT is ever accepted. The receiver hands the frames it rejected as unsigned to an
``UnsignedAutopilotWatch``, which keeps only the autopilot's HEARTBEAT and AUTOPILOT_VERSION, and only to name
it. Nothing it sees reaches the state, the waits or the subscribers, and no peer is confirmed by it: the link
never falls back to unsigned traffic. Once the autopilot has been heard unsigned for ``MIN_WAIT_S`` with no
signed HEARTBEAT (it sends one a second, so a signing one would have been heard by then), and its
AUTOPILOT_VERSION has come or ``window_s`` is over, ``verdict`` gives the ``UnsignedAutopilotError`` that
open() raises: the stack, the release and what to do (docs/vehicle.md, "Signing").

What the stacks do (docs/sitl.md, "Fidelity: MAVLink signing"): PX4 v1.14-v1.16 have no signing code, so
they send unsigned and check no signature; PX4 signs from v1.17 (spec-aligned in v1.18) once a key is
provisioned with SETUP_SIGNING; ArduPilot signs once a key was set up with SETUP_SIGNING, on MAVLink2 ports.
"""

from __future__ import annotations

from typing import Any

from companion.vehicle.errors import UnsignedAutopilotError

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_GCS = 6
MSG_ID_HEARTBEAT = 0
MSG_ID_AUTOPILOT_VERSION = 148
#: the message ids the watch reads from rejected frames (all others are left unparsed)
DIAGNOSED_IDS = frozenset({MSG_ID_HEARTBEAT, MSG_ID_AUTOPILOT_VERSION})
#: the first PX4 release with MAVLink signing (PX4 docs/en/releases/1.18.md: "If you used signing in v1.17")
PX4_SIGNING_FROM = (1, 17, 0)
#: heard unsigned this long (s) with no signed HEARTBEAT before refusing (autopilots send one a second)
MIN_WAIT_S = 1.5
#: ... and refusing without a version this long (s) after the first unsigned HEARTBEAT
WINDOW_S = 3.0
#: AUTOPILOT_VERSION is asked for (MAV_CMD_REQUEST_MESSAGE) at most this often (s)
REQUEST_EVERY_S = 0.5
#: FIRMWARE_VERSION_TYPE (the low byte of flight_sw_version) -> suffix; OFFICIAL (255) has none
_VERSION_TYPES = {0: "dev", 64: "alpha", 128: "beta", 192: "rc"}
_KEY = "vehicle.signing_key"


def firmware_version_text(flight_sw_version: int) -> str:
    """AUTOPILOT_VERSION.flight_sw_version (major << 24 | minor << 16 | patch << 8 | type, as PX4 and
    ArduPilot fill it) -> "1.15.0", or "1.17.0 alpha" for a release that is not official."""
    v = int(flight_sw_version) & 0xFFFFFFFF
    text = f"{v >> 24}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}"
    kind = v & 0xFF
    return text if kind == 255 else f"{text} {_VERSION_TYPES.get(kind, f'type {kind}')}"


def frame_id_if_unsigned(frame: bytes) -> int | None:
    """The message id of one whole unsigned frame (MAVLink 1, or MAVLink 2 without the signed flag), else
    None (a signed frame, or not a frame's start)."""
    if len(frame) >= 10 and frame[0] == 0xFD and not frame[2] & 0x01:
        return frame[7] | (frame[8] << 8) | (frame[9] << 16)
    if len(frame) >= 6 and frame[0] == 0xFE:
        return frame[5]
    return None


def _advice(mav_autopilot: int, version: tuple[int, int, int] | None) -> str:
    """Why this stack at this release sends unsigned, and what to do about it."""
    remove = f"or remove {_KEY} for this drone"
    if mav_autopilot == MAV_AUTOPILOT_PX4:
        if version is not None and version < PX4_SIGNING_FROM:
            return ("PX4 before v1.17 has no MAVLink signing (v1.14-v1.16 send unsigned and check no signature). "
                    f"Run PX4 v1.17 or later with this key provisioned on it (SETUP_SIGNING), {remove}")
        if version is not None:
            return ("this PX4 signs only once a key is provisioned on it (SETUP_SIGNING; kept on the SD card). "
                    f"Provision this key on the vehicle, {remove}")
        return ("PX4 before v1.17 has no MAVLink signing, and later releases sign only once a key is provisioned "
                f"on them (SETUP_SIGNING). Provision this key on a PX4 v1.17 or later, {remove}")
    if mav_autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ("ArduPilot signs only once a key has been set up on it with SETUP_SIGNING (MAVProxy "
                "`signing setup`, Mission Planner), and only on ports whose SERIALn_PROTOCOL is 2 (MAVLink2). "
                f"Set up this key on the vehicle, {remove}")
    return f"MAV_AUTOPILOT {mav_autopilot} is not supported here (PX4 12 or ArduPilot 3 only)"


def unsigned_autopilot_error(mav_autopilot: int, system: int, flight_sw_version: int | None) -> UnsignedAutopilotError:
    """The error for an autopilot heard unsigned (HEARTBEAT.autopilot, its system id, and its
    AUTOPILOT_VERSION.flight_sw_version if one came)."""
    name = {MAV_AUTOPILOT_PX4: "PX4", MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot"}.get(
        mav_autopilot, f"MAV_AUTOPILOT {mav_autopilot}")
    version = None
    if flight_sw_version is not None:
        v = int(flight_sw_version)
        version = ((v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF)
    text = None if flight_sw_version is None else firmware_version_text(flight_sw_version)
    return UnsignedAutopilotError(name, text, system, _advice(mav_autopilot, version))


class UnsignedAutopilotWatch:
    """The unsigned HEARTBEAT and AUTOPILOT_VERSION of the autopilot (component ``autopilot_component`` of
    ``target_system``, None: the first heard), to name it. Times are ``time.monotonic()`` seconds passed in;
    one thread feeds it, another may ask (each call reads or writes a few attributes at once)."""

    def __init__(self, autopilot_component: int = 1, target_system: int | None = None,
                 window_s: float = WINDOW_S, min_wait_s: float = MIN_WAIT_S,
                 request_every_s: float = REQUEST_EVERY_S) -> None:
        self.autopilot_component = autopilot_component
        self.target_system = target_system
        self.window_s = window_s
        self.min_wait_s = min(min_wait_s, window_s)
        self.request_every_s = request_every_s
        self.system: int | None = None  # the autopilot heard unsigned
        self.address: Any = None  # where its HEARTBEAT came from (UDP), for the version request
        self.mav_autopilot: int | None = None
        self.flight_sw_version: int | None = None
        self.first_heard_s: float | None = None
        self._last_request_s = -float("inf")

    def feed(self, msg: Any, address: Any, now: float) -> bool:
        """One unsigned message (decoded without a key); True if it was the autopilot's HEARTBEAT or, once
        that was heard, its AUTOPILOT_VERSION."""
        src, comp, mtype = msg.get_srcSystem(), msg.get_srcComponent(), msg.get_type()
        if comp != self.autopilot_component:
            return False
        if mtype == "HEARTBEAT":
            if msg.autopilot == MAV_AUTOPILOT_INVALID or msg.type == MAV_TYPE_GCS:
                return False
            if self.target_system is not None and src != self.target_system:
                return False
            if self.system is not None and src != self.system:
                return False  # the first autopilot heard is the one diagnosed
            if self.system is None:
                self.system, self.first_heard_s = src, now
            self.mav_autopilot, self.address = int(msg.autopilot), address
            return True
        if mtype == "AUTOPILOT_VERSION" and self.system is not None and src == self.system:
            self.flight_sw_version = int(msg.flight_sw_version)
            return True
        return False

    def next_request(self, now: float) -> bool:
        """Ask for AUTOPILOT_VERSION now (and note it): heard, no version yet, and the last ask long enough ago."""
        if self.system is None or self.flight_sw_version is not None:
            return False
        if now - self._last_request_s < self.request_every_s:
            return False
        self._last_request_s = now
        return True

    def verdict(self, now: float) -> UnsignedAutopilotError | None:
        """The error to refuse with, once the wait is over; None before (or when no autopilot was heard)."""
        first, system, autopilot = self.first_heard_s, self.system, self.mav_autopilot
        if first is None or system is None or autopilot is None:
            return None
        waited = now - first
        if waited < self.min_wait_s or (self.flight_sw_version is None and waited < self.window_s):
            return None
        return unsigned_autopilot_error(autopilot, system, self.flight_sw_version)
