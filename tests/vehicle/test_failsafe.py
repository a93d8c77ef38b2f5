"""Start-up failsafe checks."""

from __future__ import annotations

import pytest

from companion.vehicle.errors import FailsafeConfigError
from companion.vehicle.failsafe import check_ardupilot, check_px4

PX4_DEFAULTS = {
    "COM_OF_LOSS_T": 1.0,
    "COM_OBL_RC_ACT": 5.0,
    "GF_ACTION": 2.0,
    "GF_MAX_HOR_DIST": 500.0,
    "GF_MAX_VER_DIST": 120.0,
}
AP_DEFAULTS = {
    "GUID_TIMEOUT": 3.0,
    "FS_GCS_ENABLE": 1.0,
    "FS_GCS_TIMEOUT": 5.0,
    "FENCE_ENABLE": 1.0,
    "FENCE_ACTION": 1.0,
}


def test_px4_good_configuration_passes() -> None:
    r = check_px4(PX4_DEFAULTS)
    assert not r.refused and not r.warnings
    r.enforce()
    assert "Hold" in r.summary()


def test_px4_long_offboard_timeout_refused_unless_overridden() -> None:
    r = check_px4({**PX4_DEFAULTS, "COM_OF_LOSS_T": 60.0})
    assert [f.param for f in r.refused] == ["COM_OF_LOSS_T"]
    with pytest.raises(FailsafeConfigError, match="COM_OF_LOSS_T"):
        r.enforce()
    r.enforce(override=True)


def test_px4_position_mode_fallback_is_a_warning_and_missing_param_refused() -> None:
    r = check_px4({**PX4_DEFAULTS, "COM_OBL_RC_ACT": 0.0})
    assert [f.param for f in r.warnings] == ["COM_OBL_RC_ACT"] and not r.refused
    r = check_px4({**PX4_DEFAULTS, "COM_OBL_RC_ACT": None})
    assert [f.param for f in r.refused] == ["COM_OBL_RC_ACT"]
    r = check_px4({**PX4_DEFAULTS, "GF_ACTION": 0.0})
    assert [f.param for f in r.warnings] == ["GF_ACTION"]


def test_ardupilot_checks() -> None:
    assert not check_ardupilot(AP_DEFAULTS).refused
    r = check_ardupilot({**AP_DEFAULTS, "GUID_TIMEOUT": 30.0})
    assert [f.param for f in r.refused] == ["GUID_TIMEOUT"]
    r = check_ardupilot({**AP_DEFAULTS, "FS_GCS_ENABLE": 0.0, "FENCE_ENABLE": 0.0})
    assert {f.param for f in r.warnings} == {"FS_GCS_ENABLE", "FENCE_ENABLE"} and not r.refused
    assert check_ardupilot({}).refused
