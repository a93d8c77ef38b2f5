"""How a parameter's value sits in PARAM_VALUE / PARAM_SET's float field, and how to get it back.

MAVLink carries every parameter in one float (``param_value``) beside its MAV_PARAM_TYPE. Two encodings are
in use (https://mavlink.io/en/services/parameter.html#parameter-encoding):

- **bytewise** (PX4): an integer's bytes are copied into the float's four bytes, so an int32 of 7 arrives as
  the float 9.8e-45. PX4 advertises MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE in AUTOPILOT_VERSION
  (PX4/PX4-Autopilot ``src/modules/mavlink/mavlink_parameters.cpp``, ``send_param``: a ``memcpy``).
- **C cast** (ArduPilot): the integer is converted to a float (``AP_Param::cast_to_float``, advertised as
  MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST).

The encoding is the autopilot's, never a guess from the float: a small bytewise integer looks like a
denormal float, but an int32 such as 1084227584 has the bytes of 5.0. ``encoding_from_capabilities`` reads it
from AUTOPILOT_VERSION; ``encoding_for_autopilot`` is the fallback by HEARTBEAT.autopilot.
"""

from __future__ import annotations

import enum
import math
import struct

from companion.vehicle.errors import VehicleLinkError

# MAV_PARAM_TYPE
UINT8, INT8, UINT16, INT16, UINT32, INT32, UINT64, INT64, REAL32, REAL64 = range(1, 11)

MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE = 16
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST = 131072
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12

#: struct format of each integer type that fits the 4-byte field (in its first bytes, little-endian)
_INT_FORMATS: dict[int, str] = {UINT8: "<B", INT8: "<b", UINT16: "<H", INT16: "<h", UINT32: "<I", INT32: "<i"}


class ParamEncoding(enum.Enum):
    """How integers sit in the float field."""

    BYTEWISE = "bytewise"
    C_CAST = "c_cast"


class ParamEncodingError(VehicleLinkError):
    """A value cannot be decoded or encoded (a type the field cannot hold, or a non-integer for an integer
    type); the message names the parameter."""


def encoding_from_capabilities(capabilities: int) -> ParamEncoding | None:
    """The encoding AUTOPILOT_VERSION.capabilities declares; None if it declares neither or both."""
    bytewise = bool(capabilities & MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
    c_cast = bool(capabilities & MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
    if bytewise == c_cast:
        return None
    return ParamEncoding.BYTEWISE if bytewise else ParamEncoding.C_CAST


def encoding_for_autopilot(mav_autopilot: int) -> ParamEncoding | None:
    """The encoding each stack is known to use, by HEARTBEAT.autopilot (None: not known)."""
    return {MAV_AUTOPILOT_PX4: ParamEncoding.BYTEWISE, MAV_AUTOPILOT_ARDUPILOTMEGA: ParamEncoding.C_CAST}.get(
        mav_autopilot
    )


def is_integer_type(param_type: int) -> bool:
    """An integer MAV_PARAM_TYPE."""
    return UINT8 <= param_type <= INT64


def decode_param_value(name: str, wire_value: float, param_type: int, encoding: ParamEncoding) -> float:
    """The value the autopilot holds: an ``int`` for integer types, a ``float`` for REAL32.

    Raises ``ParamEncodingError`` for a 64-bit integer sent bytewise (the field has four bytes) and for a
    C-cast integer that is not finite."""
    if not is_integer_type(param_type):
        return float(wire_value)
    if encoding is ParamEncoding.C_CAST:
        if not math.isfinite(wire_value):
            raise ParamEncodingError(f"{name}: integer parameter (type {param_type}) sent as {wire_value}")
        return round(wire_value)
    if param_type not in _INT_FORMATS:
        raise ParamEncodingError(f"{name}: MAV_PARAM_TYPE {param_type} does not fit PARAM_VALUE bytewise")
    fmt = _INT_FORMATS[param_type]
    # float32 -> Python float -> float32 keeps every bit pattern except a signalling NaN's, which comes back
    # quieted: int32s 2139095041..2143289343 and -8388607..-4194305, which no parameter of ours takes
    raw = struct.pack("<f", wire_value)
    return int(struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0])


def encode_param_value(name: str, value: float, param_type: int, encoding: ParamEncoding) -> float:
    """The float to put in PARAM_SET.param_value for ``value`` of ``param_type``.

    Raises ``ParamEncodingError`` for a non-integer value of an integer type, one out of the type's range, or
    a type the field cannot carry bytewise."""
    if not is_integer_type(param_type):
        return float(value)
    if not float(value).is_integer():
        raise ParamEncodingError(f"{name}: {value!r} is not an integer (MAV_PARAM_TYPE {param_type})")
    if encoding is ParamEncoding.C_CAST:
        return float(value)
    if param_type not in _INT_FORMATS:
        raise ParamEncodingError(f"{name}: MAV_PARAM_TYPE {param_type} does not fit PARAM_SET bytewise")
    try:
        raw = struct.pack(_INT_FORMATS[param_type], int(value)).ljust(4, b"\0")
    except struct.error as exc:
        raise ParamEncodingError(f"{name}: {value!r} out of range for MAV_PARAM_TYPE {param_type}") from exc
    return float(struct.unpack("<f", raw)[0])
