"""Acknowledged MAVLink commands: COMMAND_LONG with resend on timeout, like MAVSDK.

``CommandSender.send(target_system, target_component, command, params)`` sends a COMMAND_LONG and waits for
the COMMAND_ACK with that command id from the target system: up to ``tries`` sends (default 4) ``retry_s``
(0.5 s) apart, the ``confirmation`` field counting the resends. IN_PROGRESS keeps waiting without resending.
ACCEPTED returns the ACK; DENIED, UNSUPPORTED, TEMPORARILY_REJECTED, FAILED, ... raise ``CommandError``
carrying the MAV_RESULT (and ``resent`` when it answered a resend); no ACK at all raises ``CommandError``
with ``result=None``.

It is transport-agnostic: give it a ``send_command_long`` callable and feed every received message to
``MessageWaiters.dispatch`` (the vehicle link does both; tests use a fake). ``send`` blocks its thread; from
asyncio use ``await asyncio.to_thread(sender.send, ...)`` or ``VehicleLink.command_async``.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any

from companion.vehicle.errors import CommandError

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5

Predicate = Callable[[Any], bool]


class Waiter:
    """One pending wait: set when a matching message arrives."""

    def __init__(self, predicate: Predicate) -> None:
        self.predicate = predicate
        self.event = threading.Event()
        self.message: Any = None

    def offer(self, msg: Any) -> bool:
        """Take ``msg`` if it matches and nothing was taken yet."""
        if not self.event.is_set() and self.predicate(msg):
            self.message = msg
            self.event.set()
            return True
        return False

    def reset(self) -> None:
        """Wait again for the next match."""
        self.message = None
        self.event.clear()


class MessageWaiters:
    """Thread-safe registry of waits; the reader thread calls ``dispatch`` for every message."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._waiters: list[Waiter] = []
        #: called after each registration (the link wakes its reader thread: an answer is expected)
        self.on_register: Callable[[], None] | None = None

    @property
    def pending(self) -> bool:
        """Someone is waiting for a message."""
        return bool(self._waiters)

    def register(self, predicate: Predicate) -> Waiter:
        """Start waiting for a message matching ``predicate`` (register before sending the request)."""
        w = Waiter(predicate)
        with self._lock:
            self._waiters.append(w)
        if self.on_register is not None:
            self.on_register()
        return w

    def unregister(self, waiter: Waiter) -> None:
        """Stop waiting."""
        with self._lock:
            if waiter in self._waiters:
                self._waiters.remove(waiter)

    def dispatch(self, msg: Any) -> None:
        """Offer ``msg`` to every pending wait."""
        with self._lock:
            waiters = list(self._waiters)
        for w in waiters:
            w.offer(msg)

    def wait_for(self, predicate: Predicate, timeout_s: float) -> Any | None:
        """Block until a matching message arrives after the call (None on timeout)."""
        w = self.register(predicate)
        try:
            return w.message if w.event.wait(timeout_s) else None
        finally:
            self.unregister(w)


SendCommandLong = Callable[[int, int, int, int, Sequence[float]], None]


class CommandSender:
    """Sends COMMAND_LONG and waits for its COMMAND_ACK with MAVSDK-style retries."""

    def __init__(
        self,
        send_command_long: SendCommandLong,
        waiters: MessageWaiters,
        tries: int = 4,
        retry_s: float = 0.5,
        in_progress_timeout_s: float = 10.0,
    ) -> None:
        if tries < 1 or retry_s <= 0:
            raise ValueError("tries must be >= 1 and retry_s > 0")
        self._send = send_command_long
        self._waiters = waiters
        self.tries = tries
        self.retry_s = retry_s
        self.in_progress_timeout_s = in_progress_timeout_s
        self.resends = 0  # tries after the first, over all commands: each an ACK that came too late or not at all

    def send(
        self,
        target_system: int,
        target_component: int,
        command: int,
        params: Sequence[float] = (),
        tries: int | None = None,
    ) -> Any:
        """Send and wait for ACCEPTED; returns the COMMAND_ACK. Raises ``CommandError`` otherwise."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        if len(p) != 7:
            raise ValueError("a COMMAND_LONG has at most 7 parameters")

        def matches(msg: Any) -> bool:
            if msg.get_type() != "COMMAND_ACK" or msg.command != command:
                return False
            if msg.get_srcSystem() != target_system:
                return False
            return target_component == 0 or msg.get_srcComponent() == target_component

        waiter = self._waiters.register(matches)
        try:
            for attempt in range(tries or self.tries):
                self.resends += int(attempt > 0)
                self._send(target_system, target_component, command, attempt, p)
                if not waiter.event.wait(self.retry_s):
                    continue
                ack = waiter.message
                if ack.result == MAV_RESULT_IN_PROGRESS:
                    ack = self._wait_past_in_progress(waiter)
                    if ack is None:
                        raise CommandError(command, MAV_RESULT_IN_PROGRESS, "still in progress at timeout")
                if ack.result == MAV_RESULT_ACCEPTED:
                    return ack
                raise CommandError(command, int(ack.result), resent=attempt > 0)
            raise CommandError(command, None, f"{tries or self.tries} tries, {self.retry_s} s apart")
        finally:
            self._waiters.unregister(waiter)

    def _wait_past_in_progress(self, waiter: Waiter) -> Any | None:
        waiter.reset()
        deadline_tries = max(1, int(self.in_progress_timeout_s / 0.1))
        for _ in range(deadline_tries):
            if waiter.event.wait(0.1):
                if waiter.message.result != MAV_RESULT_IN_PROGRESS:
                    return waiter.message
                waiter.reset()
        return None
