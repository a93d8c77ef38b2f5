"""The autopilot parameter store (``sitl_mock.params``): encodings."""

from __future__ import annotations

import struct

import pytest

from sitl_mock.params import ParamStore


def test_param_encoding() -> None:
    px4 = ParamStore("px4", 3, {"COM_OBL_RC_ACT": 4})
    wire = px4.encode("COM_OBL_RC_ACT")
    assert struct.unpack("<i", struct.pack("<f", wire))[0] == 4  # bytewise
    assert px4.decode("COM_OBL_RC_ACT", wire, 6) == 4
    assert px4.values["MAV_SYS_ID"] == 3
    ap = ParamStore("ardupilot", 1, {})
    assert ap.encode("FS_GCS_ENABLE") == 0.0 and ap.encode("GUID_TIMEOUT") == 3.0  # C cast
    with pytest.raises(KeyError):
        ParamStore("px4", 1, {"NOT_A_PARAM": 1})
