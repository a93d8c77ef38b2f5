"""Autopilot-specific behaviour behind one interface: one class per firmware (as skybrush-server does).

``autopilot_for(heartbeat_autopilot)`` returns ``Px4Autopilot()`` or ``ArduPilotAutopilot()`` and refuses
any other MAV_AUTOPILOT with a clear ``VehicleLinkError``. Each class knows its mode numbers and names,
how to take control (PX4: stream setpoints for more than 1 s, then OFFBOARD; ArduPilot: GUIDED, then
stream), how to hold, land and return, arm and take off, which failsafe parameters to read and how to judge
them. The link-facing methods take a ``ControlLink`` (``VehicleLink`` implements it).
"""

from __future__ import annotations

import logging
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar, Protocol

from companion.vehicle.commands import MAV_RESULT_TEMPORARILY_REJECTED
from companion.vehicle.errors import CommandError, ControlError, VehicleLinkError
from companion.vehicle.failsafe import (
    ARDUPILOT_PARAMS,
    PX4_PARAMS,
    FailsafeReport,
    check_ardupilot,
    check_px4,
)
from companion.vehicle.setpoints import SetpointStreamer
from companion.vehicle.state import MAV_MODE_FLAG_SAFETY_ARMED, VehicleState

log = logging.getLogger(__name__)

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1

MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400


class ControlLink(Protocol):
    """What an autopilot class needs from the link."""

    streamer: SetpointStreamer

    def command(self, command: int, params: Sequence[float] = (), target_component: int = 1) -> Any:
        """Acknowledged COMMAND_LONG to the autopilot; raises CommandError."""
        ...

    def state(self) -> VehicleState:
        """The latest vehicle state."""
        ...

    def wait_state(self, predicate: Callable[[VehicleState], bool], timeout_s: float) -> VehicleState | None:
        """Block until the state satisfies ``predicate`` (None on timeout)."""
        ...

    def expect_mode_change(self) -> None:
        """Tell the takeover watch that the next mode change is ours."""
        ...


class Autopilot(ABC):
    """One firmware's conventions."""

    name: str = "?"
    mav_autopilot: int = -1
    #: Our mode's name (OFFBOARD / GUIDED).
    control_mode: str = "?"
    #: Parameters the start-up failsafe check reads.
    failsafe_params: tuple[str, ...] = ()
    #: The setpoint-loss fallback ends by itself once setpoints reach the vehicle again (PX4: the offboard
    #: fallback clears with its condition, failsafe.cpp checkModeFallback): after a silence of the link the
    #: companion must stop streaming, or the fallback ends without an operator's start.
    fallback_ends_with_setpoints: bool = False

    @abstractmethod
    def mode_name(self, custom_mode: int, base_mode: int) -> str:
        """HEARTBEAT custom_mode -> mode name."""

    @abstractmethod
    def set_mode_params(self, mode: str, armed: bool) -> tuple[float, ...]:
        """MAV_CMD_DO_SET_MODE params for a mode name (ValueError for an unknown name)."""

    @abstractmethod
    def check_failsafe(self, params: Mapping[str, float | None]) -> FailsafeReport:
        """Judge the failsafe parameters."""

    @abstractmethod
    def take_control(self, link: ControlLink, timeout_s: float = 5.0) -> None:
        """Enter our mode with the setpoint stream running (zero velocity). Raises ControlError."""

    def in_our_mode(self, state: VehicleState) -> bool:
        """The vehicle is in the mode in which it follows our setpoints."""
        return state.mode == self.control_mode

    # Shared behaviour -------------------------------------------------------------------------------
    def set_mode(self, link: ControlLink, mode: str, timeout_s: float = 5.0) -> VehicleState:
        """DO_SET_MODE and wait for a HEARTBEAT showing it. Raises ControlError / CommandError.

        No ACK after every resend is not yet a failure: on a lossy link the command may have got through
        and only its ACKs were lost, so the HEARTBEAT decides (for 2 s more)."""
        params = self.set_mode_params(mode, link.state().armed)
        link.expect_mode_change()
        _command_judged_by_state(link, MAV_CMD_DO_SET_MODE, params, lambda s: s.mode == mode)
        st = link.wait_state(lambda s: s.mode == mode, timeout_s)
        if st is None:
            raise ControlError(
                f"{self.name}: mode {mode} acknowledged but not reported within {timeout_s} s "
                f"(mode is {link.state().mode})"
            )
        return st

    def hold(self, link: ControlLink) -> None:
        """Stop and hold position in the autopilot's own hold mode (we stop streaming)."""
        link.streamer.stop()
        self.set_mode(link, self.hold_mode)

    def land(self, link: ControlLink) -> None:
        """Land where it is (MAV_CMD_NAV_LAND)."""
        link.streamer.stop()
        link.expect_mode_change()
        link.command(MAV_CMD_NAV_LAND, (0, 0, 0, math.nan, math.nan, math.nan, math.nan))

    def rtl(self, link: ControlLink) -> None:
        """Return to launch (MAV_CMD_NAV_RETURN_TO_LAUNCH)."""
        link.streamer.stop()
        link.expect_mode_change()
        link.command(MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def arm(self, link: ControlLink, timeout_s: float = 5.0) -> None:
        """Arm and wait for the HEARTBEAT armed flag (which also decides when every ACK was lost)."""
        _command_judged_by_state(link, MAV_CMD_COMPONENT_ARM_DISARM, (1,), lambda s: s.armed)
        if link.wait_state(lambda s: s.armed, timeout_s) is None:
            raise ControlError(f"{self.name}: arming acknowledged but not reported within {timeout_s} s")

    def disarm(self, link: ControlLink) -> None:
        """Disarm (refused by the autopilot in the air)."""
        link.command(MAV_CMD_COMPONENT_ARM_DISARM, (0,))

    hold_mode: str = "?"
    #: (parameter, scale to m) of the lowest altitude RTL returns at
    rtl_altitude_param: tuple[str, float] = ("", 1.0)

    @abstractmethod
    def takeoff(self, link: ControlLink, altitude_m: float, timeout_s: float = 60.0) -> None:
        """Arm, climb to ``altitude_m`` above home, end in our mode with the stream running."""


#: how long the vehicle's state may take to show a command whose ACKs were lost (s)
EFFECT_WAIT_S = 2.0


def _command_judged_by_state(
    link: ControlLink, command: int, params: Sequence[float], effect: Callable[[VehicleState], bool],
    refused_resend_ok: bool = False,
) -> None:
    """An acknowledged command that, when no ACK came after every resend, succeeded if the vehicle's state
    shows ``effect`` within EFFECT_WAIT_S: a copy got through and only its ACKs were lost. With
    ``refused_resend_ok`` a refusal of a resend is judged the same way (the first copy was carried out and
    the resend met a vehicle already doing it, as a second take-off meets a climbing vehicle)."""
    try:
        link.command(command, params)
    except CommandError as e:
        judged = e.timed_out or (refused_resend_ok and e.resent)
        if not (judged and link.wait_state(effect, EFFECT_WAIT_S) is not None):
            raise


def _wait_altitude(link: ControlLink, altitude_m: float, timeout_s: float) -> None:
    """Until ``altitude_m`` above home (relative_alt) is reached."""
    def reached(s: VehicleState) -> bool:
        return s.relative_alt_m is not None and s.relative_alt_m >= altitude_m - 0.5

    if link.wait_state(reached, timeout_s) is None:
        raise ControlError(f"take-off did not reach {altitude_m:g} m above home within {timeout_s:g} s")


#: PX4: a refused switch to OFFBOARD (TEMPORARILY_REJECTED) is asked again this many times
OFFBOARD_RETRIES = 2


class Px4Autopilot(Autopilot):
    """PX4: custom_mode = main << 16 | sub << 24; OFFBOARD after > 1 s of setpoints."""

    name = "PX4"
    mav_autopilot = MAV_AUTOPILOT_PX4
    control_mode = "OFFBOARD"
    hold_mode = "AUTO_LOITER"
    fallback_ends_with_setpoints = True
    failsafe_params = PX4_PARAMS
    #: RTL returns at least this high (m): above it, at the current altitude
    rtl_altitude_param = ("RTL_RETURN_ALT", 1.0)
    #: Setpoints are streamed this long before requesting OFFBOARD (PX4 wants > 1 s).
    pre_stream_s = 1.2

    MAIN: ClassVar[dict[int, str]] = {
        1: "MANUAL",
        2: "ALTCTL",
        3: "POSCTL",
        4: "AUTO",
        5: "ACRO",
        6: "OFFBOARD",
        7: "STABILIZED",
        8: "RATTITUDE",
    }
    AUTO_SUB: ClassVar[dict[int, str]] = {
        1: "READY",
        2: "TAKEOFF",
        3: "LOITER",
        4: "MISSION",
        5: "RTL",
        6: "LAND",
        8: "FOLLOW_TARGET",
        9: "PRECLAND",
    }

    def mode_name(self, custom_mode: int, base_mode: int) -> str:
        """E.g. 0x00060000 -> OFFBOARD, 0x03040000 -> AUTO_LOITER."""
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        name = self.MAIN.get(main, f"MAIN_{main}")
        if main == 4:
            return f"AUTO_{self.AUTO_SUB.get(sub, str(sub))}"
        return name

    def set_mode_params(self, mode: str, armed: bool) -> tuple[float, ...]:
        """(base mode flags, main, sub)."""
        base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        if mode.startswith("AUTO_"):
            subs = {v: k for k, v in self.AUTO_SUB.items()}
            if mode[5:] not in subs:
                raise ValueError(f"unknown PX4 mode {mode!r}")
            return (float(base), 4.0, float(subs[mode[5:]]))
        mains = {v: k for k, v in self.MAIN.items()}
        if mode not in mains:
            raise ValueError(f"unknown PX4 mode {mode!r}")
        return (float(base), float(mains[mode]), 0.0)

    def check_failsafe(self, params: Mapping[str, float | None]) -> FailsafeReport:
        """COM_OF_LOSS_T, COM_OBL_RC_ACT, GF_*."""
        return check_px4(params)

    def take_control(self, link: ControlLink, timeout_s: float = 5.0) -> None:
        """Stream zero velocity for > 1 s, then OFFBOARD; the stream keeps running. PX4 answers
        TEMPORARILY_REJECTED when the stream's newest setpoint is stale at that moment (a companion starved
        of CPU for half a second): the switch is asked again after another ``pre_stream_s``, up to
        ``OFFBOARD_RETRIES`` times, instead of abandoning a take-off that reached its altitude."""
        import time

        link.streamer.stop_moving()
        link.streamer.start()
        try:
            for attempt in range(OFFBOARD_RETRIES + 1):
                time.sleep(self.pre_stream_s)  # PX4 refuses OFFBOARD without > 1 s of setpoints
                try:
                    self.set_mode(link, "OFFBOARD", timeout_s)
                    return
                except CommandError as e:
                    if e.result != MAV_RESULT_TEMPORARILY_REJECTED or attempt == OFFBOARD_RETRIES:
                        raise
                    log.warning("PX4 refused OFFBOARD for now (the setpoint stream was stale): asking again")
        except Exception:
            link.streamer.stop()
            raise

    def takeoff(self, link: ControlLink, altitude_m: float, timeout_s: float = 60.0) -> None:
        """Arm, MAV_CMD_NAV_TAKEOFF (param7 = AMSL altitude on PX4), then OFFBOARD at altitude."""
        st = link.state()
        if st.lat_deg is None:
            raise ControlError("PX4 take-off needs a position (no GLOBAL_POSITION_INT yet)")
        if not st.home_known:
            raise ControlError("PX4 take-off needs a home (no HOME_POSITION yet)")
        if not st.armed:
            self.arm(link)
        # param7 is AMSL in the vehicle's own frame (GPS bias and all): its home there is alt − relative_alt,
        # taken from the newest position, after the arming reset of home
        st = link.state()
        assert st.amsl_m is not None and st.relative_alt_m is not None
        home_amsl_m = st.amsl_m - st.relative_alt_m
        link.expect_mode_change()
        _command_judged_by_state(link, MAV_CMD_NAV_TAKEOFF,
                                 (-1, 0, 0, math.nan, math.nan, math.nan, home_amsl_m + altitude_m),
                                 lambda s: s.mode == "AUTO_TAKEOFF" or s.in_air, refused_resend_ok=True)
        _wait_altitude(link, altitude_m, timeout_s)
        self.take_control(link)


class ArduPilotAutopilot(Autopilot):
    """ArduPilot Copter: custom_mode = mode number; GUIDED, then stream velocity targets."""

    name = "ArduPilot"
    mav_autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA
    control_mode = "GUIDED"
    #: BRAKE stops and holds, ignoring the sticks (mode_brake.cpp); LOITER would fly a transmitter's throttle
    #: stick, and one left at low throttle descends (mode_loiter.cpp, issue 21 item 5)
    hold_mode = "BRAKE"
    failsafe_params = ARDUPILOT_PARAMS
    #: RTL returns at least this high (cm): above it, at the current altitude
    rtl_altitude_param = ("RTL_ALT", 0.01)

    MODES: ClassVar[dict[int, str]] = {
        0: "STABILIZE",
        1: "ACRO",
        2: "ALT_HOLD",
        3: "AUTO",
        4: "GUIDED",
        5: "LOITER",
        6: "RTL",
        7: "CIRCLE",
        9: "LAND",
        11: "DRIFT",
        13: "SPORT",
        15: "AUTOTUNE",
        16: "POSHOLD",
        17: "BRAKE",
        18: "THROW",
        20: "GUIDED_NOGPS",
        21: "SMART_RTL",
    }

    def mode_name(self, custom_mode: int, base_mode: int) -> str:
        """E.g. 4 -> GUIDED."""
        return self.MODES.get(custom_mode, f"MODE_{custom_mode}")

    def set_mode_params(self, mode: str, armed: bool) -> tuple[float, ...]:
        """(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode number)."""
        numbers = {v: k for k, v in self.MODES.items()}
        if mode not in numbers:
            raise ValueError(f"unknown ArduPilot Copter mode {mode!r}")
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(numbers[mode]))

    def check_failsafe(self, params: Mapping[str, float | None]) -> FailsafeReport:
        """GUID_TIMEOUT, FS_GCS_*, FENCE_*."""
        return check_ardupilot(params)

    def take_control(self, link: ControlLink, timeout_s: float = 5.0) -> None:
        """GUIDED, then stream (zero velocity until the controller speaks)."""
        link.streamer.stop_moving()
        self.set_mode(link, "GUIDED", timeout_s)
        link.streamer.start()

    def takeoff(self, link: ControlLink, altitude_m: float, timeout_s: float = 60.0) -> None:
        """GUIDED, arm, MAV_CMD_NAV_TAKEOFF (param7 = relative altitude), stream at altitude."""
        if not self.in_our_mode(link.state()):
            self.set_mode(link, "GUIDED")
        if not link.state().armed:
            self.arm(link)
        _command_judged_by_state(link, MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, 0, 0, altitude_m),
                                 lambda s: s.in_air, refused_resend_ok=True)
        _wait_altitude(link, altitude_m, timeout_s)
        link.streamer.stop_moving()
        link.streamer.start()


def autopilot_for(mav_autopilot: int) -> Autopilot:
    """The class for a HEARTBEAT.autopilot value; anything but PX4 or ArduPilot is refused."""
    if mav_autopilot == MAV_AUTOPILOT_PX4:
        return Px4Autopilot()
    if mav_autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ArduPilotAutopilot()
    raise VehicleLinkError(
        f"autopilot type {mav_autopilot} (MAV_AUTOPILOT) is not supported: this companion drives PX4 (12) "
        "or ArduPilot (3) only"
    )
