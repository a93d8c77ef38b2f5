"""What the gimbal library raises, and what it expects of the link it runs over.

``gimbal/`` does not import the vehicle link (the layer rules, tests/test_layers.py): it owns its exceptions.

* ``GimbalError``, ``CameraError``: raised by ``GimbalManagerClient`` and ``CameraClient``.
* ``LinkError``, ``LinkCommandError``: what a link (``gimbal.link.GimbalLink``) raises. The clients catch
  these, never a link's own classes: ``companion.vehicle``'s ``VehicleLinkError`` is a ``LinkError`` and its
  ``CommandError`` a ``LinkCommandError``, so a refusal from the real link is caught here without this
  package knowing that link.
"""

from __future__ import annotations


class LinkError(RuntimeError):
    """The link cannot do what was asked (not open, lost, no autopilot)."""


class LinkCommandError(LinkError):
    """A command (or a message request) was refused or never acknowledged.

    ``command`` is the MAV_CMD id; ``result`` the MAV_RESULT of the COMMAND_ACK, or ``None`` when no ACK came.
    """

    def __init__(self, command: int, result: int | None, message: str) -> None:
        self.command = command
        self.result = result
        super().__init__(message)


class GimbalError(RuntimeError):
    """The gimbal manager is missing, refused control, or another component took control of it."""


class CameraError(RuntimeError):
    """The camera is missing, gave no usable CAMERA_INFORMATION, or refused a zoom command."""
