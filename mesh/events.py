"""Events a node hands to the application, and the sinks that carry them out of Zenoh's threads.

Zenoh callbacks must never block (a full callback queue stalls the whole session), so a callback
only validates, updates the neighbour table under a short lock and hands an event to a sink:

* ``QueueSink`` — a bounded thread-safe queue; when full the event is dropped and counted.
* ``AsyncioSink`` — ``loop.call_soon_threadsafe(callback, event)`` into an asyncio loop.
"""

from __future__ import annotations

import asyncio
import queue
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from mesh.messages import Command, DensityConfig, DroneState, ViewAngleConfig


@dataclass(frozen=True)
class ConfigChanged:
    """A newer signed density configuration is now current (switched atomically)."""

    config: DensityConfig


@dataclass(frozen=True)
class ViewAngleChanged:
    """A newer signed view-angle configuration for this drone (``config.cleared``: none)."""

    config: ViewAngleConfig


@dataclass(frozen=True)
class CommandReceived:
    """A verified, new operator command for this drone; answer with ``node.ack(command, ...)``."""

    command: Command


@dataclass(frozen=True)
class NeighbourAlive:
    """A neighbour's liveliness token appeared (True) or disappeared (False)."""

    drone_id: int
    alive: bool


@dataclass(frozen=True)
class StateReceived:
    """A validated neighbour state (only with ``state_events=True``; the table always has it)."""

    state: DroneState


Event = ConfigChanged | ViewAngleChanged | CommandReceived | NeighbourAlive | StateReceived


class EventSink(Protocol):
    def put(self, event: Event) -> bool:
        """Hand over without blocking; False if the event had to be dropped."""
        ...


class QueueSink:
    """A bounded queue the application drains (``get``/``get_nowait``/``drain``)."""

    def __init__(self, maxsize: int = 1024) -> None:
        self.queue: queue.Queue[Event] = queue.Queue(maxsize)

    def put(self, event: Event) -> bool:
        try:
            self.queue.put_nowait(event)
            return True
        except queue.Full:
            return False

    def get(self, timeout: float | None = None) -> Event:
        return self.queue.get(timeout=timeout)

    def drain(self) -> list[Event]:
        out: list[Event] = []
        while True:
            try:
                out.append(self.queue.get_nowait())
            except queue.Empty:
                return out


class AsyncioSink:
    """Schedules ``callback(event)`` on an asyncio loop from any thread."""

    def __init__(self, loop: asyncio.AbstractEventLoop, callback: Callable[[Event], object]) -> None:
        self.loop = loop
        self.callback = callback

    def put(self, event: Event) -> bool:
        try:
            self.loop.call_soon_threadsafe(self.callback, event)
            return True
        except RuntimeError:  # loop closed
            return False
