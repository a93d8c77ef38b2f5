"""The link the gimbal and camera clients need: a Protocol, so that ``gimbal/`` imports no vehicle link.

``companion.vehicle.VehicleLink`` is one (tests/gimbal/test_link_protocol.py holds it to this under mypy).

Errors: ``command`` and ``request_message`` raise ``gimbal.errors.LinkCommandError`` (or a subclass) when the
command is refused or never acknowledged; any method may raise ``gimbal.errors.LinkError`` when the link
cannot do it (not open, no autopilot yet).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any, Protocol


class HasHeading(Protocol):
    """A vehicle state: the heading is all the gimbal needs of it."""

    @property
    def heading_rad(self) -> float | None:
        """Clockwise from north (rad); None before the vehicle reported one."""
        ...


class GimbalLink(Protocol):
    """What ``GimbalManagerClient`` and ``CameraClient`` call on their link."""

    @property
    def mav(self) -> Any:
        """pymavlink's encoder: its ``srcSystem`` / ``srcComponent`` are who we are on the wire."""
        ...

    @property
    def target_system(self) -> int | None:
        """The autopilot's system id (None until one was heard)."""
        ...

    def subscribe(self, types: Iterable[str] | None, callback: Callable[[Any], None]) -> Callable[[], None]:
        """Call ``callback(msg)`` for each message of these types from the target system; returns an unsubscribe."""
        ...

    def request_message(self, name: str, target_component: int | None = None, timeout_s: float = 5.0) -> Any:
        """MAV_CMD_REQUEST_MESSAGE, and the message from that component, asked for again while it does not
        come (a reply can be lost after its ACK) for up to ``timeout_s``; LinkCommandError if none."""
        ...

    def command(
        self,
        command: int,
        params: Sequence[float] = (),
        target_component: int | None = None,
        tries: int | None = None,
    ) -> Any:
        """An acknowledged COMMAND_LONG; LinkCommandError when refused or never acknowledged."""
        ...

    def send(self, method: str, *args: Any) -> None:
        """Thread-safe ``mav.<method>(*args)``."""
        ...

    def state(self) -> HasHeading:
        """The latest vehicle state."""
        ...
