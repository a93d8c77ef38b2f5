"""The harness's vehicle model: parametrised by flavour, parameters, instances and speed; a start-up
failure shows the model's own error, not just its exit status."""

from __future__ import annotations

import socket
from collections.abc import Callable

import pytest

from tests.harness import VehicleModel, start_vehicle_model


@pytest.mark.parametrize("vehicle_model", [{"autopilot": "ardupilot", "instances": 2, "speed": 2,
                                            "params": {"WPNAV_SPEED_UP": 300}}], indirect=True)
def test_the_fixture_starts_what_it_is_given(vehicle_model: VehicleModel) -> None:
    vm = vehicle_model
    assert vm.autopilot == "ardupilot" and "instances=2" in vm.ready_line
    assert len(vm.ports) == len(vm.local_ports) == 2 and not set(vm.ports) & set(vm.local_ports)
    params = [vm.args[i + 1] for i, a in enumerate(vm.args) if a == "--param"]
    assert "WPNAV_SPEED_UP=300" in params
    assert "FS_THR_ENABLE=0" in params  # an ArduPilot without a transmitter (docs/vehicle.md)
    with vm.control() as cc:
        assert cc.truth(1)["sysid"] == 2
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # vehicle 2 sends to its port
        s.bind(("127.0.0.1", vm.ports[1]))
        s.settimeout(5.0)
        data, addr = s.recvfrom(2048)
    assert data[0] == 0xFD and addr[1] == vm.local_ports[1]


def test_the_default_is_one_px4_vehicle(vehicle_model: VehicleModel,
                                        vehicle_models: Callable[..., VehicleModel]) -> None:
    other = vehicle_models(autopilot="px4")
    assert vehicle_model.autopilot == "px4" and len(vehicle_model.ports) == 1
    assert {vehicle_model.port, vehicle_model.control_port}.isdisjoint({other.port, other.control_port})


def test_a_start_up_failure_names_the_models_own_error() -> None:
    with pytest.raises(AssertionError, match=r"(?s)sitl_mock-px4 .*printed no 'READY' line.*--frob"):
        start_vehicle_model(extra=["--frob"])
