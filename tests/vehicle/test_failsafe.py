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


@pytest.mark.parametrize(("value", "what"), [(6, "Terminate"), (7, "Disarm")])
def test_px4_motors_off_on_offboard_loss_is_refused_naming_value(value: int, what: str) -> None:
    r = check_px4({**PX4_DEFAULTS, "COM_OBL_RC_ACT": value})
    assert [(f.param, f.value) for f in r.refused] == [("COM_OBL_RC_ACT", value)]
    with pytest.raises(FailsafeConfigError, match=rf"COM_OBL_RC_ACT = {value}: .*{what}"):
        r.enforce()


def test_px4_unknown_offboard_loss_action_is_refused_as_unknown() -> None:
    r = check_px4({**PX4_DEFAULTS, "COM_OBL_RC_ACT": 1084227584})
    [f] = r.refused
    assert f.value == 1084227584 and "not an offboard-loss action" in f.text
    assert "not readable" in check_px4({**PX4_DEFAULTS, "COM_OBL_RC_ACT": None}).refused[0].text


def test_px4_geofence_terminate_is_refused_other_actions_are_not() -> None:
    r = check_px4({**PX4_DEFAULTS, "GF_ACTION": 4})
    assert [(f.param, f.value) for f in r.refused] == [("GF_ACTION", 4)]
    assert "Terminate" in r.refused[0].text
    for ok in (2, 3, 5):
        assert not check_px4({**PX4_DEFAULTS, "GF_ACTION": ok}).refused
    assert not check_px4({**PX4_DEFAULTS, "GF_ACTION": 1}).refused  # a warning only: warned
    assert [f.param for f in check_px4({**PX4_DEFAULTS, "GF_ACTION": 1}).warnings] == ["GF_ACTION"]


def test_refusal_names_every_refused_parameter_and_override_must_name_each() -> None:
    r = check_px4({**PX4_DEFAULTS, "COM_OBL_RC_ACT": 7, "GF_ACTION": 4, "COM_OF_LOSS_T": 30.0})
    with pytest.raises(FailsafeConfigError) as err:
        r.enforce()
    assert [f.param for f in err.value.refused] == ["COM_OF_LOSS_T", "COM_OBL_RC_ACT", "GF_ACTION"]
    for part in ("COM_OF_LOSS_T = 30", "COM_OBL_RC_ACT = 7", "GF_ACTION = 4"):
        assert part in str(err.value) and part in err.value.reason
    # overriding one leaves the others refused
    with pytest.raises(FailsafeConfigError) as err:
        r.enforce(override=("GF_ACTION",))
    assert [f.param for f in err.value.refused] == ["COM_OF_LOSS_T", "COM_OBL_RC_ACT"]
    overridden = r.enforce(override=("GF_ACTION", "COM_OBL_RC_ACT", "COM_OF_LOSS_T"))
    assert [f.param for f in overridden] == ["COM_OF_LOSS_T", "COM_OBL_RC_ACT", "GF_ACTION"]


def test_values_are_shown_as_read() -> None:
    r = check_px4({**PX4_DEFAULTS, "COM_OF_LOSS_T": 1.5, "COM_OBL_RC_ACT": 5})
    text = r.summary()
    assert "COM_OF_LOSS_T = 1.5:" in text and "COM_OBL_RC_ACT = 5:" in text and "5.0" not in text


def test_non_finite_setpoint_loss_timeouts_are_refused() -> None:
    assert [f.param for f in check_px4({**PX4_DEFAULTS, "COM_OF_LOSS_T": float("nan")}).refused] == ["COM_OF_LOSS_T"]
    assert [f.param for f in check_px4({**PX4_DEFAULTS, "COM_OF_LOSS_T": float("inf")}).refused] == ["COM_OF_LOSS_T"]
    assert [f.param for f in check_ardupilot({**AP_DEFAULTS, "GUID_TIMEOUT": float("nan")}).refused] == [
        "GUID_TIMEOUT"
    ]


def test_ardupilot_unknown_actions_are_warned_not_ok() -> None:
    r = check_ardupilot({**AP_DEFAULTS, "FS_GCS_ENABLE": 99, "FENCE_ACTION": 99})
    assert {f.param for f in r.warnings} == {"FS_GCS_ENABLE", "FENCE_ACTION"} and not r.refused
