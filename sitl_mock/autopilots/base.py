"""The interface every autopilot behaviour class implements."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from .. import modes as M
from ..airframe import Limits

if TYPE_CHECKING:
    from ..vehicle import Vehicle


def int_param(v: float, default: int = 0) -> int:
    """int() of a command or parameter value; NaN (MAVLink's 'unset') and infinities give ``default``."""
    return round(v) if math.isfinite(v) else default


@dataclass(frozen=True)
class FenceCheck:
    """The stack's geofence verdict: breached, and what it does then (a mode, or motors off)."""

    breached: bool
    mode: str | None
    terminate: bool = False


class Autopilot(ABC):
    """What one stack decides: its modes, failsafes, limits, command results and message semantics.

    Holds no state of its own beyond what the stack keeps (e.g. the last ground-station heartbeat); the
    vehicle's state is read and changed through ``self.v``.
    """

    name: ClassVar[str]  # "px4" / "ardupilot": the flavour in configs and truth
    mav_autopilot: ClassVar[int]  # HEARTBEAT.autopilot
    initial_mode: ClassVar[str]
    hold_mode: ClassVar[str]
    land_mode: ClassVar[str]
    rtl_mode: ClassVar[str]
    #: MAV_RESULT for a command refused in the current state
    refused: ClassVar[int]
    #: the mode entered when an AUTO take-off reaches its altitude (None: the stack has no such mode)
    mode_after_takeoff: ClassVar[str | None] = None
    #: the gimbal manager ignores roll (ArduPilot's pitch/yaw mounts)
    gimbal_roll_forced_zero: ClassVar[bool] = False
    #: GIMBAL_MANAGER_SET_PITCHYAW moves only when both angles are given
    pitchyaw_needs_both: ClassVar[bool] = False
    #: GIMBAL_MANAGER_STATUS goes out at once when a configure changes the primary control (ArduPilot:
    #: ``AP_Mount_Backend::handle_gimbal_manager_configure``, only if ``prev_control_id != mavlink_control_id``;
    #: PX4 only at the stream's rate: streams/GIMBAL_MANAGER_STATUS.hpp)
    pushes_gimbal_manager_status: ClassVar[bool] = False
    #: message id -> the rate (Hz) each new link streams it at (interval 0 in SET_MESSAGE_INTERVAL: this rate)
    stream_rates_hz: ClassVar[Mapping[int, float]]

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle
        self.last_gcs_heartbeat_t = -1.0  # sim s of the last heartbeat that keeps the data-link failsafe quiet

    # ---- modes --------------------------------------------------------------------------------
    def behaviour(self, mode: str) -> str:
        return M.behaviour(self.name, mode)

    def custom_mode(self, mode: str) -> int:
        return M.custom_mode(self.name, mode)

    @abstractmethod
    def mode_from_command(self, base_mode: float, custom: float, sub: float) -> tuple[str | None, int]:
        """MAV_CMD_DO_SET_MODE's parameters: (the mode, ACCEPTED) or (None, the MAV_RESULT refusing it)."""

    @abstractmethod
    def set_mode_message_fields(self, custom_mode: int) -> tuple[int, int]:
        """SET_MODE.custom_mode as the (custom, sub) that DO_SET_MODE would carry."""

    def needs_position(self, mode: str) -> bool:
        """The mode cannot be entered without a position estimate."""
        return self.behaviour(mode) in (M.OFFBOARD, M.RTL, M.TAKEOFF)

    def may_enter(self, mode: str) -> bool:
        """Stack-specific conditions for entering ``mode`` beyond position and arming (True: allowed)."""
        return True

    def may_arm(self) -> bool:
        """Stack-specific arming conditions beyond GPS and battery (True: allowed)."""
        return True

    # ---- flight -------------------------------------------------------------------------------
    @abstractmethod
    def limits(self) -> Limits:
        """The speed limits the stack's parameters set."""

    @abstractmethod
    def takeoff_climb_m_s(self, height_m: float, climb_max_m_s: float) -> float:
        """Take-off climb rate at this height above home."""

    @abstractmethod
    def land_descent_m_s(self, height_m: float, descent_max_m_s: float) -> float:
        """Landing descent rate at this height above home."""

    @abstractmethod
    def rtl_altitude_m(self) -> float:
        """Return altitude above home."""

    @abstractmethod
    def rtl_cruise_m_s(self, xy_max_m_s: float) -> float:
        """Horizontal speed of a return."""

    @abstractmethod
    def takeoff(self, param7: float) -> int:
        """MAV_CMD_NAV_TAKEOFF with param7 (altitude); the MAV_RESULT."""

    @abstractmethod
    def on_setpoint(self, msg: Any) -> None:
        """SET_POSITION_TARGET_LOCAL_NED addressed to this vehicle."""

    # ---- failsafes ----------------------------------------------------------------------------
    @abstractmethod
    def check_failsafes(self, t: float, airborne: bool) -> None:
        """The stack's own failsafes (setpoint, RC, data-link and position loss, geofence), once per step."""

    @abstractmethod
    def geofence(self, horizontal_m: float, height_m: float) -> FenceCheck:
        """Whether this position (from home) breaches the fence, and what the stack then does."""

    @abstractmethod
    def auto_disarm_delay_s(self, behaviour: str, took_off: bool) -> float:
        """Seconds armed on the ground before the stack disarms (<= 0: never)."""

    @abstractmethod
    def on_heartbeat(self, msg: Any) -> None:
        """A heartbeat: the ground station's keeps the data-link failsafe quiet."""

    def on_mode_commanded(self, mode: str) -> None:  # noqa: B027 (a stack that keeps no intention ignores it)
        """A pilot, ground station or companion selected ``mode`` (not a failsafe)."""

    @property
    def in_failsafe(self) -> bool:
        """A failsafe is active (PX4: an action is flown; ArduPilot: a failsafe condition holds)."""
        return False

    @abstractmethod
    def system_status(self) -> int:
        """HEARTBEAT.system_status (MAV_STATE) as the stack derives it (``sitl_mock/system_status.py``)."""

    def pilot_climb_m_s(self) -> float | None:
        """The climb rate (m/s) the pilot's throttle stick asks for in this mode; None: sticks not flown."""
        return None

    # ---- parameters and identity --------------------------------------------------------------
    def accepts_param_set(self, name: str, param_type: int) -> bool:
        """Whether a PARAM_SET of ``name`` with this wire type is applied."""
        return True

    def on_request_data_stream(self, msg: Any, link: Any) -> None:  # noqa: B027 (PX4 has no stream groups)
        """REQUEST_DATA_STREAM: the legacy stream-group request."""

    @abstractmethod
    def version(self) -> tuple[int, int]:
        """AUTOPILOT_VERSION's (capabilities, flight_sw_version)."""
