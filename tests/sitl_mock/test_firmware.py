"""The vehicle's firmware release (``sitl_mock.firmware``): AUTOPILOT_VERSION and whether it can sign."""

from __future__ import annotations

import pytest

from sitl_mock.firmware import Firmware, parse_version


def test_defaults_are_releases_the_companion_targets() -> None:
    assert Firmware.of("px4").version == (1, 15, 0)
    assert Firmware.of("ardupilot").version == (4, 5, 7)
    assert Firmware.of("px4").name == "PX4 1.15.0"


def test_flight_sw_version_packs_major_minor_patch_and_official_type() -> None:
    assert Firmware.of("px4", "1.15.0").flight_sw_version == 0x010F00FF
    assert Firmware.of("ardupilot", "4.6.2").flight_sw_version == 0x040602FF


@pytest.mark.parametrize(("autopilot", "version", "signs"), [
    ("px4", "1.14.3", False), ("px4", "1.15.0", False), ("px4", "1.16.2", False),  # no signing code at all
    ("px4", "1.17.0", True), ("px4", "1.18.0", True),
    ("ardupilot", "4.5.7", True), ("ardupilot", "4.6.3", True),
])
def test_which_releases_hold_a_signing_key(autopilot: str, version: str, signs: bool) -> None:
    fw = Firmware.of(autopilot, version)
    key = bytes(range(32))
    assert fw.has_signing is signs
    assert fw.signing_key(key) == (key if signs else None)
    assert fw.signing_key(None) is None  # nothing provisioned: no signing on any release


def test_what_a_signing_vehicle_still_takes_unsigned() -> None:
    # RADIO_STATUS 109 on both; ArduPilot RADIO 166; PX4 ADSB_VEHICLE 246, COLLISION 247; never a command
    assert Firmware.of("ardupilot").accepts_unsigned(109) and Firmware.of("ardupilot").accepts_unsigned(166)
    assert Firmware.of("px4", "1.18.0").accepts_unsigned(246)
    for fw in (Firmware.of("ardupilot"), Firmware.of("px4", "1.18.0")):
        assert not fw.accepts_unsigned(76) and not fw.accepts_unsigned(0)  # COMMAND_LONG, HEARTBEAT


@pytest.mark.parametrize("text", ["1.15", "1.15.0.1", "one.two.three", "1.256.0", ""])
def test_bad_versions_are_refused_naming_them(text: str) -> None:
    with pytest.raises(ValueError, match="firmware version"):
        parse_version(text)
    assert parse_version("v1.16.0") == (1, 16, 0)
