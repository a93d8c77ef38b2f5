"""Discovery (what the companion asks its vehicle at start-up: ``CompanionApp._open_vehicle``) when replies are
lost: every message it asks for with MAV_CMD_REQUEST_MESSAGE is asked for again until it comes (issue 21
item 2). Against the real vehicle model, both flavours: each reply lost once (the model's test fault
``drop_reply_for``: the ACK comes, the message does not), and 20 % loss each way."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from companion.node.app import CompanionApp
from companion.node.config import parse_config
from gimbal.camera import CameraClient
from gimbal.manager import GimbalManagerClient
from tests.harness import VehicleModel, open_link
from tests.node.helpers import good_config

pytestmark = pytest.mark.timeout(120)

#: what discovery asks for: AUTOPILOT_VERSION (the parameter encoding), GIMBAL_MANAGER_INFORMATION,
#: CAMERA_INFORMATION (from the camera, component 100), HOME_POSITION
DISCOVERY_IDS = {"AUTOPILOT_VERSION": 148, "GIMBAL_MANAGER_INFORMATION": 280, "CAMERA_INFORMATION": 259,
                 "HOME_POSITION": 242}


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_discovery_survives_each_reply_lost_once(vehicle_models: Callable[..., VehicleModel], autopilot: str) -> None:
    vm = vehicle_models(autopilot=autopilot)
    with vm.control() as cc:
        for mid in DISCOVERY_IDS.values():
            cc.set_fault(0, drop_reply_for=mid, drop_reply_count=1)
        app = CompanionApp(parse_config(good_config(vehicle={"connection": vm.connection()}), "drone.toml"))
        try:
            app._open_vehicle()
            link = app.link
            assert cc.truth(0)["faults"]["drop_reply_for"] == {}  # every one of them was asked for, and lost once
            assert link.param_encoding_source.startswith("AUTOPILOT_VERSION"), link.param_encoding_source
            assert app.gimbal is not None and app.gimbal.limits is not None  # not flown with a fixed camera
            assert app.camera_client is not None and app.camera_client.component == 100
            assert app.core is not None
            want = {"pan", "focal"} | ({"tilt"} if autopilot == "px4" else set())
            assert want <= app.core.drivable, app.core.drivable
            assert link.state().home_known
            # one request again per lost reply (HOME_POSITION's may be made good by its stream, which the
            # companion asks for just before)
            assert link.message_request_resends >= len(DISCOVERY_IDS) - 1
            assert link.health().command_resends >= link.message_request_resends  # counted in the link health
        finally:
            app._shutdown()


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_discovery_steps_under_20_percent_loss(vehicle_models: Callable[..., VehicleModel], autopilot: str) -> None:
    """Every discovery request, 20 times over, under 20 % loss each way: 80 requests. Today about one in twelve
    fails (its reply lost after the ACK), so all 80 pass by chance about once in 800 runs."""
    vm = vehicle_models(autopilot=autopilot, extra=["--loss", "20"])
    with open_link(vm) as link:
        failed: list[str] = []
        for _ in range(20):
            try:
                version = link.request_message("AUTOPILOT_VERSION")
                assert int(version.capabilities) != 0
                g, cam = GimbalManagerClient(link, rate_hz=None), CameraClient(link)
                try:
                    g.discover()
                    cam.discover()
                    assert cam.component == 100
                finally:
                    g.close()
                    cam.close()
                assert link.request_home()
            except Exception as exc:  # every failure is reported below
                failed.append(f"{type(exc).__name__}: {exc}")
        assert not failed, failed
