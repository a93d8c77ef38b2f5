"""COMMAND_LONG with ACK and MAVSDK-style retries, against a fake transport."""

from __future__ import annotations

import threading
from collections.abc import Sequence

import pytest

from companion.vehicle.commands import CommandSender, MessageWaiters
from companion.vehicle.errors import CommandError

from .fakes import FakeMsg


class FakeVehicle:
    """Answers the n-th send of a command with the given results (None: stay silent)."""

    def __init__(self, waiters: MessageWaiters, results: list[int | None], sysid: int = 1) -> None:
        self.waiters, self.results, self.sysid = waiters, results, sysid
        self.sends: list[tuple[int, int, int, int, list[float]]] = []

    def send(self, ts: int, tc: int, command: int, confirmation: int, p: Sequence[float]) -> None:
        self.sends.append((ts, tc, command, confirmation, list(p)))
        i = len(self.sends) - 1
        result = self.results[i] if i < len(self.results) else None
        if result is not None:
            ack = FakeMsg("COMMAND_ACK", self.sysid, 1, command=command, result=result)
            threading.Timer(0.01, self.waiters.dispatch, args=(ack,)).start()


def make(results: list[int | None], sysid: int = 1) -> tuple[CommandSender, FakeVehicle]:
    w = MessageWaiters()
    fake = FakeVehicle(w, results, sysid)
    return CommandSender(fake.send, w, tries=4, retry_s=0.05), fake


def test_accepted_first_time() -> None:
    sender, fake = make([0])
    ack = sender.send(1, 1, 400, (1,))
    assert ack.result == 0
    assert len(fake.sends) == 1
    assert fake.sends[0][4] == [1.0, 0, 0, 0, 0, 0, 0]


def test_resends_with_confirmation_counter_until_acked() -> None:
    sender, fake = make([None, None, 0])
    sender.send(1, 1, 176, (1, 6))
    assert [s[3] for s in fake.sends] == [0, 1, 2]


@pytest.mark.parametrize(("result", "name"), [(1, "TEMPORARILY_REJECTED"), (2, "DENIED"), (3, "UNSUPPORTED")])
def test_refusals_raise_with_result(result: int, name: str) -> None:
    sender, fake = make([result])
    with pytest.raises(CommandError) as err:
        sender.send(1, 1, 531, (3, 10))
    assert err.value.result == result and name in str(err.value)
    assert len(fake.sends) == 1  # a refusal is final: no resend


def test_timeout_after_four_tries() -> None:
    sender, fake = make([])
    with pytest.raises(CommandError) as err:
        sender.send(1, 1, 22)
    assert err.value.timed_out and len(fake.sends) == 4


def test_ack_from_another_system_is_ignored() -> None:
    sender, _fake = make([0, 0, 0, 0], sysid=7)
    with pytest.raises(CommandError):
        sender.send(1, 1, 400)


def test_in_progress_waits_for_final_result() -> None:
    w = MessageWaiters()
    sends: list[int] = []

    def send(ts: int, tc: int, command: int, confirmation: int, p: Sequence[float]) -> None:
        sends.append(confirmation)
        threading.Timer(0.01, w.dispatch, args=(FakeMsg("COMMAND_ACK", 1, 1, command=command, result=5),)).start()
        threading.Timer(0.2, w.dispatch, args=(FakeMsg("COMMAND_ACK", 1, 1, command=command, result=0),)).start()

    ack = CommandSender(send, w, tries=4, retry_s=0.05).send(1, 1, 22)
    assert ack.result == 0 and sends == [0]
