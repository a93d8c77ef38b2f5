"""Parameters read through the wire from the real vehicle-model process, and the start-up failsafe check
judging what was read (issue 18).

PX4 puts an integer parameter's bytes in PARAM_VALUE.param_value (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
PX4/PX4-Autopilot src/modules/mavlink/mavlink_parameters.cpp); ArduPilot casts it to float. The check must see
the values the autopilot holds, so these tests set the vehicle model and let the link read and decode them:
none of them feeds the check a decoded float.
"""

from __future__ import annotations

import re
import struct

import pytest

from companion.vehicle import FailsafeConfigError, ParamEncoding
from tests.harness import open_link, start_vehicle_model

#: an int32 whose bytes, read as a float, are 5.0: a decoder that took the float as it came (or guessed the
#: encoding from the float's size) would read Hold (5) and accept it; the value PX4 holds is no action at all
HOLD_AS_FLOAT_BITS = struct.unpack("<i", struct.pack("<f", 5.0))[0]


def _names_value(message: str, name: str, value: int) -> bool:
    """``NAME = VALUE`` in the message, the value written as an integer."""
    return re.search(rf"\b{name} = {value}(?![\d.])", message) is not None


@pytest.mark.timeout(60)
def test_px4_integer_parameters_are_read_as_the_vehicle_holds_them() -> None:
    """Bytewise int32s decode to the integers themselves, floats stay floats."""
    extra = dict(COM_OBL_RC_ACT=5, GF_ACTION=3, COM_DL_LOSS_T=HOLD_AS_FLOAT_BITS, COM_OF_LOSS_T=0.75)
    with start_vehicle_model("px4", params=extra) as sitl, open_link(sitl) as link:
        got = link.read_params(["COM_OBL_RC_ACT", "GF_ACTION", "COM_DL_LOSS_T", "COM_OF_LOSS_T", "NO_SUCH_P"])
    assert got["COM_OBL_RC_ACT"] == 5
    assert got["GF_ACTION"] == 3
    assert got["COM_DL_LOSS_T"] == HOLD_AS_FLOAT_BITS
    assert got["COM_OF_LOSS_T"] == pytest.approx(0.75)
    assert got["NO_SUCH_P"] is None


@pytest.mark.timeout(60)
def test_ardupilot_integer_parameters_are_read_as_the_vehicle_holds_them() -> None:
    """ArduPilot casts integers to float: INT8, INT16 and INT32 all read back as the integers."""
    extra = dict(FS_GCS_ENABLE=5, FENCE_ENABLE=1, FENCE_ACTION=4, LAND_SPEED=75, RTL_ALT=2500)
    with start_vehicle_model("ardupilot", params=extra) as sitl, open_link(sitl) as link:
        got = link.read_params(["FS_GCS_ENABLE", "FENCE_ENABLE", "FENCE_ACTION", "LAND_SPEED", "RTL_ALT"])
    assert got == {"FS_GCS_ENABLE": 5, "FENCE_ENABLE": 1, "FENCE_ACTION": 4, "LAND_SPEED": 75, "RTL_ALT": 2500}


@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("COM_OBL_RC_ACT", 6),  # Terminate: motors off when the companion dies
        ("COM_OBL_RC_ACT", 7),  # Disarm
        ("GF_ACTION", 4),  # Terminate on a geofence breach
        ("COM_OBL_RC_ACT", HOLD_AS_FLOAT_BITS),  # no known action; its bytes read as a float say Hold
    ],
    ids=["obl-terminate", "obl-disarm", "gf-terminate", "obl-unknown-bits-of-hold"],
)
def test_px4_dangerous_failsafe_values_are_refused_by_name_and_value(name: str, value: int) -> None:
    safe = {"COM_OBL_RC_ACT": 5, "GF_ACTION": 3, "GF_MAX_HOR_DIST": 500}
    safe[name] = value
    with start_vehicle_model("px4", params=safe) as sitl, open_link(sitl) as link, \
            pytest.raises(FailsafeConfigError) as err:
        link.check_failsafe()
    assert _names_value(str(err.value), name, value), str(err.value)


@pytest.mark.timeout(60)
def test_px4_refusal_lists_every_refused_parameter() -> None:
    with start_vehicle_model("px4", params=dict(COM_OBL_RC_ACT=7, GF_ACTION=4, GF_MAX_HOR_DIST=500)) as sitl, \
            open_link(sitl) as link, pytest.raises(FailsafeConfigError) as err:
        link.check_failsafe()
    message = str(err.value)
    assert _names_value(message, "COM_OBL_RC_ACT", 7), message
    assert _names_value(message, "GF_ACTION", 4), message


@pytest.mark.timeout(60)
def test_px4_safe_configuration_is_accepted_with_the_values_read() -> None:
    """Hold on offboard loss and Return on a fence breach: nothing refused, nothing warned about them."""
    with start_vehicle_model("px4", params=dict(COM_OBL_RC_ACT=5, GF_ACTION=3, GF_MAX_HOR_DIST=500)) as sitl, \
            open_link(sitl) as link:
        report = link.check_failsafe()
    assert not report.refused
    found = {f.param: f for f in report.findings}
    assert found["COM_OBL_RC_ACT"].level == "ok" and found["COM_OBL_RC_ACT"].value == 5
    assert found["GF_ACTION"].level == "ok" and found["GF_ACTION"].value == 3


@pytest.mark.timeout(60)
@pytest.mark.parametrize(("autopilot", "encoding", "decided_by"), [
    ("px4", ParamEncoding.BYTEWISE, "AUTOPILOT_VERSION capabilities"),  # PX4 declares bit 16 (v1.13 on)
    ("ardupilot", ParamEncoding.C_CAST, "HEARTBEAT.autopilot"),  # ArduPilot declares neither encoding
])
def test_encoding_is_what_the_autopilot_declares_else_its_heartbeat(autopilot: str, encoding: ParamEncoding,
                                                                   decided_by: str) -> None:
    with start_vehicle_model(autopilot) as sitl, open_link(sitl) as link:
        assert link.param_encoding() is encoding
    assert decided_by in link.param_encoding_source, link.param_encoding_source


@pytest.mark.timeout(60)
def test_px4_applies_a_param_set_only_with_the_parameters_own_type() -> None:
    """PX4 (mavlink_parameters.cpp, handle_message) ignores a PARAM_SET whose type is not the parameter's:
    no PARAM_VALUE comes back and the value stays; with the right type and bytewise value it is set."""
    from companion.vehicle.params import INT32, REAL32, encode_param_value

    with start_vehicle_model("px4") as sitl, open_link(sitl) as link:
        def param_set(value: float, param_type: int) -> object:
            # the waiter first: the answer may be read before a wait that starts after the send
            waiter = link.waiters.register(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OBL_RC_ACT")
            try:
                link.send("param_set_send", 1, 1, b"COM_OBL_RC_ACT", value, param_type)
                return waiter.message if waiter.event.wait(1.0) else None
            finally:
                link.waiters.unregister(waiter)

        assert param_set(5.0, REAL32) is None  # a float for an int32: dropped
        assert link.read_params(["COM_OBL_RC_ACT"])["COM_OBL_RC_ACT"] == 0
        assert param_set(encode_param_value("COM_OBL_RC_ACT", 5, INT32, ParamEncoding.BYTEWISE), INT32) is not None
        assert link.read_params(["COM_OBL_RC_ACT"])["COM_OBL_RC_ACT"] == 5
