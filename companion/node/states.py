"""The companion's flight states and which operator command is accepted in which state (pure).

    connecting -> ready --start--> taking_off -> covering --hold--> holding --start--> covering
                                    covering --land/rtl--> staggering -> landing | returning -> ready
    taking_off | covering | staggering --a mode change we did not command--> taken_over | autopilot_failsafe
    taken_over | autopilot_failsafe --start (explicit)--> covering

A mode change we did not command always ends control: ``autopilot_failsafe`` when the HEARTBEAT that
carried it said the autopilot is in its own failsafe (system_status CRITICAL, EMERGENCY or
FLIGHT_TERMINATION; ``companion.vehicle.state.ControlLost``), ``taken_over`` otherwise (a pilot or a ground
station). The two leave control the same way, and only an operator command (``start``, or hold, land, rtl)
leaves them; nothing is taken back on its own.

``covering`` pauses itself (zero velocity, still streaming) while its inputs are lost (stale telemetry,
mesh silent, no operator map) and resumes when they return; that is a flag, not a state. A link outage on
ArduPilot, whose GUIDED timeout stops the vehicle without a mode change, is such a pause.
"""

from __future__ import annotations

from enum import StrEnum


class FlightState(StrEnum):
    """Where the companion is in its flight."""

    CONNECTING = "connecting"
    READY = "ready"
    TAKING_OFF = "taking_off"
    COVERING = "covering"
    HOLDING = "holding"
    STAGGERING = "staggering"
    LANDING = "landing"
    RETURNING = "returning"
    TAKEN_OVER = "taken_over"
    AUTOPILOT_FAILSAFE = "autopilot_failsafe"
    STOPPED = "stopped"


#: states in which the companion streams setpoints (it is in control)
IN_CONTROL = frozenset({FlightState.COVERING, FlightState.STAGGERING})
#: states a mode change we did not command ends (the link streams, or is about to)
CONTROLLING = frozenset({FlightState.TAKING_OFF, FlightState.COVERING, FlightState.STAGGERING})
ACTIONS = ("start", "hold", "land", "rtl")


def accept(state: FlightState, action: str, busy: bool) -> tuple[bool, str]:
    """Whether ``action`` is accepted in ``state`` (``busy``: another action is still running), and why."""
    if action not in ACTIONS:
        return False, f"unknown action {action!r}"
    if state in (FlightState.CONNECTING, FlightState.STOPPED):
        return False, f"not ready ({state.value})"
    if action == "start":
        if busy:
            return False, "another action is in progress"
        if state in (FlightState.COVERING, FlightState.TAKING_OFF):
            return True, f"already {state.value}"
        return True, "starting"
    if action == "hold":
        return True, "holding"
    # land / rtl: always accepted once flying or ready (a landed drone just stays)
    return True, "staggered " + ("landing" if action == "land" else "return to launch")


def status_mode(state: FlightState, paused: bool, home_known: bool = True) -> str:
    """The ``mode`` string published in DroneStatus (docs/mesh.md); ``no_home``: ready, but without a home
    altitude its z is unknown and ``start`` is refused."""
    if state is FlightState.READY and not home_known:
        return "no_home"
    if state is FlightState.COVERING:
        return "paused" if paused else "coverage"
    return {
        FlightState.READY: "idle", FlightState.HOLDING: "hold", FlightState.STAGGERING: "staggering",
        FlightState.LANDING: "landing", FlightState.RETURNING: "rtl",
    }.get(state, state.value)


def stagger_altitude_m(base_m: float, step_m: float, rank: int) -> float:
    """The altitude a drone of ``rank`` goes to before handing land/RTL to its autopilot: distinct per rank,
    so drones descend (or return) at different heights and never through each other."""
    return base_m + step_m * rank
