"""``VehicleLink.request_message`` against a scripted vehicle (no sockets): a reply lost after its ACK is asked
for again and counted; a refusal raises at once; a component that never answers costs the command's tries,
not the whole timeout (issue 21 item 2)."""

from __future__ import annotations

import time
from collections.abc import Sequence

import pytest
from pymavlink.dialects.v20 import ardupilotmega

from companion.vehicle import CommandError, GeodeticOrigin, LinkConfig, VehicleLink
from companion.vehicle.link import MAV_CMD_REQUEST_MESSAGE
from tests.vehicle.fakes import FakeMsg

RETRY_S = 0.05
ACCEPTED, DENIED = 0, 2


class ScriptedVehicle:
    """Answers REQUEST_MESSAGE at once on the caller's thread: an ACK (unless ``ack`` is None), then the
    message, except for the first ``drop_replies`` requests; ``present=False``: nothing at all."""

    def __init__(self, link: VehicleLink, ack: int | None = ACCEPTED, drop_replies: int = 0,
                 present: bool = True) -> None:
        self.link, self.ack, self.drop_replies, self.present = link, ack, drop_replies, present
        self.requests = 0

    def __call__(self, system: int, component: int, command: int, confirmation: int, p: Sequence[float]) -> None:
        assert command == MAV_CMD_REQUEST_MESSAGE and int(p[0]) == 148
        self.requests += 1
        if not self.present:
            return
        if self.ack is not None:
            self.link.waiters.dispatch(FakeMsg("COMMAND_ACK", 1, component, command=command, result=self.ack))
        if self.ack in (None, ACCEPTED):
            if self.drop_replies > 0:
                self.drop_replies -= 1
                self.link.waiters.dispatch(FakeMsg("HEARTBEAT", 1, component))  # alive, the reply lost
            else:
                self.link.waiters.dispatch(FakeMsg("AUTOPILOT_VERSION", 1, component, capabilities=0xECFF))


def link_with(**vehicle: object) -> tuple[VehicleLink, ScriptedVehicle]:
    link = VehicleLink(LinkConfig("udpin://127.0.0.1:1", GeodeticOrigin(0.0, 0.0), command_retry_s=RETRY_S))
    link.target_system = 1
    link._mavlink = ardupilotmega
    fake = ScriptedVehicle(link, **vehicle)  # type: ignore[arg-type]
    link.commands._send = fake
    return link, fake


def test_a_reply_lost_after_its_ack_is_asked_for_again_and_counted() -> None:
    link, fake = link_with(drop_replies=2)
    msg = link.request_message("AUTOPILOT_VERSION", timeout_s=2.0)
    assert msg.capabilities == 0xECFF
    assert fake.requests == 3
    assert link.message_request_resends == 2
    assert link.commands.resends == 2  # LinkHealth.command_resends


def test_an_answer_whose_acks_were_all_lost_still_counts() -> None:
    link, fake = link_with(ack=None)
    assert link.request_message("AUTOPILOT_VERSION", timeout_s=2.0).capabilities == 0xECFF
    assert fake.requests == link.commands.tries  # the command layer's resends: no request of ours
    assert link.message_request_resends == 0


def test_a_refusal_raises_at_once() -> None:
    link, fake = link_with(ack=DENIED)
    with pytest.raises(CommandError) as err:
        link.request_message("AUTOPILOT_VERSION", timeout_s=2.0)
    assert err.value.result == DENIED and fake.requests == 1


def test_a_component_that_never_answers_costs_the_commands_tries_only() -> None:
    link, fake = link_with(present=False)
    t0 = time.monotonic()
    with pytest.raises(CommandError) as err:
        link.request_message("AUTOPILOT_VERSION", 100, timeout_s=5.0)
    assert err.value.timed_out
    assert fake.requests == link.commands.tries  # one request, resent by the command layer
    assert time.monotonic() - t0 < 1.0


def test_a_message_that_never_comes_is_asked_for_until_the_timeout() -> None:
    link, fake = link_with(drop_replies=1000)
    t0 = time.monotonic()
    with pytest.raises(CommandError, match=r"AUTOPILOT_VERSION from component 1 not received after \d+ request"):
        link.request_message("AUTOPILOT_VERSION", timeout_s=0.5)
    elapsed = time.monotonic() - t0
    assert 0.5 <= elapsed < 0.5 + 3 * RETRY_S
    assert fake.requests >= 0.5 / RETRY_S - 2 and link.message_request_resends == fake.requests - 1
