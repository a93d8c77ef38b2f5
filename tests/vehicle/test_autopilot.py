"""Per-firmware conventions."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import pytest

from companion.vehicle.autopilot import OFFBOARD_RETRIES, ArduPilotAutopilot, Px4Autopilot, autopilot_for
from companion.vehicle.errors import CommandError, VehicleLinkError
from companion.vehicle.setpoints import SetpointStreamer
from companion.vehicle.state import VehicleState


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


class _ModeLink:
    """A link whose vehicle answers DO_SET_MODE with ``answers`` in turn (MAV_RESULT), then ACCEPTED."""

    def __init__(self, answers: list[int]) -> None:
        self.streamer = SetpointStreamer(lambda fields: None, 20.0)
        self.answers = answers
        self.mode = "AUTO_LOITER"
        self.tries = 0

    def command(self, command: int, params: Sequence[float] = (), target_component: int = 1) -> Any:
        self.tries += 1
        result = self.answers.pop(0) if self.answers else 0
        if result:
            raise CommandError(command, result)
        self.mode = "OFFBOARD"

    def state(self) -> VehicleState:
        return VehicleState(time_s=time.monotonic(), mode=self.mode, armed=True)

    def wait_state(self, predicate: Callable[[VehicleState], bool], timeout_s: float) -> VehicleState | None:
        st = self.state()
        return st if predicate(st) else None

    def expect_mode_change(self) -> None:
        pass


def test_px4_asks_again_for_offboard_when_it_is_temporarily_rejected(monkeypatch: pytest.MonkeyPatch) -> None:
    """A starved companion's stream can be stale for the moment PX4 judges the switch (TEMPORARILY_REJECTED):
    the switch is asked again after another pre-stream, a bounded number of times; any other refusal, or
    the last one, fails the take-over and stops the stream."""
    monkeypatch.setattr(Px4Autopilot, "pre_stream_s", 0.01)
    px4 = Px4Autopilot()
    link = _ModeLink([1, 1])
    try:
        px4.take_control(link)
        assert link.mode == "OFFBOARD" and link.tries == 3 and link.streamer.running
    finally:
        link.streamer.stop()
    for answers in ([1] * (OFFBOARD_RETRIES + 1), [2]):
        link = _ModeLink(list(answers))
        with pytest.raises(CommandError):
            px4.take_control(link)
        assert link.tries == len(answers) and not link.streamer.running and link.mode != "OFFBOARD"
