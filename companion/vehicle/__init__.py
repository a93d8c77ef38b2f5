"""The companion's MAVLink link to its own autopilot (PX4 or ArduPilot), over pymavlink.

Modules, each with one job (their docstrings say how to use them):

* ``connection`` — ``udpin://``, ``udpout://``, ``tcp://``, ``serial://`` strings, parsed.
* ``transport`` — the byte transports: our own UDP socket (kernel stamps, confirmed peers), pymavlink's
  TCP / serial ``mavfile`` as a byte pipe.
* ``receiver`` — the one reader of a link's transport (thread ``mavlink-rx``): reads on ``settle()``,
  eagerly while an answer is awaited, or as a backstop; drops unwanted frames before decoding.
* ``link`` — ``VehicleLink`` / ``LinkConfig``: 1 Hz onboard-computer HEARTBEAT gated on application health,
  autopilot detection, stream rates, parameters, commands, control, signing.
* ``autopilot`` — ``Px4Autopilot`` / ``ArduPilotAutopilot``: modes, take control, hold, land, RTL, take-off.
* ``state`` — ``VehicleState`` (swarm-frame ENU, SI units) and ``LinkHealth``.
* ``frames`` — ``GeodeticOrigin`` (pymap3d) and NED <-> ENU.
* ``setpoints`` — type_mask constants, ``VelocityCommand`` validity, ``SetpointStreamer`` (>= 10 Hz thread).
* ``commands`` — COMMAND_LONG with ACK and MAVSDK-style retries; ``MessageWaiters``.
* ``failsafe`` — start-up checks of COM_OF_LOSS_T / COM_OBL_RC_ACT / GF_* and GUID_TIMEOUT / FS_GCS_* /
  FENCE_*.
* ``signing`` — key file (owner-only) and persisted signing timestamp.
* ``errors`` — ``VehicleLinkError`` and one subclass per capability.

Quick start::

    from companion.vehicle import GeodeticOrigin, LinkConfig, VehicleLink
    origin = GeodeticOrigin(47.397742, 8.545594, 488.0)
    with VehicleLink(LinkConfig("udpin://127.0.0.1:14540", origin)) as link:
        link.check_failsafe()
        link.take_control()
        link.set_velocity(1.0, 0.0, 0.0, 0.0)   # 1 m/s east
"""

from __future__ import annotations

from companion.vehicle.autopilot import ArduPilotAutopilot, Autopilot, Px4Autopilot, autopilot_for
from companion.vehicle.connection import ConnectionSpec, parse_connection_string
from companion.vehicle.errors import (
    CameraError,
    CommandError,
    ControlError,
    FailsafeConfigError,
    GimbalError,
    UnsignedAutopilotError,
    VehicleLinkError,
)
from companion.vehicle.failsafe import FailsafeReport, Finding
from companion.vehicle.frames import GeodeticOrigin
from companion.vehicle.link import LinkConfig, VehicleLink
from companion.vehicle.params import ParamEncoding
from companion.vehicle.setpoints import SetpointStreamer, VelocityCommand
from companion.vehicle.state import ControlLost, LinkHealth, VehicleState

__all__ = [
    "ArduPilotAutopilot",
    "Autopilot",
    "CameraError",
    "CommandError",
    "ConnectionSpec",
    "ControlError",
    "ControlLost",
    "FailsafeConfigError",
    "FailsafeReport",
    "Finding",
    "GeodeticOrigin",
    "GimbalError",
    "LinkConfig",
    "LinkHealth",
    "ParamEncoding",
    "Px4Autopilot",
    "SetpointStreamer",
    "UnsignedAutopilotError",
    "VehicleLink",
    "VehicleLinkError",
    "VehicleState",
    "VelocityCommand",
    "autopilot_for",
    "parse_connection_string",
]
