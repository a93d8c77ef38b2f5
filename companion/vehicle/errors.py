"""One exception type per capability of the vehicle link.

``VehicleLinkError`` is the base: anything the link cannot do (no heartbeat, refused autopilot, link lost).
``CommandError`` is an acknowledged command that failed; it carries the command id and the MAV_RESULT
(``None`` when no COMMAND_ACK came back at all). ``ControlError`` is about taking/keeping control of the
vehicle (mode switch refused, pilot took over). ``FailsafeConfigError`` is a start-up check that refused the
vehicle's failsafe configuration. ``UnsignedAutopilotError``: the link holds a signing key and the autopilot
sends unsigned MAVLink (its stack cannot sign, or no key was set up on it).

``gimbal/`` is a library that does not import this package (docs/architecture.md, layer rules): it owns
``GimbalError`` and ``CameraError`` (re-exported here), and names what its link raises, ``gimbal.errors.LinkError``
and ``LinkCommandError``. ``VehicleLinkError`` and ``CommandError`` subclass those two, so that the gimbal and
camera clients catch this link's errors without knowing it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from gimbal.errors import CameraError as CameraError
from gimbal.errors import GimbalError as GimbalError
from gimbal.errors import LinkCommandError, LinkError

#: MAV_RESULT names, for messages.
MAV_RESULT_NAMES: dict[int, str] = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
    7: "COMMAND_LONG_ONLY",
    8: "COMMAND_INT_ONLY",
    9: "COMMAND_UNSUPPORTED_MAV_FRAME",
}


class VehicleLinkError(LinkError):
    """The vehicle link cannot do what was asked (connection, heartbeat, autopilot, link loss)."""


class CommandError(VehicleLinkError, LinkCommandError):
    """A MAVLink command was refused or never acknowledged.

    ``result`` is the MAV_RESULT of the COMMAND_ACK, or ``None`` on timeout (no ACK after every retry).
    ``resent`` is True when the refusal answered a resend: the first copy may have been carried out and
    its ACK lost, so the refusal can be the vehicle saying "already doing that".
    """

    def __init__(self, command: int, result: int | None, message: str = "", resent: bool = False) -> None:
        self.resent = resent
        what = "timed out (no COMMAND_ACK)" if result is None else MAV_RESULT_NAMES.get(result, str(result))
        super().__init__(command, result, f"command {command}: {what}" + (f": {message}" if message else ""))

    @property
    def timed_out(self) -> bool:
        """True when no COMMAND_ACK arrived."""
        return self.result is None


class ControlError(VehicleLinkError):
    """Taking, keeping or giving back control of the vehicle failed (mode refused, pilot took over)."""


class FailsafeConfigError(VehicleLinkError):
    """The vehicle's failsafe parameters would leave it flying on with no one in control, or stop its motors
    in the air. ``refused`` holds every refused finding (``companion.vehicle.failsafe.Finding``: ``param``,
    ``value`` as read, ``text``); ``reason`` is one line naming each as ``NAME = VALUE``."""

    def __init__(self, autopilot: str, refused: Sequence[Any], summary: str = "") -> None:
        self.autopilot = autopilot
        self.refused = list(refused)
        self.reason = "; ".join(f.line() for f in self.refused)
        super().__init__(
            f"{autopilot} failsafe configuration refused: {self.reason}. Set the parameters, or name each in "
            "the companion configuration's vehicle.failsafe_override" + (f"\n{summary}" if summary else "")
        )


class UnsignedAutopilotError(VehicleLinkError):
    """Signing is configured but the autopilot sends unsigned MAVLink, so the link (which takes signed frames
    only) cannot use it. ``autopilot`` is the stack ("PX4", "ArduPilot", or "MAV_AUTOPILOT n") from the
    unsigned HEARTBEAT, ``version`` its release from the unsigned AUTOPILOT_VERSION ("1.15.0"; None when none
    came), ``system`` its MAVLink system id, ``advice`` why, and what to do."""

    def __init__(self, autopilot: str, version: str | None, system: int, advice: str) -> None:
        self.autopilot, self.version, self.system, self.advice = autopilot, version, system, advice
        who = f"{autopilot} {version}" if version else f"{autopilot}, version unknown: no AUTOPILOT_VERSION came"
        super().__init__(f"signing is configured but the autopilot ({who}, sysid {system}) sends unsigned "
                         f"MAVLink: {advice}")
