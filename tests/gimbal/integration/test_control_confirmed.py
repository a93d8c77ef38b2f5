"""Taking the gimbal is confirmed by a GIMBAL_MANAGER_STATUS naming us primary (issue 21 item 2). PX4 streams
that status at 0.5 Hz on an Onboard link and does not push it on a configure; ArduPilot pushes it once, on a
change of control, and streams it in no group. So a lost status is not made good by the next one within
2 s: the client asks for it (MAV_CMD_REQUEST_MESSAGE) and waits long enough for a 2 s stream."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from gimbal.manager import GimbalManagerClient
from tests.harness import VehicleModel, open_link

pytestmark = pytest.mark.timeout(60)
GIMBAL_MANAGER_STATUS = 281


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_take_control_confirmed_when_statuses_are_lost(vehicle_models: Callable[..., VehicleModel],
                                                       autopilot: str) -> None:
    vm = vehicle_models(autopilot=autopilot)
    with open_link(vm) as link, vm.control() as cc:
        g = GimbalManagerClient(link, rate_hz=None)
        g.discover()
        # the next two statuses the vehicle sends are lost, whatever sends them (PX4's 0.5 Hz stream,
        # ArduPilot's push on the configure, a reply to a request)
        cc.set_fault(0, drop_sent_for=GIMBAL_MANAGER_STATUS, drop_sent_count=2)
        try:
            g.take_control()
            assert g.in_control
            me = (link.mav.srcSystem, link.mav.srcComponent)
            assert tuple(cc.truth(0)["gimbal_primary"]) == me
            assert cc.truth(0)["faults"]["drop_sent_for"] == {}  # both were lost
            # taken again while still primary (a restarted client): ArduPilot pushes nothing, since control
            # did not change, and PX4 never does
            again = GimbalManagerClient(link, rate_hz=None)
            again.limits = g.limits
            again.take_control()
            assert again.in_control
        finally:
            g.close()
