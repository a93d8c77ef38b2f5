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
    "NAV_RCL_ACT": 2.0,
    "COM_RC_IN_MODE": 3.0,
    "COM_RCL_EXCEPT": 0.0,
    "NAV_DLL_ACT": 0.0,
    "COM_DL_LOSS_T": 10.0,
    "COM_FAIL_ACT_T": 5.0,
}
AP_DEFAULTS = {
    "GUID_TIMEOUT": 3.0,
    "FS_GCS_ENABLE": 1.0,
    "FS_GCS_TIMEOUT": 5.0,
    "FENCE_ENABLE": 1.0,
    "FENCE_ACTION": 1.0,
    "FS_THR_ENABLE": 0.0,
    "FS_OPTIONS": 16.0,
    "SYSID_MYGCS": 255.0,
    "BATT_FS_LOW_ACT": 2.0,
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


# ---- issue 21 item 1: RC and data-link failsafes (the refuse/warn table of docs/safety.md) -----------------
@pytest.mark.parametrize("value", [5, 6])
def test_px4_rc_loss_that_stops_the_motors_is_refused_unless_rc_loss_cannot_fire(value: int) -> None:
    r = check_px4({**PX4_DEFAULTS, "NAV_RCL_ACT": value})
    assert [(f.param, f.value) for f in r.refused] == [("NAV_RCL_ACT", value)]
    assert "without a transmitter at arming" in r.refused[0].text
    assert not check_px4({**PX4_DEFAULTS, "NAV_RCL_ACT": value, "COM_RC_IN_MODE": 4}).refused
    assert not check_px4({**PX4_DEFAULTS, "NAV_RCL_ACT": value, "COM_RCL_EXCEPT": 4}).refused


def test_px4_data_link_failsafe_needs_a_ground_station_and_motors_off_is_refused() -> None:
    for value in (1, 2, 3):
        r = check_px4({**PX4_DEFAULTS, "NAV_DLL_ACT": value})
        [f] = r.warnings
        assert f.param == "NAV_DLL_ACT" and "refuses to arm" in f.text and "companion's does not count" in f.text
        assert ("Hold of COM_FAIL_ACT_T = 5 s" in f.text) is (value in (2, 3))
    for value in (5, 6):
        assert [f.param for f in check_px4({**PX4_DEFAULTS, "NAV_DLL_ACT": value}).refused] == ["NAV_DLL_ACT"]
    # v1.16's COM_DLL_EXCEPT bit 2 keeps OFFBOARD on data-link loss
    assert not check_px4({**PX4_DEFAULTS, "NAV_DLL_ACT": 2, "COM_DLL_EXCEPT": 4}).warnings


def test_px4_failsafe_delay_is_reported_and_offboard_loss_is_not_delayed() -> None:
    [f] = [f for f in check_px4(PX4_DEFAULTS).findings if f.param == "COM_FAIL_ACT_T"]
    assert f.level == "ok" and "offboard loss is not delayed" in f.text and "COM_OF_LOSS_T" in f.text


def test_ardupilot_without_gcs_failsafe_and_transmitter_warns_naming_the_battery_failsafe() -> None:
    r = check_ardupilot({**AP_DEFAULTS, "FS_GCS_ENABLE": 0, "BATT_FS_LOW_ACT": 0})
    [gcs] = [f for f in r.warnings if f.param == "FS_GCS_ENABLE"]
    assert "BATT_FS_LOW_ACT = 0 (a warning only)" in gcs.text
    assert [f.param for f in r.warnings] == ["FS_GCS_ENABLE", "BATT_FS_LOW_ACT"] and not r.refused
    assert [f.param for f in check_ardupilot({**AP_DEFAULTS, "BATT_FS_LOW_ACT": 5}).refused] == ["BATT_FS_LOW_ACT"]


def test_ardupilot_gcs_failsafe_counts_only_sysid_mygcs() -> None:
    [f] = [f for f in check_ardupilot(AP_DEFAULTS).findings if f.param == "FS_GCS_ENABLE"]
    assert f.level == "ok" and "SYSID_MYGCS = 255" in f.text and "not the companion's" in f.text


def test_ardupilot_throttle_failsafe_needs_a_transmitter() -> None:
    r = check_ardupilot({**AP_DEFAULTS, "FS_THR_ENABLE": 1})
    [f] = r.warnings
    assert f.param == "FS_THR_ENABLE" and "RC not found" in f.text and "ends GUIDED: RTL" in f.text
    [f] = check_ardupilot({**AP_DEFAULTS, "FS_THR_ENABLE": 1, "FS_OPTIONS": 16 | 4}).warnings
    assert "continues in GUIDED" in f.text
    assert not check_ardupilot(AP_DEFAULTS).warnings
