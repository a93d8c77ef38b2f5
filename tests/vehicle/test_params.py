"""PARAM_VALUE / PARAM_SET encodings (``companion.vehicle.params``), and how the link chooses one.

The encoder and decoder are checked against the vehicle model's own (``sitl_mock.params.ParamStore``), which
is written to PX4's ``mavlink_parameters.cpp`` (a memcpy of the int32) and ArduPilot's float cast; the wire
itself is tested in ``test_param_wire.py``.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.vehicle import GeodeticOrigin, LinkConfig, Px4Autopilot, VehicleLink
from companion.vehicle.autopilot import ArduPilotAutopilot
from companion.vehicle.errors import CommandError, VehicleLinkError
from companion.vehicle.params import (
    INT8,
    INT16,
    INT32,
    INT64,
    REAL32,
    UINT8,
    UINT16,
    UINT32,
    ParamEncoding,
    ParamEncodingError,
    decode_param_value,
    encode_param_value,
    encoding_for_autopilot,
    encoding_from_capabilities,
)
from sitl_mock.params import ParamStore

BYTEWISE, C_CAST = ParamEncoding.BYTEWISE, ParamEncoding.C_CAST
RANGES = {UINT8: (0, 255), INT8: (-128, 127), UINT16: (0, 65535), INT16: (-32768, 32767),
          UINT32: (0, 2**32 - 1), INT32: (-(2**31), 2**31 - 1)}


def _signalling_nan_bits(value: int, param_type: int) -> bool:
    """Bit patterns a Python float cannot carry unchanged (docs in companion.vehicle.params)."""
    bits = value & 0xFFFFFFFF if param_type in (INT32, UINT32) else 0
    return (bits & 0x7F800000) == 0x7F800000 and (bits & 0x007FFFFF) != 0 and not bits & 0x00400000


def test_px4_int32_bytes_sit_in_the_float() -> None:
    seven = struct.unpack("<f", struct.pack("<i", 7))[0]
    assert seven < 1e-40  # what the old link took for "0: Position mode"
    assert decode_param_value("COM_OBL_RC_ACT", seven, INT32, BYTEWISE) == 7
    five_bits = struct.unpack("<i", struct.pack("<f", 5.0))[0]
    assert decode_param_value("X", 5.0, INT32, BYTEWISE) == five_bits  # never judged by the float's size
    assert decode_param_value("X", 5.0, INT32, C_CAST) == 5
    minus_one = struct.unpack("<f", struct.pack("<i", -1))[0]
    assert math.isnan(minus_one) and decode_param_value("X", minus_one, INT32, BYTEWISE) == -1


def test_floats_are_floats_in_either_encoding() -> None:
    for enc in ParamEncoding:
        v = decode_param_value("COM_OF_LOSS_T", 0.75, REAL32, enc)
        assert isinstance(v, float) and v == 0.75
        assert encode_param_value("COM_OF_LOSS_T", 0.75, REAL32, enc) == 0.75


def test_integers_decode_as_int() -> None:
    assert type(decode_param_value("X", 3.0, INT8, C_CAST)) is int
    assert type(decode_param_value("X", struct.unpack("<f", struct.pack("<i", 3))[0], INT32, BYTEWISE)) is int


@given(st.sampled_from(sorted(RANGES)).flatmap(lambda t: st.tuples(st.just(t), st.integers(*RANGES[t]))))
def test_encode_then_decode_gives_the_value_back(case: tuple[int, int]) -> None:
    param_type, value = case
    if _signalling_nan_bits(value, param_type):
        return
    for enc in ParamEncoding:
        if enc is C_CAST and abs(value) > 2**24:
            continue  # a float32 holds integers exactly only up to 2^24: why PX4 sends bytes
        wire = struct.unpack("<f", struct.pack("<f", encode_param_value("X", value, param_type, enc)))[0]
        assert decode_param_value("X", wire, param_type, enc) == value


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_agrees_with_the_vehicle_models_encoding(autopilot: str) -> None:
    store = ParamStore(autopilot, 1, {})
    enc = BYTEWISE if autopilot == "px4" else C_CAST
    for name in store.names:
        t = store.types[name]
        value = store.values[name]
        assert decode_param_value(name, store.encode(name), t, enc) == value, name
        assert store.decode(name, encode_param_value(name, value, t, enc), t) == value, name


def test_values_the_field_cannot_carry_are_refused_by_name() -> None:
    with pytest.raises(ParamEncodingError, match="BIG_P"):
        decode_param_value("BIG_P", 1.0, INT64, BYTEWISE)
    with pytest.raises(ParamEncodingError, match=r"COM_OBL_RC_ACT.*not an integer"):
        encode_param_value("COM_OBL_RC_ACT", 5.5, INT32, BYTEWISE)
    with pytest.raises(ParamEncodingError, match="out of range"):
        encode_param_value("FS_GCS_ENABLE", 300, INT8, BYTEWISE)
    with pytest.raises(ParamEncodingError, match="FENCE_ACTION"):
        decode_param_value("FENCE_ACTION", math.nan, INT8, C_CAST)


def test_encoding_from_capabilities_and_heartbeat() -> None:
    assert encoding_from_capabilities(16 | 8192) is BYTEWISE
    assert encoding_from_capabilities(131072 | 8192) is C_CAST
    assert encoding_from_capabilities(8192) is None  # declares neither
    assert encoding_from_capabilities(16 | 131072) is None  # declares both
    assert encoding_for_autopilot(12) is BYTEWISE and encoding_for_autopilot(3) is C_CAST
    assert encoding_for_autopilot(8) is None


class _Version:
    def __init__(self, capabilities: int) -> None:
        self.capabilities = capabilities


class _Link(VehicleLink):
    """A link with no socket: AUTOPILOT_VERSION comes from ``version`` (None: never)."""

    def __init__(self, autopilot: Any, version: _Version | None) -> None:
        super().__init__(LinkConfig("udpin://127.0.0.1:1", GeodeticOrigin(0.0, 0.0)))
        self.autopilot = autopilot
        self.version = version
        self.requests = 0

    def request_message(self, name: str, target_component: int | None = None, timeout_s: float = 2.0) -> Any:
        assert name == "AUTOPILOT_VERSION"
        self.requests += 1
        if self.version is None:
            raise CommandError(512, None)
        return self.version


def test_link_takes_the_encoding_from_autopilot_version_before_the_heartbeat() -> None:
    # a PX4 heartbeat but a C-cast declaration: what the autopilot declares wins
    link = _Link(Px4Autopilot(), _Version(131072))
    assert link.param_encoding() is C_CAST
    assert link.param_encoding() is C_CAST and link.requests == 1  # asked once


@pytest.mark.parametrize(("autopilot", "expected"), [(Px4Autopilot(), BYTEWISE), (ArduPilotAutopilot(), C_CAST)])
def test_link_falls_back_to_heartbeat_autopilot(autopilot: Any, expected: ParamEncoding) -> None:
    assert _Link(autopilot, None).param_encoding() is expected  # AUTOPILOT_VERSION never came
    assert _Link(autopilot, _Version(8192)).param_encoding() is expected  # it declared neither


def test_link_without_any_encoding_refuses() -> None:
    class Unknown(Px4Autopilot):
        mav_autopilot = 8
        name = "?"

    with pytest.raises(VehicleLinkError, match="no known parameter encoding"):
        _Link(Unknown(), None).param_encoding()
