"""gimbal/ against its own link Protocol: its clients catch gimbal.errors' link errors, which the vehicle
link's errors subclass, so a refusal from either a bare GimbalLink or companion.vehicle is handled alike."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from types import SimpleNamespace
from typing import Any

import pytest

import companion.vehicle
from companion.vehicle import CommandError, VehicleLink, VehicleLinkError
from gimbal.camera import MAV_CMD_SET_CAMERA_ZOOM, ZOOM_TYPE_FOCAL_LENGTH, ZOOM_TYPE_RANGE, CameraClient
from gimbal.errors import CameraError, GimbalError, LinkCommandError, LinkError
from gimbal.link import GimbalLink
from gimbal.manager import GimbalManagerClient
from gimbal.mapping import GimbalLimits


def _vehicle_link_is_a_gimbal_link(link: VehicleLink) -> GimbalLink:
    return link  # checked by mypy: VehicleLink satisfies the Protocol


class RefusingLink:
    """A GimbalLink that refuses every command and request with ``make_error(command)``."""

    def __init__(self, make_error: Callable[[int, list[float]], Exception | None]) -> None:
        self.make_error = make_error
        self.mav = SimpleNamespace(srcSystem=255, srcComponent=190)
        self.target_system: int | None = 1
        self.commands: list[tuple[int, list[float]]] = []

    def subscribe(self, types: Iterable[str] | None, callback: Callable[[Any], None]) -> Callable[[], None]:
        return lambda: None

    def request_message(self, name: str, target_component: int | None = None, timeout_s: float = 2.0) -> Any:
        raise LinkCommandError(512, None, f"{name} not received")

    def command(
        self, command: int, params: Sequence[float] = (), target_component: int | None = None, tries: int | None = None
    ) -> Any:
        self.commands.append((command, list(params)))
        error = self.make_error(command, list(params))
        if error is not None:
            raise error
        return None

    def send(self, method: str, *args: Any) -> None:
        pass

    def state(self) -> Any:
        return SimpleNamespace(heading_rad=0.0)


def test_the_vehicle_links_errors_are_the_gimbals_link_errors() -> None:
    assert issubclass(VehicleLinkError, LinkError)
    assert issubclass(CommandError, LinkCommandError)
    err = CommandError(531, 3, "zoom", resent=True)
    assert (err.command, err.result, err.resent, str(err)) == (531, 3, True, "command 531: UNSUPPORTED: zoom")
    # companion.vehicle keeps exporting the gimbal's own classes
    assert companion.vehicle.GimbalError is GimbalError
    assert companion.vehicle.CameraError is CameraError


@pytest.mark.parametrize("refusal", [LinkCommandError, CommandError])
def test_gimbal_manager_turns_a_refusal_into_gimbal_error(refusal: type[LinkCommandError]) -> None:
    link = RefusingLink(lambda cmd, p: refusal(cmd, 2, "denied"))
    gimbal = GimbalManagerClient(link, rate_hz=None)
    with pytest.raises(GimbalError, match="no gimbal manager"):
        gimbal.discover()
    gimbal.limits = GimbalLimits()  # as if discovered: take_control goes straight to the command
    with pytest.raises(GimbalError, match="refused control"):
        gimbal.take_control()


@pytest.mark.parametrize("refusal", [LinkCommandError, CommandError])
def test_camera_falls_back_to_range_zoom_on_unsupported_from_any_link(refusal: type[LinkCommandError]) -> None:
    def refuse_focal(cmd: int, params: list[float]) -> Exception | None:
        return refusal(cmd, 3, "unsupported") if params[0] == ZOOM_TYPE_FOCAL_LENGTH else None

    link = RefusingLink(refuse_focal)
    cam = CameraClient(link, focal_range_mm=(4.0, 40.0))
    assert cam.set_focal(22.0)
    assert cam.use_range_zoom
    assert link.commands[-1] == (MAV_CMD_SET_CAMERA_ZOOM, [ZOOM_TYPE_RANGE, 50.0, 0])
    with pytest.raises(CameraError, match="no CAMERA_INFORMATION"):
        cam.discover()


@pytest.mark.parametrize("refusal", [LinkCommandError, CommandError])
def test_camera_error_when_the_zoom_fails_otherwise(refusal: type[LinkCommandError]) -> None:
    link = RefusingLink(lambda cmd, p: refusal(cmd, 4, "failed"))
    cam = CameraClient(link, focal_range_mm=(4.0, 40.0))
    with pytest.raises(CameraError, match="refused") as err:
        cam.set_focal(22.0)
    assert isinstance(err.value.__cause__, refusal)
    assert not cam.use_range_zoom


def test_a_link_error_that_is_no_command_error_is_not_taken_for_a_refusal() -> None:
    link = RefusingLink(lambda cmd, p: VehicleLinkError("link is not open"))
    cam = CameraClient(link, focal_range_mm=(4.0, 40.0))
    with pytest.raises(VehicleLinkError, match="not open"):
        cam.set_focal(22.0)
