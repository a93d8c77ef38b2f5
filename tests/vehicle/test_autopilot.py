"""Per-firmware conventions."""

from __future__ import annotations

import pytest

from companion.vehicle.autopilot import ArduPilotAutopilot, Px4Autopilot, autopilot_for
from companion.vehicle.errors import VehicleLinkError


def test_detection_refuses_other_autopilots() -> None:
    assert isinstance(autopilot_for(12), Px4Autopilot)
    assert isinstance(autopilot_for(3), ArduPilotAutopilot)
    with pytest.raises(VehicleLinkError, match="not supported"):
        autopilot_for(0)


def test_px4_modes() -> None:
    px4 = Px4Autopilot()
    assert px4.mode_name(0x00060000, 0) == "OFFBOARD"
    assert px4.mode_name(0x03040000, 0) == "AUTO_LOITER"
    assert px4.mode_name(0x06040000, 0) == "AUTO_LAND"
    assert px4.set_mode_params("OFFBOARD", armed=True) == (129.0, 6.0, 0.0)
    assert px4.set_mode_params("AUTO_RTL", armed=False) == (1.0, 4.0, 5.0)
    with pytest.raises(ValueError):
        px4.set_mode_params("GUIDED", armed=False)


def test_ardupilot_modes() -> None:
    ap = ArduPilotAutopilot()
    assert ap.mode_name(4, 0) == "GUIDED" and ap.mode_name(99, 0) == "MODE_99"
    assert ap.set_mode_params("GUIDED", armed=True) == (1.0, 4.0)
    assert ap.set_mode_params("LOITER", armed=False) == (1.0, 5.0)
