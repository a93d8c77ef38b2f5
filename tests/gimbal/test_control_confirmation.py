"""``GimbalManagerClient.take_control`` against a scripted link: control is confirmed by a GIMBAL_MANAGER_STATUS
naming us, asked for until one does; a manager that will not send it on request leaves it to the stream; a
configure whose ACKs were lost is judged by the status (issue 21 item 2)."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Sequence
from types import SimpleNamespace
from typing import Any

import pytest

from gimbal.errors import GimbalError, LinkCommandError
from gimbal.manager import MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, GimbalManagerClient
from gimbal.mapping import GimbalLimits
from tests.vehicle.fakes import FakeMsg

ME = (1, 191)


def status(primary: tuple[int, int]) -> FakeMsg:
    return FakeMsg("GIMBAL_MANAGER_STATUS", 1, 1, primary_control_sysid=primary[0],
                   primary_control_compid=primary[1])


class ScriptedManager:
    """A GimbalLink whose manager answers each request for GIMBAL_MANAGER_STATUS from ``replies`` (a status's
    primary, or an exception to raise), the last one for ever."""

    def __init__(self, replies: Sequence[tuple[int, int] | Exception], configure_error: Exception | None = None):
        self.mav = SimpleNamespace(srcSystem=ME[0], srcComponent=ME[1])
        self.target_system: int | None = 1
        self.replies = list(replies)
        self.configure_error = configure_error
        self.requests = 0
        self.callbacks: list[Callable[[Any], None]] = []

    def subscribe(self, types: Iterable[str] | None, callback: Callable[[Any], None]) -> Callable[[], None]:
        self.callbacks.append(callback)
        return lambda: None

    def request_message(self, name: str, target_component: int | None = None, timeout_s: float = 5.0) -> Any:
        assert name == "GIMBAL_MANAGER_STATUS"
        reply = self.replies[min(self.requests, len(self.replies) - 1)]
        self.requests += 1
        if isinstance(reply, Exception):
            raise reply
        return status(reply)

    def command(self, command: int, params: Sequence[float] = (), target_component: int | None = None,
                tries: int | None = None) -> Any:
        if command == MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE and self.configure_error is not None:
            raise self.configure_error
        return None

    def send(self, method: str, *args: Any) -> None:
        pass

    def state(self) -> Any:
        return SimpleNamespace(heading_rad=0.0)


def client(link: ScriptedManager) -> GimbalManagerClient:
    g = GimbalManagerClient(link, rate_hz=None)
    g.limits = GimbalLimits()  # as if discovered
    return g


def test_a_stale_status_is_asked_for_again_until_it_names_us() -> None:
    link = ScriptedManager([(0, 0), (255, 190), ME])
    g = client(link)
    g.take_control(timeout_s=3.0)
    assert g.in_control and link.requests == 3


def test_a_lost_reply_is_asked_for_again() -> None:
    link = ScriptedManager([LinkCommandError(512, None, "not received"), ME])
    g = client(link)
    g.take_control(timeout_s=3.0)
    assert g.in_control and link.requests == 2


def test_a_manager_that_will_not_send_it_on_request_leaves_it_to_its_stream() -> None:
    link = ScriptedManager([LinkCommandError(512, 3, "UNSUPPORTED")])
    g = client(link)
    timer = threading.Timer(0.3, lambda: [cb(status(ME)) for cb in link.callbacks])  # the stream's next status
    timer.start()
    try:
        g.take_control(timeout_s=3.0)
    finally:
        timer.cancel()
    assert g.in_control and link.requests == 1


def test_a_configure_whose_acks_were_lost_is_judged_by_the_status() -> None:
    link = ScriptedManager([ME], configure_error=LinkCommandError(MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, None, "no ACK"))
    g = client(link)
    g.take_control(timeout_s=3.0)
    assert g.in_control


def test_no_status_naming_us_within_the_timeout_is_an_error() -> None:
    link = ScriptedManager([(255, 190)])
    g = client(link)
    with pytest.raises(GimbalError, match=r"still reports primary \(255, 190\) 0.5 s after configure"):
        g.take_control(timeout_s=0.5)
    assert not g.in_control and link.requests > 1
    refused = ScriptedManager([ME], configure_error=LinkCommandError(MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, 2, "DENIED"))
    with pytest.raises(GimbalError, match="refused control"):
        client(refused).take_control()
